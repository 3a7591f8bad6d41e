"""The kinds of motion a teleoperator runs, one class each, behind one :class:`Motion` protocol.

A motion turns what the operator asked for into this cycle's task and the gaze displacement it
commands (:class:`MotionStep`), and says when it is over. The teleoperator holds at most one active
motion and knows nothing of their kinds beyond this protocol:

==============  ============  ===============================================  =========================
motion          name          each cycle                                       ends
==============  ============  ===============================================  =========================
:class:`Jog`    ``jog``       ramps to the jog speed along a direction         released (after a click
                                                                               step), or its hold lost
:class:`Drag`   ``gizmo``     toward the dragged gizmo's pose, the mode's DOF  released, or updates lost
:class:`JointGoal` ``home``,  a joint-space step toward the stored joints      arrived, or stuck 2 s
                ``view N``
:class:`CentreGoal` ``centre`` the gaze point toward a clicked point           centred, or no headway
==============  ============  ===============================================  =========================

Follow is not one of them: it is what the Follow mode does when no motion is active (hisar.follow).
Time is counted in control cycles, never read from a clock, so that a recorded session replays exactly.
"""

from __future__ import annotations

from typing import Any, Literal, NamedTuple, Protocol

import numpy as np
from numpy.typing import NDArray

from hisar.modes import Mode, ModeSpec
from hisar.tasks import ViewTask, joint_goal
from hisar.transforms import Mat, pose_displacement
from hisar.weights import Weights

HeldBy = Literal["jog", "drag"]  # the hold signal a motion lives on (the dead-man's)
STEER_COS = float(np.cos(np.deg2rad(30)))  # a jog whose direction turns less than this goes on
_ZERO6 = np.zeros(6)
_ZERO6.setflags(write=False)

# Plain words for the surgeon: the dead-man fired because the page stopped saying "still held".
HOLD_LOST = (
    "The arm stopped: this page stopped telling it that the button or key is held "
    "(connection lost, tab closed, or the window left). Press and hold again to move."
)
DRAG_LOST = "drag stopped: no gizmo update arrived"


class MotionStep(NamedTuple):
    """One cycle of a motion: its task (None: hold still), the Δᵍx_d it commands, and whether it ended."""

    task: ViewTask | None
    commanded: NDArray[np.float64]  # the gaze frame's commanded displacement this cycle (m, rad, in {g})
    refusal: str | None = None  # why it ended, for the operator, if it ended short of its aim
    ended: bool = False
    why: str | None = None  # for a drag ended under the operator's hand: why (its updates are refused)


IDLE = MotionStep(None, _ZERO6)
DONE = MotionStep(None, _ZERO6, ended=True)


class Teleoperator(Protocol):
    """What a motion reads of the teleoperator that runs it (hisar.teleop.Teleoperator)."""

    limits: Any  # hisar.teleop.TeleopLimits: speeds, timeouts, tolerances
    dt: float  # s, the control period
    cycle_index: int
    speed_fraction: float
    weights: Weights
    sim: Any  # hisar.simulation.Simulation

    @property
    def spec(self) -> ModeSpec: ...
    @property
    def mode_speed(self) -> float: ...
    @property
    def gaze_distance(self) -> float: ...
    def gaze_pose(self) -> Mat: ...
    def mode_task(self, increment: NDArray[np.float64], mode: Mode | None = None) -> ViewTask: ...
    def mode_part(self, delta_g: NDArray[np.float64]) -> NDArray[np.float64]: ...


class Motion(Protocol):
    """An active motion of the teleoperator."""

    name: str  # what TeleopReport.motion says while it runs

    @property
    def held_by(self) -> HeldBy | None:
        """The hold signal it lives on now ("jog" while held, "drag"), or None."""
        ...

    def step(self, teleop: Teleoperator) -> MotionStep:
        """This cycle: the task and commanded gaze displacement, or the end of the motion."""
        ...


class Jog:
    """Hold-to-move along a direction of the mode's frame, with a speed ramp and a dead-man.

    A release ends it only once it has moved a click step (a click is one step), ramping down as it
    ramped up; an analog deflection (``scale`` < 1) is a fraction of the jog speed.
    """

    name = "jog"

    def __init__(self, direction: NDArray[np.float64], cycle: int, scale: float = 1.0) -> None:
        self.direction = direction  # unit 6-vector in the mode's frame
        self.last_hold = cycle  # cycle of the last hold message
        self.scale = scale
        self.speed = 0.0  # current, ramping up
        self.traveled = 0.0
        self.released = False

    @property
    def held_by(self) -> HeldBy | None:
        return None if self.released else "jog"

    def renew(self, direction: NDArray[np.float64], cycle: int, scale: float) -> bool:
        """A hold message: True if it keeps this jog going (the same direction, or a steer under 30°)."""
        if np.allclose(self.direction, direction):
            self.last_hold, self.released, self.scale = cycle, False, scale
            return True
        if not self.released and float(self.direction @ direction) > STEER_COS:
            # A stick turning a little keeps the motion going (a button's new direction is ≥ 45° away).
            self.direction, self.last_hold, self.scale = direction, cycle, scale
            return True
        return False

    def step(self, teleop: Teleoperator) -> MotionStep:
        limits, spec, dt = teleop.limits, teleop.spec, teleop.dt
        if not self.released and teleop.cycle_index - self.last_hold > limits.hold_timeout / dt:
            return MotionStep(None, _ZERO6, HOLD_LOST, ended=True, why="no hold signal")
        full = spec.max_speed * teleop.speed_fraction  # (Teleoperator.mode_speed)
        accel = full * dt / limits.ramp_time
        top = full * self.scale
        if self.released and self.traveled >= spec.click_step:
            self.speed = max(0.0, self.speed - accel)  # released: ramp down as it ramped up
            if self.speed == 0.0:
                return DONE
        elif self.speed > top:  # the deflection was eased: slow down at the ramp's rate
            self.speed = max(top, self.speed - accel)
        else:
            self.speed = min(top, self.speed + accel)
        distance = self.speed * dt
        step = self.direction * distance
        self.traveled += distance
        commanded = step if spec.frame == "g" else spec.to_gaze(step, teleop.gaze_distance)
        return MotionStep(teleop.mode_task(step), commanded)


