"""Scripted sessions: a small text format that drives the teleoperator like an operator would.

One step per line; ``#`` starts a comment; times in seconds, lengths in mm, angles in degrees::

    mode pan                      # a mode's script name (ModeSpec.script_name): pan | zoom | rotate | pivot
    speed 60                      # % of the mode's full speed
    horizon on                    # keep the image upright with θ7 (on | off)
    jog right 1.5                 # hold a jog button for 1.5 s (the mode's ModeSpec.jog names)
    wait 0.5                      # do nothing
    gizmo 10 0 0 0 0 0 1.0        # drag the gizmo by (x y z mm, rx ry rz deg) in the gaze frame over 1 s
    stop                          # latched stop ...
    resume                        # ... and the explicit resume
    home                          # go home and wait until there (at most 20 s)
    store 1                       # store view 1; "goto 1" goes back to it and waits
    tool 30 0 -10 1.5             # move the second instrument's tip by (x y z mm, in {b}) over 1.5 s
    nogo sphere 0 440 -972 15     # a no-go region (hisar.nogo): centre x y z and radius, mm in {b};
    nogo box 0 400 -980 20 10 5   # or a box, centre and half extents; "nogo clear" removes them all

Four setup lines may come before the first step: they set up the run instead of driving it, and
the server and the headless runner read them (:class:`ScriptSetup`) when they build the simulation
(the instrument is placed at the first cycle)::

    port 0 -50 -840               # the trocar, in {b} (mm), instead of the geometry's
    start 0 45 -70                # θ1 θ2 θ3 (deg) of the start pose (θu = 0, θ6, θ7 as at home)
    instrument 120 600 -854 15 560 -962   # a second instrument: its port and tip in {b} (mm);
                                  # the run then has the Follow mode (hisar.follow), "mode follow"
    clearance 0                   # the tissue clearance, mm (hisar.keep_clear; 0: none), instead of the run's

The runner turns steps into the same commands the browser sends (hold messages at the browser's
10 Hz, gizmo updates at 30 Hz), counted in control cycles, so a script runs identically every time.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from hisar import commands as cmd
from hisar import hold
from hisar.follow import Instrument, follow_mode
from hisar.geometry import Geometry
from hisar.modes import Mode, by_script_name
from hisar.nogo import NoGoRegion
from hisar.transforms import make_pose, quat_wxyz, rotation_from_vector

HOLD_PERIOD = 1 / hold.BUTTON_HOLD_HZ  # s, as the browser's hold-to-move messages
GIZMO_PERIOD = 1 / hold.DRAG_UPDATE_HZ  # s, as the browser's drag updates
ARRIVAL_TIMEOUT = 20.0  # s, for home and goto
SETUP_VERBS = ("port", "start", "instrument", "clearance")


class ScriptError(ValueError):
    """A script line that cannot be run; the message names the file and line."""


@dataclass(frozen=True)
class Step:
    line: int
    verb: str
    args: tuple[str, ...]


def parse_script(text: str, name: str = "<script>") -> list[Step]:
    steps: list[Step] = []
    mode = Mode.TRANSLATE_GAZE
    for number, raw in enumerate(text.splitlines(), start=1):
        words = raw.split("#", 1)[0].split()
        if not words:
            continue
        step = Step(number, words[0].lower(), tuple(words[1:]))
        try:
            if step.verb in SETUP_VERBS and any(s.verb not in SETUP_VERBS for s in steps):
                raise ValueError(f"{step.verb} sets up the run: it comes before the first step")
            if step.verb in SETUP_VERBS and any(s.verb == step.verb for s in steps):
                raise ValueError(f"{step.verb} is given twice")
            if step.verb == "instrument":
                _instrument(step)
                follow_mode()  # a script with a second instrument may follow it
            if step.verb == "tool" and not any(s.verb == "instrument" for s in steps):
                raise ValueError("tool moves the second instrument: an instrument line sets it up first")
            mode = _check(step, mode)
        except ValueError as error:
            raise ScriptError(f"{name}:{number}: {error}") from None
        steps.append(step)
    return steps


def load_script(path: Path | str) -> list[Step]:
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as error:
        raise ScriptError(f"{path}: cannot read: {error}") from None
    return parse_script(text, str(path))


def _numbers(step: Step, count: int) -> list[float]:
    if len(step.args) != count:
        raise ValueError(f"{step.verb} takes {count} number(s), got {len(step.args)}")
    values = [float(a) for a in step.args]
    if not all(np.isfinite(values)):
        raise ValueError(f"{step.verb}: numbers must be finite")
    return values


def _check(step: Step, mode: Mode) -> Mode:
    """Validate one step (given the mode in force); returns the mode after it."""
    verb, args = step.verb, step.args
    if verb == "mode":
        chosen = by_script_name(args[0]) if len(args) == 1 else None
        if chosen is None:
            raise ValueError(f"mode takes one of {', '.join(m.spec.script_name for m in Mode)}")
        return chosen
    if verb == "jog":
        names = mode.spec.jog
        if len(args) != 2 or args[0] not in names:
            raise ValueError(f"in {mode.value}, jog takes a direction ({', '.join(names)}) and seconds")
        if not float(args[1]) > 0:
            raise ValueError("jog needs a positive duration")
    elif verb == "speed":
        (value,) = _numbers(step, 1)
        if not 0 < value <= 100:
            raise ValueError("speed is a percentage in (0, 100]")
    elif verb == "horizon":
        if args not in (("on",), ("off",)):
            raise ValueError("horizon takes on or off")
    elif verb == "wait":
        if _numbers(step, 1)[0] < 0:
            raise ValueError("wait needs a duration ≥ 0")
    elif verb == "gizmo":
        if _numbers(step, 7)[6] <= 0:
            raise ValueError("gizmo needs a positive duration")
    elif verb in ("store", "goto"):
        if len(args) != 1 or args[0] not in ("1", "2", "3"):
            raise ValueError(f"{verb} takes a view slot 1, 2 or 3")
    elif verb == "tool":
        if _numbers(step, 4)[3] <= 0:
            raise ValueError("tool needs a positive duration")
    elif verb == "instrument":
        _instrument(step)
    elif verb == "clearance":
        if not 0 <= _numbers(step, 1)[0] <= 100:
            raise ValueError("clearance takes the tissue clearance in mm, 0 (none) to 100")
    elif verb in SETUP_VERBS:
        _numbers(step, 3)
    elif verb == "nogo":
        _no_go(step)
    elif verb in ("stop", "resume", "home"):
        if args:
            raise ValueError(f"{verb} takes no arguments")
    else:
        raise ValueError(f"unknown step {verb!r}")
    return mode


def _no_go(step: Step) -> cmd.AddNoGo | cmd.ClearNoGo:
    """``nogo sphere X Y Z R``, ``nogo box X Y Z HX HY HZ`` (mm, in {b}) or ``nogo clear [N]``."""
    shape, numbers = (step.args[0], step.args[1:]) if step.args else ("", ())
    if shape == "clear" and len(numbers) <= 1:
        return cmd.ClearNoGo(int(numbers[0]) if numbers else None)
    counts = {"sphere": 4, "box": 6}
    if shape not in counts or len(numbers) != counts[shape]:
        raise ValueError("nogo takes sphere X Y Z R, box X Y Z HX HY HZ (mm) or clear [N]")
    values = _numbers(Step(step.line, step.verb, numbers), counts[shape])
    command = cmd.AddNoGo(shape, tuple(v * 1e-3 for v in values[:3]), tuple(v * 1e-3 for v in values[3:]))  # type: ignore[arg-type]
    NoGoRegion.of(command)  # (ValueError: a size or place no region has)
    return command


def _instrument(step: Step) -> Instrument:
    """A script's ``instrument`` line: its port and tip, mm in {b}."""
    values = np.array(_numbers(step, 6)) * 1e-3
    return Instrument(tuple(values[:3]), tuple(values[3:]))  # type: ignore[arg-type]


