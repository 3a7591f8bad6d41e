"""The keyboard: hold-to-move keys, Stop, Home and the modes, for one browser, through the input seam.

viser's command hotkeys (``gui.add_command(hotkey=, modifier=)``) fire on keydown, and again on
every auto-repeat while a key stays down; nothing tells the server that a key went up. So a jog
key is a held control (app/input/held.py) read like a button:

* its first keydown is a click: one small step (``Jog`` hold then release), as a jog button's click;
* its auto-repeats (after the system's repeat delay, then 25-33 Hz) are the hold signal;
* no repeat for ``KEY_UP_S`` (hisar/hold.py) is the release: a key let go, or a window that lost
  focus (which ends the repeats too), stops the jog well inside the loop's dead-man, without its
  lost-hold warning.

viser's camera has its own keys (W A S D Q E move it, the arrows orbit it: client
``CameraControls.tsx``), which the client cannot be told to ignore. Ours are the arrows, Page Up /
Page Down, Q / E; while one of them is held the browser's camera is pinned (``on_hold``), so it does
not orbit away under the surgeon's fingers; in the surgeon's view it is pinned to the scope anyway.

The callbacks are coroutines: viser awaits them on its event loop in message order, so a repeat
never overtakes its keydown, and the release timers run on the same loop.
"""

from __future__ import annotations

import asyncio
from collections.abc import Callable, Coroutine
from dataclasses import dataclass
from typing import Any

import viser
from viser._messages import HotkeyKey, KeyModifier

from app.input.device import BrowserDevice, BrowserInputs
from app.input.held import HeldControl
from app.input.page_keys import page_keys_html
from hisar import commands as cmd
from hisar.hold import KEY_CLICK_REPEATS, KEY_REPEAT_DELAY_S, KEY_UP_S
from hisar.modes import Mode, mode_spec


@dataclass(frozen=True)
class JogKey:
    """A hold-to-move key: viser's hotkey name, its modifier, the mode and its jog direction name."""

    hotkey: HotkeyKey
    modifier: KeyModifier | None
    mode: str
    direction: str
    shown: str  # how the panel and the README name it


JOG_KEYS: tuple[JogKey, ...] = (
    JogKey("arrowleft", None, "translate-gaze", "left", "←"),
    JogKey("arrowright", None, "translate-gaze", "right", "→"),
    JogKey("arrowup", None, "translate-gaze", "up", "↑"),
    JogKey("arrowdown", None, "translate-gaze", "down", "↓"),
    JogKey("pageup", None, "zoom-gaze", "in", "Page Up"),
    JogKey("pagedown", None, "zoom-gaze", "out", "Page Down"),
    JogKey("Q", None, "rotate-view", "left", "Q"),
    JogKey("E", None, "rotate-view", "right", "E"),
    JogKey("arrowup", "shift", "pivot-gaze", "up", "Shift + ↑"),
    JogKey("arrowdown", "shift", "pivot-gaze", "down", "Shift + ↓"),
    JogKey("arrowleft", "shift", "pivot-gaze", "left", "Shift + ←"),
    JogKey("arrowright", "shift", "pivot-gaze", "right", "Shift + →"),
)
STOP_KEY: HotkeyKey = "space"
HOME_KEY: HotkeyKey = "H"
MODE_KEYS: tuple[HotkeyKey, ...] = ("1", "2", "3", "4", "5", "6", "7", "8", "9")


def page_key_names() -> tuple[str, ...]:
    """Our hotkeys as the page names them (KeyboardEvent.key, lower case): app/input/page_keys.py."""
    hotkeys = [key.hotkey for key in JOG_KEYS] + [STOP_KEY, HOME_KEY, *MODE_KEYS]
    return tuple(" " if hotkey == "space" else hotkey.lower() for hotkey in hotkeys)


def key_table(mode_labels: Callable[[Mode], str]) -> str:
    """The keys as a markdown table (the panel shows it; the README has the same)."""
    rows = ["| key | does |", "|---|---|"]
    for key in JOG_KEYS:
        rows.append(f"| {key.shown} | {mode_labels(Mode(key.mode))} {key.direction} (hold to move, tap for a step) |")
    rows.append("| Space | **Stop** (latched: Resume to go on) |")
    rows.append("| H | Home |")
    modes = list(Mode)[: len(MODE_KEYS)]
    rows.append(f"| 1–{len(modes)} | mode: " + ", ".join(mode_labels(m) for m in modes) + " |")
    return "\n".join(rows)


