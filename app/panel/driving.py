"""One browser's Control folder: who drives, the control token (masked as it is typed), Take control.

Every browser may use it (the gate opens it to watchers): taking control is what ownership decides
(app/edge/ownership.py), and a wrong token is throttled there.
"""

from __future__ import annotations

import viser

from app.edge.ownership import ControlOwnership

MASK = "•"  # what the token field shows for each character typed


def unmask(secret: str, shown: str) -> str:
    """The token after an edit of its masked field: leading bullets stand for the characters kept."""
    kept = len(shown) - len(shown.lstrip(MASK))
    return secret[:kept] + shown[kept:].replace(MASK, "")


class DrivingFolder:
    """The "Control" folder of one browser."""

    def __init__(self, client: viser.ClientHandle, ownership: ControlOwnership, replay: bool) -> None:
        self.client = client
        self.ownership = ownership
        self.replay = replay
        self._token = ""  # what was typed in the masked token field
        gui = client.gui
        with gui.add_folder("Control", order=-1):
            self.text = gui.add_markdown("")
            self.token = gui.add_text("Control token", initial_value="", visible=ownership.token is not None)
            self.token.on_update(self._token_typed)
            self.take_control = gui.add_button(
                "Take control" if not replay else "Take control of the replay", icon=viser.Icon.STEERING_WHEEL
            )
            self.take_control.on_click(self._take_control)

    def show(self, driver: int | None) -> None:
        """Who drives, as this browser sees it."""
        driving = driver == self.client.client_id
        if driving and self.replay:
            text = "**You control the replay.** Other browsers watch."
        elif driving:
            text = "**You drive.** Other browsers watch."
        elif driver is None:
            text = "**Nobody drives.** " + (
                "Enter the control token, then Take control." if self.ownership.token else "Take control to drive."
            )
        else:
            text = f"**Watching:** browser #{driver} drives."
        self.text.content = text
        self.take_control.disabled = driving

    def _token_typed(self, event: viser.GuiEvent) -> None:
        """Keep what was typed here and show bullets: the token never stays readable on screen."""
        shown = self.token.value
        self._token = unmask(self._token, shown)
        if shown != MASK * len(self._token):
            self.token.value = MASK * len(self._token)

    def _take_control(self, _: viser.GuiEvent) -> None:
        token = self._token if self.ownership.token is not None else None
        refusal = self.ownership.request(self.client.client_id, token)
        if refusal:
            self.client.add_notification("Control refused", refusal, auto_close_seconds=4.0, color="red")