@dataclass(frozen=True)
class ScriptSetup:
    """A script's setup lines: where the trocar is and the start pose, each None if not given."""

    port: NDArray[np.float64] | None = None  # m, in {b}
    start: tuple[float, float, float] | None = None  # rad, θ1 θ2 θ3
    instrument: Instrument | None = None  # the second instrument at the start (placed at the first cycle)
    clearance: float | None = None  # m, the run's tissue clearance (0: none); None: the simulation's own

    @classmethod
    def of(cls, steps: list[Step]) -> ScriptSetup:
        values = {s.verb: [float(a) for a in s.args] for s in steps if s.verb in SETUP_VERBS}
        port = np.array(values["port"]) * 1e-3 if "port" in values else None
        start = tuple(np.deg2rad(values["start"]).tolist()) if "start" in values else None
        instrument = next((_instrument(s) for s in steps if s.verb == "instrument"), None)
        clearance = values["clearance"][0] * 1e-3 if "clearance" in values else None
        return cls(port, start, instrument, clearance)  # type: ignore[arg-type]

    def q0(self, geometry: Geometry) -> NDArray[np.float64] | None:
        """The arm's start pose (None: home): the geometry's home with θ1, θ2, θ3 replaced; the plant
        solves the passive θ4, θ5."""
        if self.start is None:
            return None
        q = geometry.q_home.copy()
        for name, value in zip(("torso", "shoulder", "elbow"), self.start, strict=True):
            q[geometry.arm_spec.index(name)] = value
        return q


