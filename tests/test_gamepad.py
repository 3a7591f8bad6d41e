"""The gamepad and 3D mouse source (app/input/gamepad.py) fed by a simulated device: a FIFO into which the
test writes the kernel's own ``struct input_event`` bytes, read by the real source, through the real
input seam, into a real control loop stepped cycle by cycle.
"""

from __future__ import annotations

import os
import struct
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from app.edge.ownership import ControlOwnership
from app.input import evdev
from app.input.axes import DEAD_ZONE, STICK_DIRECTIONS, six_axis_command, stick_command, with_dead_zone
from app.input.gamepad import REL_STALE_S, DeviceSource, readout_markdown
from app.input.seam import InputSeam
from app.loop.control_loop import ControlLoop
from hisar import commands as cmd
from hisar.hold import DEVICE_HOLD_HZ as HOLD_HZ
from hisar.modes import Mode, mode_spec
from hisar.simulation import Simulation
from hisar.teleop import HOLD_LOST, Teleoperator
from hisar.transforms import pose_displacement

RATE = 500.0
FULL = evdev.DEFAULT_ABS[1]  # a stick's full deflection in the default range
PER_HOLD = int(RATE / HOLD_HZ)  # control cycles between two of the source's holds


def stick(x: float, y: float = 0.0) -> bytes:
    """A left stick at (x, y) of full deflection (evdev's y down), as one kernel frame."""
    return evdev.encode(
        [(evdev.EV_ABS, evdev.ABS_X, round(x * FULL)), (evdev.EV_ABS, evdev.ABS_Y, round(y * FULL)), (0, 0, 0)]
    )


def button(code: int, down: bool) -> bytes:
    return evdev.encode([(evdev.EV_KEY, code, int(down)), (evdev.EV_SYN, evdev.SYN_REPORT, 0)])


# -- the kernel's byte stream ----------------------------------------------------------------------


def test_events_are_the_kernels_24_byte_records_and_survive_any_split(rng: np.random.Generator) -> None:
    events = [(evdev.EV_ABS, evdev.ABS_X, -32768), (evdev.EV_KEY, evdev.BTN_SOUTH, 1), (0, 0, 0)]
    data = evdev.encode(events, seconds=12.5)
    assert len(data) == 24 * len(events) == evdev.EVENT_SIZE * len(events)
    # struct input_event on x86-64: two 8-byte longs (timeval), u16 type, u16 code, s32 value
    assert struct.unpack_from("<qqHHi", data, 24) == (12, 500000, evdev.EV_KEY, evdev.BTN_SOUTH, 1)
    cuts = np.sort(rng.choice(np.arange(1, len(data)), size=5, replace=False))
    stream = evdev.EventStream()
    parsed = [e for chunk in np.split(np.frombuffer(data, np.uint8), cuts) for e in stream.feed(chunk.tobytes())]
    assert [(e.type, e.code, e.value) for e in parsed] == events


def test_the_ioctl_numbers_are_linux_input_hs() -> None:
    # EVIOCGID, EVIOCGNAME(256), EVIOCGABS(ABS_X), EVIOCGABS(ABS_RZ) as gcc computes them from
    # /usr/include/linux/input.h on x86-64 (and every 64-bit Linux with the generic _IOC layout)
    assert (evdev.EVIOCGID, evdev.eviocgname(256)) == (0x80084502, 0x81004506)
    assert (evdev.eviocgabs(evdev.ABS_X), evdev.eviocgabs(evdev.ABS_RZ)) == (0x80184540, 0x80184545)


def test_a_fifo_cannot_be_asked_and_gets_its_name_and_no_ranges(tmp_path: Path) -> None:
    path = tmp_path / "my-pad"
    os.mkfifo(path)
    fd = os.open(path, os.O_RDWR | os.O_NONBLOCK)
    try:
        info = evdev.query(fd, str(path))
    finally:
        os.close(fd)
    assert info == evdev.DeviceInfo("my-pad") and not info.spacemouse
    assert evdev.DeviceInfo("x", 0x046D, 0xC626).spacemouse and not evdev.DeviceInfo("x", 0x046D, 0xC52B).spacemouse