class Drag:
    """Toward the dragged gizmo's gaze pose, in the mode's DOF only, at most at the gizmo's speed."""

    name = "gizmo"
    held_by: HeldBy | None = "drag"

    def __init__(self, start: Mat, cycle: int) -> None:
        self.start = start  # gaze pose at drag start
        self.target = start
        self.last_update = cycle

    def step(self, teleop: Teleoperator) -> MotionStep:
        if teleop.cycle_index - self.last_update > teleop.limits.drag_timeout / teleop.dt:
            return MotionStep(None, _ZERO6, DRAG_LOST, ended=True, why="no gizmo update arrived")
        spec = teleop.spec
        masked = teleop.mode_part(pose_displacement(teleop.gaze_pose(), self.target))
        top = teleop.mode_speed * teleop.limits.gizmo_speed_factor * teleop.dt
        part = masked[:3] if spec.linear else masked[3:]
        size = np.linalg.norm(part)
        if size > top:
            masked *= top / size
        return MotionStep(teleop.mode_task(spec.from_gaze(masked, teleop.gaze_distance)), masked)


class JointGoal:
    """Going home or to a stored view: joint-space steps at ``joint_goal_speed`` (the fulcrum still holds)."""

    held_by: HeldBy | None = None
    STUCK_S = 2.0  # s without getting closer before the goal is given up as unreachable

    def __init__(self, name: str, q_goal: NDArray[np.float64]) -> None:
        self.name = name  # "home", "view 1", ...
        self.q_goal = q_goal
        self.best_distance = np.inf
        self.best_cycle = 0

    def step(self, teleop: Teleoperator) -> MotionStep:
        limits = teleop.limits
        q = teleop.sim.plant.q
        distance = float(np.max(np.abs(self.q_goal - q)))
        if distance < limits.joint_goal_tolerance:
            return DONE
        if distance < self.best_distance - 1e-6:
            self.best_distance, self.best_cycle = distance, teleop.cycle_index
        elif teleop.cycle_index - self.best_cycle > self.STUCK_S / teleop.dt:
            refusal = f"{self.name} not reachable from here (stuck {np.rad2deg(distance):.1f}° away)"
            return MotionStep(None, _ZERO6, refusal, ended=True)
        top = limits.joint_goal_speed * teleop.dt
        step = np.clip(self.q_goal - q, -top, top)
        return MotionStep(joint_goal(step, smoothing=teleop.weights.smooth, weights=teleop.weights), _ZERO6)


class CentreGoal:
    """Move the gaze point toward a clicked point: a translate-gaze task in all three directions (the
    gaze point rides on the scope, so reaching it centres the point at the viewing distance)."""

    name = "centre"
    held_by: HeldBy | None = None

    def __init__(self, point: NDArray[np.float64]) -> None:
        self.point = point  # in {b}
        self.best_distance = np.inf
        self.best_cycle = 0

    def step(self, teleop: Teleoperator) -> MotionStep:
        limits = teleop.limits
        g = teleop.gaze_pose()
        error = g[:3, :3].T @ (self.point - g[:3, 3])  # in the gaze frame
        distance = float(np.linalg.norm(error))
        if distance < limits.centre_tolerance:
            return DONE
        if distance < self.best_distance - 1e-5:
            self.best_distance, self.best_cycle = distance, teleop.cycle_index
        elif teleop.cycle_index - self.best_cycle > limits.centre_patience / teleop.dt:
            refusal = (
                f"cannot centre on that point: the port and the joint limits leave the gaze point "
                f"{distance * 1e3:.0f} mm from it"
            )
            return MotionStep(None, _ZERO6, refusal, ended=True)
        speed = Mode.TRANSLATE_GAZE.spec.max_speed * teleop.speed_fraction
        step = error * min(1.0, speed * teleop.dt / distance)
        increment = np.concatenate([step, np.zeros(3)])
        return MotionStep(teleop.mode_task(increment, mode=Mode.TRANSLATE_GAZE), increment)
