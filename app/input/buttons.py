"""The panel's jog buttons: hold to move, click for a small step (the panel lays them out).

viser sends a button's ``on_hold`` messages while it is pressed (``BUTTON_HOLD_HZ``, hisar/hold.py)
and its click when it is let go. A press is a click until it is held (app/input/held.py): its first
hold message is a step, and motion goes on only from its ``BUTTON_CLICK_REPEATS``-th repeat. The page
sends that first hold at once on pointer-down, but the release (viser's click) waits at least its
50 ms GUI throttle, longer on a page busy rendering: a Rotate click released late moved 3.5 click
steps. The repeats are counted in the page's time, so a late release no longer moves the arm.

The holds and the click must reach the loop in the order the browser sent them. viser runs a plain
callback on its thread pool, where a release could overtake the hold before it (the jog then
started after its release and ran into the dead-man: "the hold signal stopped arriving" after every
click); a coroutine it awaits on its event loop, in message order. So the handlers are coroutines,
and they only hand a command to the seam.
"""

from __future__ import annotations

from collections.abc import Callable

import viser

from app.input.held import HeldControl
from hisar import commands as cmd
from hisar.hold import BUTTON_CLICK_REPEATS, BUTTON_HOLD_HZ, BUTTON_PRESS_GAP_S


class JogButton(HeldControl):
    """One jog button: its hold messages hold the jog in ``direction``, its click releases it."""

    click_repeats = BUTTON_CLICK_REPEATS
    press_gap_s = BUTTON_PRESS_GAP_S

    def __init__(
        self, button: viser.GuiButtonHandle, direction: tuple[float, ...], submit: Callable[[cmd.Command], bool]
    ) -> None:
        super().__init__(submit)
        self.button = button
        self.direction = direction
        button.on_hold(self._held, callback_hz=BUTTON_HOLD_HZ)
        button.on_click(self._clicked)

    def hold_command(self) -> cmd.Command:
        return cmd.Jog(self.direction, "hold")

    def release_command(self) -> cmd.Command:
        return cmd.Jog(self.direction, "release")

    async def _held(self, _: viser.GuiEvent) -> None:
        self.hold()

    async def _clicked(self, _: viser.GuiEvent) -> None:
        self.release()