def test_the_command_line_takes_paths_and_auto(capsys: pytest.CaptureFixture[str]) -> None:
    from app.cli import input_devices, parse_args

    assert parse_args(["--input-device", "/a", "--input-device", "/b"]).input_device == ["/a", "/b"]
    assert input_devices(["/a", "/a", "/b"]) == ("/a", "/b")
    if not evdev.discover():  # (this machine has no /dev/input)
        assert input_devices(["auto"]) == ()
        assert "no joystick or 3D mouse" in capsys.readouterr().err


def test_an_axis_range_maps_to_minus_one_one_about_its_centre() -> None:
    for low, high in ((-32768, 32767), (0, 255), (-350, 350)):
        axis = evdev.AbsRange(low, high)
        assert axis.normalised(low) == -1.0 and axis.normalised(high) == 1.0
        assert abs(axis.normalised(round((low + high) / 2))) <= 1.0 / (high - low)
        assert axis.normalised(high + 1000) == 1.0  # clipped


# -- the mapping -----------------------------------------------------------------------------------


@pytest.mark.parametrize("mode", list(Mode), ids=str)
def test_the_stick_moves_each_mode_as_its_jog_keys_in_proportion(mode: Mode) -> None:
    spec = mode_spec(mode)
    for name, direction in spec.jog.items():
        right, up = STICK_DIRECTIONS[name]
        np.testing.assert_array_equal(stick_command(spec, right, up), direction)
        np.testing.assert_allclose(stick_command(spec, 0.5 * right, 0.5 * up), 0.5 * np.asarray(direction))


def test_a_3d_mouse_cap_is_the_gaze_frame_and_zoom_takes_the_camera_frames_share(rng: np.random.Generator) -> None:
    """For a translation, the cap's (vx, vy, vz) in {g} as each mode's frame sees it: the registry's own
    frame change (ModeSpec.from_gaze), which for a pure translation is the rotation alone."""
    for mode in Mode:
        spec = mode_spec(mode)
        for _ in range(5):
            twist = np.concatenate([rng.uniform(-1, 1, 3), np.zeros(3)]) if spec.linear else rng.uniform(-1, 1, 6)
            if spec.linear:
                expected = spec.from_gaze(twist, 0.07)[list(spec.dofs)]
            else:
                expected = twist[list(spec.dofs)]  # every angular mode is in {g}
                assert spec.frame == "g"
            np.testing.assert_allclose(six_axis_command(spec, twist), expected, atol=1e-15)
    zoom = Mode.ZOOM_GAZE.spec
    towards_viewer = np.array([0, 0, 1.0, 0, 0, 0])  # the cap pulled towards the user
    assert six_axis_command(zoom, -towards_viewer)[0] > 0  # pushed away: zoom in (camera forward)


def test_the_dead_zone_zeroes_small_entries_and_keeps_the_rest_proportional() -> None:
    assert with_dead_zone(np.array([0.9 * DEAD_ZONE, -0.5 * DEAD_ZONE])) is None
    np.testing.assert_array_equal(with_dead_zone(np.array([0.5, 0.05])), [0.5, 0.0])  # cross-talk dropped
    corner = with_dead_zone(np.array([1.0, 1.0]))
    assert corner is not None and np.linalg.norm(corner) == pytest.approx(1.0)  # not 141 %


# -- the source, on a simulated device -------------------------------------------------------------


