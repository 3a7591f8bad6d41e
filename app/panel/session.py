"""The shared session folder: Record / Stop recording, or during a replay its timeline (play, pause,
speed, progress). Only the driving browser may use it.
"""

from __future__ import annotations

from pathlib import Path

import viser

from app.edge.ownership import ControlOwnership
from app.loop.served import ServedLoop
from hisar.session import default_recording_path
from hisar.teleop import TeleopReport

REPLAY_SPEEDS = {"0.25×": 0.25, "0.5×": 0.5, "1×": 1.0, "2×": 2.0, "4×": 4.0}


class RecordingPanel:
    """The shared recorder: Record / Stop recording, or during a replay its timeline."""

    def __init__(
        self, server: viser.ViserServer, loop: ServedLoop, ownership: ControlOwnership, record_dir: Path | None
    ) -> None:
        self.loop = loop
        self.ownership = ownership
        self.record_dir = record_dir
        gui = server.gui
        self.replay_length = loop.replay_length
        self._shown_paused: bool | None = True
        with gui.add_folder("Session", order=12, expand_by_default=self.replay_length is not None):
            self.text = gui.add_markdown("")
            if self.replay_length is not None:
                self.play = gui.add_button("Play", icon=viser.Icon.PLAYER_PLAY)
                self.play.on_click(self._toggle_play)
                self.speed = gui.add_dropdown("Replay speed", list(REPLAY_SPEEDS), initial_value="1×")
                self.speed.on_update(self._speed_chosen)
                self.progress = gui.add_progress_bar(0.0)
            else:
                self.record = gui.add_button("Record", icon=viser.Icon.PLAYER_RECORD, color="red")
                self.record.on_click(self._toggle_record)

    def _may_control(self, event: viser.GuiEvent, what: str) -> bool:
        """Only the driving browser controls the replay and the recorder (the gate checks it first)."""
        if event.client is not None and self.ownership.may_drive(event.client.client_id):
            return True
        if event.client is not None:
            event.client.add_notification(f"{what} refused", f"Only the driving browser may {what.lower()}.")
        return False

    def _speed_chosen(self, event: viser.GuiEvent) -> None:
        speed = REPLAY_SPEEDS.get(self.speed.value)
        if speed is None or not self._may_control(event, "Replay speed"):
            self.speed.value = next(k for k, v in REPLAY_SPEEDS.items() if v == self.loop.speed)
            return
        self.loop.speed = speed

    def _toggle_play(self, event: viser.GuiEvent) -> None:
        if not self._may_control(event, "Play"):
            return
        if self.loop.source_finished:
            return  # at the end; restart the server to watch again
        self.loop.paused = not self.loop.paused
        self._show_paused(self.loop.paused)

    def _show_paused(self, paused: bool) -> None:
        if self._shown_paused is paused:
            return
        self._shown_paused = paused
        self.play.label = "Play" if paused else "Pause"
        self.play.icon = viser.Icon.PLAYER_PLAY if paused else viser.Icon.PLAYER_PAUSE

    def _toggle_record(self, event: viser.GuiEvent) -> None:
        if not self._may_control(event, "Record") or event.client is None:
            return
        if self.loop.recording is not None or self.record_dir is None:
            self.loop.stop_recording()
            self.record.label = "Record"
        else:
            try:
                path = default_recording_path(self.record_dir)
            except OSError as error:
                event.client.add_notification("Recording refused", f"{self.record_dir}: {error}", color="red")
                return
            self.loop.record(path)
            self.record.label = "Stop recording"

    def update(self, report: TeleopReport) -> None:
        if self.replay_length is not None:
            last = max(1, self.replay_length)
            self.progress.value = min(100.0, 100.0 * report.cycle / last)
            self._show_paused(self.loop.paused)  # a Stop pauses a replay too
            state = "finished" if self.loop.source_finished else ("paused" if self.loop.paused else "playing")
            self.text.content = (
                f"**Replay** {state}: {report.cycle / self.loop.rate_hz:.1f} s of {last / self.loop.rate_hz:.1f} s"
            )
        else:
            path = self.loop.recording
            self.text.content = f"**Recording** to `{path}`" if path else "Not recording."
