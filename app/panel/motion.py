"""One browser's View mode and Motion folders: the mode, its jog buttons and speed; Stop, Resume, Home,
the horizon, and the stored views.

Every control hands its command to ``submit`` (the input seam, for this browser), which passes only
the driver's; Stop works from every browser, and the message gate acts on it before any callback
queue. The jog buttons' hold and click are app/input/buttons.py's.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import viser

from app.edge.gate import MessageGate
from app.input.buttons import JogButton
from app.panel.labels import JOG_BUTTONS, MODE_HELP, MODE_LABELS
from hisar import commands as cmd
from hisar.modes import Mode

SPEED_MIN = 10  # %


class MotionFolders:
    """The "View mode" and "Motion" folders of one browser. ``settings()`` are the loop's in force."""

    def __init__(
        self,
        client: viser.ClientHandle,
        submit: Callable[[cmd.Command], bool],
        stop: Callable[[], None],
        gate: MessageGate | None,
        settings: Callable[[], dict[str, Any]],
        on_mode: Callable[[Mode], None],
    ) -> None:
        self.client = client
        self._submit = submit
        self._settings = settings
        self._on_mode = on_mode
        gui = client.gui
        now = settings()
        mode = Mode(now["mode"])
        with gui.add_folder("View mode", order=0):
            self.mode_buttons = gui.add_button_group("Mode", [MODE_LABELS[m] for m in Mode])
            self.mode_help = gui.add_markdown(MODE_HELP[mode])
            self.mode_buttons.on_click(self._mode_clicked)
            self.jog: dict[Mode, list[viser.GuiButtonHandle]] = {}
            for jog_mode, buttons in JOG_BUTTONS.items():
                self.jog[jog_mode] = []
                for label, direction in buttons:
                    button = gui.add_button(
                        label, visible=jog_mode is mode, hint="Hold to move; click for a small step"
                    )
                    JogButton(button, direction, submit)
                    self.jog[jog_mode].append(button)
            self.speed = gui.add_slider(
                "Speed (%)", min=SPEED_MIN, max=100, step=5, initial_value=round(now["speed_fraction"] * 100)
            )
            self.speed.on_update(self._speed_changed)
        with gui.add_folder("Motion", order=1):
            stop_button = gui.add_button("Stop", color="red", icon=viser.Icon.PLAYER_STOP)
            stop_button.on_click(lambda _: stop())  # where no gate acts on it first
            if gate is not None:
                gate.stop_button(stop_button)
            self.resume = gui.add_button("Resume", color="green", icon=viser.Icon.PLAYER_PLAY, disabled=True)
            self.resume.on_click(lambda _: submit(cmd.Resume()))
            self.home = gui.add_button("Home", icon=viser.Icon.HOME)
            self.home.on_click(lambda _: submit(cmd.Home()))
            self.horizon = gui.add_checkbox("Keep horizon upright (θ7)", initial_value=now["horizon"])
            self.horizon.on_update(self._horizon_changed)
            store = gui.add_button_group("Store view", ["1", "2", "3"])
            store.on_click(lambda ev: submit(cmd.StoreView(int(ev.target.value))))
            goto = gui.add_button_group("Go to view", ["1", "2", "3"])
            goto.on_click(lambda ev: submit(cmd.GoToView(int(ev.target.value))))
        self._shown_stopped: bool | None = None

    def show_mode(self, mode: Mode) -> None:
        """The help and jog buttons of ``mode``."""
        self.mode_help.content = MODE_HELP[mode]
        for m, buttons in self.jog.items():
            for button in buttons:
                button.visible = m is mode

    def enable(self, robot: bool) -> None:
        """Enabled for the browser that drives the robot (not a watcher's, not a replay's)."""
        for buttons in self.jog.values():
            for button in buttons:
                button.disabled = not robot
        self.home.disabled = not robot
        self.speed.disabled = not robot
        self.horizon.disabled = not robot

    def show_stopped(self, stopped: bool) -> None:
        """Resume is for a latched stop only (sent only when it changes)."""
        if stopped != self._shown_stopped:
            self.resume.disabled = not stopped
            self._shown_stopped = stopped

    def _mode_clicked(self, event: viser.GuiEvent) -> None:
        mode = next(m for m, label in MODE_LABELS.items() if label == event.target.value)
        if self._submit(cmd.SetMode(mode)):
            self._on_mode(mode)

    def _speed_changed(self, event: viser.GuiEvent) -> None:
        if event.client is None:
            return
        value = float(self.speed.value)
        in_range = bool(np.isfinite(value)) and SPEED_MIN <= value <= 100
        if in_range and self._submit(cmd.SetSpeed(value / 100.0)):
            return
        if not in_range:
            self.client.add_notification(
                "Speed refused", f"{value} is outside {SPEED_MIN}–100 %", auto_close_seconds=4.0, color="orange"
            )
        self.speed.value = round(self._settings()["speed_fraction"] * 100)  # show what is in force

    def _horizon_changed(self, event: viser.GuiEvent) -> None:
        if event.client is None:
            return
        if not self._submit(cmd.SetHorizon(bool(self.horizon.value))):
            self.horizon.value = self._settings()["horizon"]