class Rig:
    """A FIFO device, the source reading it, the seam and a loop stepped by hand (time = cycles)."""

    def __init__(self, path: Path, driver: int | None = 1) -> None:
        os.mkfifo(path)
        # The test's end opens read-write: it does not wait for the source's open, and the source
        # sees an EOF when it is closed (the device unplugged).
        self.writer: int | None = os.open(path, os.O_RDWR | os.O_NONBLOCK)
        self.loop = ControlLoop(Teleoperator(Simulation(dt=1 / RATE)), RATE)
        self.ownership = ControlOwnership()
        if driver is not None:
            self.ownership.connected(driver)
        self.told: list[tuple[int, str]] = []
        self.seam = InputSeam(self.loop, self.ownership, lambda who, title, _: self.told.append((who, title)))
        self.mode = Mode.TRANSLATE_GAZE
        self.source = DeviceSource([str(path)], self.seam, lambda: self.mode, clock=self.now)
        self.loop.run_cycles(1)

    def now(self) -> float:
        return self.loop.teleop.cycle_index / RATE

    def write(self, data: bytes) -> None:
        assert self.writer is not None
        os.write(self.writer, data)

    def unplug(self) -> None:
        assert self.writer is not None
        os.close(self.writer)
        self.writer = None

    def run(self, seconds: float) -> None:
        """The source's cycle at HOLD_HZ, the loop's cycles in between."""
        for _ in range(round(seconds * HOLD_HZ)):
            self.source.step(0.0)
            self.loop.run_cycles(PER_HOLD)

    def gaze(self) -> np.ndarray:
        return self.loop.teleop.gaze_pose()

    def close(self) -> None:
        if self.writer is not None:
            os.close(self.writer)
        self.source.stop()


@pytest.fixture
def rig(tmp_path: Path) -> Iterator[Rig]:
    rig = Rig(tmp_path / "pad")
    yield rig
    rig.close()


def gaze_speed(rig: Rig, deflection: float, seconds: float = 1.0) -> float:
    """Steady gaze speed (m/s) with the stick held right at ``deflection``, after the ramp."""
    rig.write(stick(deflection))
    rig.run(0.3)
    before, t0 = rig.gaze(), rig.now()
    rig.run(seconds)
    speed = float(pose_displacement(before, rig.gaze())[0]) / (rig.now() - t0)
    rig.write(stick(0.0))
    rig.run(0.5)
    assert rig.loop.latest.motion == "idle"
    return speed


def test_the_stick_moves_the_gaze_at_a_speed_proportional_to_its_deflection(rig: Rig) -> None:
    rig.run(0.1)  # the device opens centred: armed
    half, full = gaze_speed(rig, 0.5), gaze_speed(rig, 1.0)
    jog_speed = Mode.TRANSLATE_GAZE.spec.max_speed * rig.loop.teleop.speed_fraction  # the speed slider
    print(f"\nstick: half {half * 1e3:.2f} mm/s, full {full * 1e3:.2f} mm/s, ratio {full / half:.3f}")
    assert full == pytest.approx(jog_speed, rel=0.02)
    assert full / half == pytest.approx(2.0, rel=0.02)
    rig.loop.submit(cmd.SetSpeed(1.0))  # the slider at 100 %: twice the default 50 %
    assert gaze_speed(rig, 1.0) == pytest.approx(2 * full, rel=0.02)
    assert rig.source.holds > 0 and not rig.told


def test_a_button_latches_a_stop_and_the_stick_must_come_back_to_centre_after_resume(rig: Rig) -> None:
    rig.run(0.1)
    rig.write(stick(1.0))
    rig.run(0.5)
    assert rig.loop.latest.motion == "jog"
    rig.write(button(evdev.BTN_SOUTH, True) + button(evdev.BTN_SOUTH, False))
    rig.run(0.2)
    assert rig.loop.latest.motion == "stopped" and "gamepad" in rig.loop.latest.stopped
    rig.loop.submit(cmd.Resume())
    rig.run(0.5)  # the stick still deflected: no motion until it comes back
    assert rig.loop.latest.motion == "idle"
    before = rig.gaze()
    rig.write(stick(0.0))
    rig.run(0.2)
    rig.write(stick(1.0))
    rig.run(0.5)
    assert pose_displacement(before, rig.gaze())[0] > 0.002