class KeyPress(HeldControl):
    """One jog key: its keydowns hold the jog in its mode's direction; the key's silence releases it."""

    click_repeats = KEY_CLICK_REPEATS

    def __init__(self, key: JogKey, submit: Callable[[cmd.Command], bool]) -> None:
        super().__init__(submit)
        self.key = key
        self.mode = Mode(key.mode)
        self.direction = mode_spec(key.mode).jog[key.direction]

    def hold_command(self) -> cmd.Command:
        return cmd.Jog(self.direction, "hold")

    def release_command(self) -> cmd.Command:
        return cmd.Jog(self.direction, "release")


class KeyboardControls(BrowserDevice):
    """One browser's keys. ``current_mode()`` is the mode its panel shows; ``on_mode(mode)`` shows a
    mode chosen here in every browser; ``on_hold(held)`` is told when a jog key goes down and up."""

    def __init__(self, given: BrowserInputs) -> None:
        super().__init__(given)
        client, gate = given.client, given.gate
        self.client = client
        self.seam = given.seam
        self._current_mode = given.current_mode
        self._on_mode = given.on_mode
        self._on_hold = given.on_hold
        self._presses = {key: KeyPress(key, self._submit) for key in JOG_KEYS}
        self._held: KeyPress | None = None  # the jog key down now
        self._key_up: asyncio.TimerHandle | None = None
        gui = client.gui
        for key in JOG_KEYS:
            handle = gui.add_command(f"Jog: {key.shown}", hotkey=key.hotkey, modifier=key.modifier)
            handle.on_trigger(self._jog_key(key))
        stop = gui.add_command("Stop the arm", hotkey=STOP_KEY, description="Latched: Resume to go on")
        stop.on_trigger(self._stop)
        home = gui.add_command("Return home", hotkey=HOME_KEY)
        home.on_trigger(self._home)
        for hotkey, mode in zip(MODE_KEYS, Mode, strict=False):
            handle = gui.add_command(f"Mode: {mode.value}", hotkey=hotkey)
            handle.on_trigger(self._mode_key(mode))
        if gate is not None:
            gate.open_to_all(stop)  # Stop works from every browser, as the button
        gui.add_html(page_keys_html(page_key_names()))  # the keys reach the page wherever the focus sits

    @property
    def source(self) -> int:
        return self.client.client_id

    def _submit(self, command: cmd.Command) -> bool:
        return self.seam.submit(self.source, command)

    def _jog_key(self, key: JogKey) -> Callable[[viser.CommandEvent], Coroutine[Any, Any, None]]:
        async def pressed(_: viser.CommandEvent) -> None:
            self._pressed(key)

        return pressed

    def _pressed(self, key: JogKey) -> None:
        press = self._presses[key]
        if self._held is not None and self._held is not press:
            self._up()  # another key: the first one's repeats ended
        first = self._held is None
        if first and press.mode is not self._current_mode():
            if not self._submit(cmd.SetMode(press.mode)):
                return
            self._on_mode(press.mode)
        if not press.hold():  # (a first keydown is a click: the step and its release)
            if first:
                press.forget()  # refused: the next keydown is a first one again
            return
        if first:
            self._held = press
            self._on_hold(True)
        self._arm(KEY_UP_S if press.holding else KEY_REPEAT_DELAY_S)

    def _arm(self, delay: float) -> None:
        if self._key_up is not None:
            self._key_up.cancel()
        self._key_up = asyncio.get_running_loop().call_later(delay, self._up)

    def _up(self) -> None:
        """The held key went up (its repeats stopped): release its jog."""
        press = self._held
        if self._key_up is not None:
            self._key_up.cancel()
            self._key_up = None
        self._held = None
        if press is None:
            return
        press.release()  # (a click's step released itself)
        self._on_hold(False)

    async def _stop(self, _: viser.CommandEvent) -> None:
        self._up()
        self.seam.stop(self.source, f"Stop (Space) pressed in browser #{self.source}")

    async def _home(self, _: viser.CommandEvent) -> None:
        self._submit(cmd.Home())

    def _mode_key(self, mode: Mode) -> Callable[[viser.CommandEvent], Coroutine[Any, Any, None]]:
        async def pressed(_: viser.CommandEvent) -> None:
            if mode is not self._current_mode() and self._submit(cmd.SetMode(mode)):
                self._on_mode(mode)

        return pressed
