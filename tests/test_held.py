"""The press/hold/release rules every held input shares (app/input/held.py), on a fake clock.

The devices' own tests drive them through a real seam and loop (test_keyboard, test_gamepad,
test_server); here the rules themselves: a press is a click until it is held, holds far apart are two
presses, and a release is owed only for a hold that passed.
"""

from __future__ import annotations

from app.input.held import HeldControl
from hisar import commands as cmd
from hisar.hold import BUTTON_CLICK_REPEATS, BUTTON_PRESS_GAP_S, KEY_CLICK_REPEATS

RIGHT = (1.0, 0.0)


class Clock:
    def __init__(self) -> None:
        self.now = 0.0

    def __call__(self) -> float:
        return self.now


class Recorder:
    """The seam as a held control sees it: passes what it is told to, and keeps what it was sent."""

    def __init__(self) -> None:
        self.sent: list[str] = []
        self.passing = True

    def __call__(self, command: cmd.Command) -> bool:
        assert isinstance(command, cmd.Jog)
        if self.passing:
            self.sent.append(command.phase)
        return self.passing


def control(click_repeats: int, press_gap_s: float = float("inf")) -> tuple[HeldControl, Recorder, Clock]:
    class Jog(HeldControl):
        def hold_command(self) -> cmd.Command:
            return cmd.Jog(RIGHT, "hold")

        def release_command(self) -> cmd.Command:
            return cmd.Jog(RIGHT, "release")

    Jog.click_repeats = click_repeats
    Jog.press_gap_s = press_gap_s
    seam, clock = Recorder(), Clock()
    return Jog(seam, clock), seam, clock


def test_a_button_press_is_a_click_until_its_second_repeat_then_holds_and_releases_once() -> None:
    button, seam, clock = control(BUTTON_CLICK_REPEATS, BUTTON_PRESS_GAP_S)
    for _ in range(BUTTON_CLICK_REPEATS + 3):
        button.hold()
        clock.now += 0.1
    # The first message a step (a hold and its release), the repeats inside the click nothing, then holds.
    assert seam.sent == ["hold", "release"] + ["hold"] * 3
    button.release()
    assert seam.sent[-1] == "release" and not button.holding
    button.release()  # a second click owes nothing
    assert seam.sent.count("release") == 2


def test_a_click_sends_its_step_and_no_second_release() -> None:
    button, seam, _ = control(BUTTON_CLICK_REPEATS, BUTTON_PRESS_GAP_S)
    button.hold()
    button.release()
    assert seam.sent == ["hold", "release"]


def test_holds_further_apart_than_the_press_gap_start_a_new_press() -> None:
    button, seam, clock = control(BUTTON_CLICK_REPEATS, BUTTON_PRESS_GAP_S)
    for _ in range(4):
        button.hold()
        clock.now += 0.1
    clock.now += BUTTON_PRESS_GAP_S  # the release never came: the next hold is a new press's click
    button.hold()
    assert seam.sent[-2:] == ["hold", "release"]


def test_a_key_holds_from_its_first_repeat_and_a_stick_at_once() -> None:
    key, key_seam, _ = control(KEY_CLICK_REPEATS)
    key.hold()
    key.hold()
    assert key_seam.sent == ["hold", "release", "hold"] and key.holding
    stick, stick_seam, _ = control(0)
    stick.hold()
    assert stick_seam.sent == ["hold"] and stick.holding


def test_a_refused_press_owes_no_release_and_a_forgotten_one_sends_none() -> None:
    stick, seam, _ = control(0)
    seam.passing = False
    assert not stick.hold()
    seam.passing = True
    stick.release()
    assert seam.sent == []
    stick.hold()
    stick.forget()  # the loop ended the jog itself (a handover, a Stop)
    stick.release()
    assert seam.sent == ["hold"]