def test_a_mode_change_with_the_stick_held_waits_for_centre(rig: Rig) -> None:
    rig.run(0.1)
    rig.write(stick(1.0))
    rig.run(0.5)
    assert rig.loop.latest.motion == "jog"
    rig.loop.submit(cmd.SetMode(Mode.ROTATE_VIEW))  # as a panel does: the loop first, then the panels
    rig.mode = Mode.ROTATE_VIEW
    rig.run(0.5)
    assert rig.loop.latest.motion == "idle" and not rig.loop.latest.refusal
    before = rig.gaze()
    rig.write(stick(0.0))
    rig.run(0.2)
    rig.write(stick(0.5))  # right: rotate right, clockwise about the line of sight (-z of {g})
    rig.run(0.5)
    assert pose_displacement(before, rig.gaze())[5] < -np.deg2rad(2)


def test_an_unplugged_device_ends_the_hold_at_once_without_the_dead_man(rig: Rig) -> None:
    rig.run(0.1)
    rig.write(stick(1.0))
    rig.run(0.5)
    assert rig.loop.latest.motion == "jog"
    rig.unplug()
    rig.source.step(0.0)  # the EOF: a release, this cycle
    released_at = rig.loop.teleop.cycle_index
    refusals = []
    while rig.loop.latest.motion != "idle":
        rig.loop.run_cycles(1)
        refusals.append(rig.loop.latest.refusal)
    stopped_after = (rig.loop.teleop.cycle_index - released_at) / RATE
    assert stopped_after < rig.loop.teleop.limits.hold_timeout  # a ramp down, not the dead-man's 0.4 s
    assert HOLD_LOST not in refusals
    assert "end of file" in rig.source.readouts()[0].state


def test_with_nobody_driving_the_stick_moves_nothing_and_says_so_but_stop_works(tmp_path: Path) -> None:
    rig = Rig(tmp_path / "pad", driver=None)
    try:
        rig.run(0.1)
        before = rig.gaze()
        rig.write(stick(1.0))
        rig.run(0.5)
        np.testing.assert_array_equal(rig.gaze(), before)
        (readout,) = rig.source.readouts()
        assert "nobody drives" in readout.doing
        text = readout_markdown(rig.source.readouts(), viewer=3, driver=None)
        assert "does not move the robot" in text and "+1.00" in text
        rig.write(button(evdev.BTN_SOUTH + 1, True))
        rig.run(0.1)
        assert rig.loop.latest.motion == "stopped"
    finally:
        rig.close()


def test_a_3d_mouse_axis_that_stops_being_reported_is_back_at_zero(rig: Rig) -> None:
    rig.run(0.1)
    push_right = evdev.encode([(evdev.EV_REL, 0, evdev.FULL_SCALE_3D // 2), (0, 0, 0)])  # REL_X: the cap right
    rig.write(push_right)
    rig.run(0.1)
    (readout,) = rig.source.readouts()
    assert readout.kind == "3D mouse" and dict(readout.axes)["X"] == pytest.approx(0.5, abs=0.01)
    rig.run(2 * REL_STALE_S)  # the kernel drops zero REL values: silence is the cap at rest
    assert dict(rig.source.readouts()[0].axes)["X"] == 0.0


def test_a_session_driven_by_the_stick_replays_bit_for_bit(rig: Rig, tmp_path: Path) -> None:
    """Recording is the seam's: what the device's holds and releases did is in the file, as commands."""
    from hisar.replay import replay_headless
    from hisar.session import read_session

    path = tmp_path / "stick.jsonl"
    rig.loop.record(path)
    rig.run(0.1)
    for x, y in ((0.4, 0.0), (0.8, -0.3), (1.0, -1.0), (0.0, 0.0), (-0.6, 0.5)):
        rig.write(stick(x, y))
        rig.run(0.5)
    rig.write(stick(0.0))
    rig.run(0.5)
    rig.loop.stop()
    session = read_session(path)
    jogs = [c for _, c in session.commands if isinstance(c, cmd.Jog)]
    assert len({c.direction for c in jogs}) >= 4 and any(c.phase == "release" for c in jogs)
    result = replay_headless(session)
    assert result.identical and result.checkpoints_compared >= 2, result.mismatches