class ScriptRunner:
    """A command source for the control loop: :meth:`commands` is called at the start of each cycle."""

    def __init__(self, steps: list[Step], rate_hz: float) -> None:
        self.rate_hz = rate_hz
        self._plan = self._run(steps)
        self._due: list[cmd.Command] = []
        self._teleop = None
        self.finished = False
        self.current_line = 0

    def _tool(self, displacement: list[float], seconds: float) -> Iterator[list[cmd.Command]]:
        """Move the instrument's tip in a straight line, updated at the rate of a drag (GIZMO_PERIOD)."""
        instrument = self._teleop.instrument
        assert instrument is not None  # (parse_script: the instrument line comes first)
        start, d = np.array(instrument.tip), np.array(displacement) * 1e-3
        total, every = self._cycles(seconds), self._cycles(GIZMO_PERIOD)
        for k in range(1, total + 1):
            if k % every == 0 or k == total:
                tip = tuple((start + d * k / total).tolist())
                yield [cmd.MoveInstrument(instrument.port, tip)]  # type: ignore[arg-type]
            else:
                yield []

    def commands(self, cycle: int, teleop) -> list[cmd.Command]:  # type: ignore[no-untyped-def]
        """The commands to apply at the start of this cycle."""
        self._teleop = teleop
        if self.finished:
            return []
        try:
            return next(self._plan)
        except StopIteration:
            self.finished = True
            return []

    def _cycles(self, seconds: float) -> int:
        return max(1, round(seconds * self.rate_hz))

    def _run(self, steps: list[Step]) -> Iterator[list[cmd.Command]]:
        """One list of commands per cycle, step after step."""
        mode = Mode.TRANSLATE_GAZE
        for step in steps:
            self.current_line = step.line
            verb, args = step.verb, step.args
            if verb == "instrument":  # the teleoperator's, not the simulation's: placed at the first cycle
                instrument = _instrument(step)
                yield [cmd.MoveInstrument(instrument.port, instrument.tip)]
            elif verb in SETUP_VERBS:  # read by whoever built the simulation (ScriptSetup)
                continue
            if verb == "mode":
                mode = Mode(by_script_name(args[0]))
                yield [cmd.SetMode(mode)]
            elif verb == "speed":
                yield [cmd.SetSpeed(float(args[0]) / 100)]
            elif verb == "horizon":
                yield [cmd.SetHorizon(args[0] == "on")]
            elif verb == "stop":
                yield [cmd.Stop("script")]
            elif verb == "resume":
                yield [cmd.Resume()]
            elif verb == "store":
                yield [cmd.StoreView(int(args[0]))]
            elif verb == "nogo":
                yield [_no_go(step)]
            elif verb == "wait":
                for _ in range(self._cycles(float(args[0])) if float(args[0]) > 0 else 0):
                    yield []
            elif verb == "jog":
                direction = mode.spec.jog[args[0]]
                total, every = self._cycles(float(args[1])), self._cycles(HOLD_PERIOD)
                for k in range(total):
                    yield [cmd.Jog(direction, "hold")] if k % every == 0 else []
                yield [cmd.Jog(direction, "release")]
                yield from self._until_idle(2.0)
            elif verb == "tool":
                yield from self._tool([float(a) for a in args[:3]], float(args[3]))
            elif verb == "gizmo":
                yield from self._drag([float(a) for a in args[:6]], float(args[6]))
            elif verb in ("home", "goto"):
                yield [cmd.Home() if verb == "home" else cmd.GoToView(int(args[0]))]
                yield from self._until_idle(ARRIVAL_TIMEOUT)

    def _until_idle(self, timeout: float) -> Iterator[list[cmd.Command]]:
        for _ in range(self._cycles(timeout)):
            if self._teleop is None or self._teleop.motion in ("idle", "stopped"):
                return
            yield []

    def _drag(self, displacement: list[float], seconds: float) -> Iterator[list[cmd.Command]]:
        start = self._teleop.gaze_pose()
        d = np.array(displacement[:3]) * 1e-3
        r = np.deg2rad(displacement[3:])
        total, every = self._cycles(seconds), self._cycles(GIZMO_PERIOD)

        def target(fraction: float, phase: str) -> cmd.GizmoTarget:
            T = start @ make_pose(rotation_from_vector(fraction * r), fraction * d)
            return cmd.GizmoTarget(tuple(T[:3, 3]), tuple(quat_wxyz(T[:3, :3])), phase)  # type: ignore[arg-type]

        yield [target(0.0, "start")]
        for k in range(1, total + 1):
            yield [target(k / total, "update")] if k % every == 0 or k == total else []
        for k in range(self._cycles(2.0)):  # hold the final target until the arm gets there
            yield [target(1.0, "update")] if k % every == 0 else []
        yield [target(1.0, "end")]
