"""The teleoperator: operator commands in, one view task per control cycle out.

It turns what a GUI (or a script) asks for into the per-cycle increments Δx_d of the Appendix I
tasks: jogging at a speed (hold-to-move, with a dead-man timeout), tracking a dragged gizmo target,
or moving in joint space to the home pose or a saved view. It is deterministic: time is counted in
control cycles, never read from a clock, so a recorded command sequence replays exactly.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hisar import commands as cmd
from hisar import hold
from hisar.control.constraints import SingularityDamper
from hisar.follow import FOLLOW, FollowLaw, Instrument, TipInImage, follow_mode, follow_task, tip_in_image
from hisar.modes import Mode, ModeSpec
from hisar.port import PORT_MODELS
from hisar.simulation import CycleReport, Simulation, fulcrum_point_motion
from hisar.singularity import singularity_distance as torso_axis_distance_of
from hisar.tasks import ViewTask, build_task, joint_goal
from hisar.transforms import Mat, make_pose, pose_displacement, rotation_from_quat_wxyz, rotation_from_vector
from hisar.weights import PAPER_WEIGHTS, Weights, task_row_errors

DEG = np.pi / 180
GIZMO_WORLD = 10.0  # m: a gizmo pose further than this from {b} is garbage, not a far target
MIN_JOG_ENTRY = 1e-6  # a jog direction whose largest entry is below this is no direction


@dataclass(frozen=True)
class TeleopLimits:
    """Speeds and timeouts of the operator interface (SI units).

    Each mode's full speed and click step are in its spec (ModeSpec.max_speed, .click_step).
    """

    ramp_time: float = 0.15  # s from rest to the jog speed
    hold_timeout: float = hold.HOLD_TIMEOUT_S  # s without a hold message before a jog stops (dead-man)
    drag_timeout: float = hold.DRAG_TIMEOUT_S  # s without a gizmo update before a drag stops (dead-man)
    gizmo_speed_factor: float = 2.0  # the gizmo may drive this much faster than a jog
    gizmo_reach: float = 0.10  # m, a drag target further than this from the drag start is clamped
    gizmo_turn: float = 60 * DEG  # rad, likewise for rotations
    centre_tolerance: float = 0.0005  # m: the clicked point is centred when the gaze point is this close
    centre_patience: float = 1.0  # s without getting closer before a centring is given up as unreachable
    joint_goal_speed: float = 0.4  # rad/s, going home or to a saved view
    joint_goal_tolerance: float = 1e-4  # rad, arrived
    view_slots: int = 3


# Plain words for the surgeon: the dead-man fired because the page stopped saying "still held".
HOLD_LOST = (
    "The arm stopped: this page stopped telling it that the button or key is held "
    "(connection lost, tab closed, or the window left). Press and hold again to move."
)
STEER_COS = float(np.cos(np.deg2rad(30)))  # a jog whose direction turns less than this goes on
DRAG_LOST = "drag stopped: no gizmo update arrived"


@dataclass
class _Jog:
    direction: NDArray[np.float64]  # unit 6-vector in the mode's frame
    last_hold: int  # cycle of the last hold message
    speed: float = 0.0  # current, ramping up
    traveled: float = 0.0
    released: bool = False
    scale: float = 1.0  # fraction of the mode's jog speed (an analog deflection; 1 for a button)


@dataclass
class _Drag:
    start: Mat  # gaze pose at drag start
    target: Mat
    last_update: int


@dataclass
class _JointGoal:
    name: str
    q_goal: NDArray[np.float64]
    best_distance: float = np.inf
    best_cycle: int = 0


@dataclass
class _CentreGoal:
    point: NDArray[np.float64]  # in {b}
    best_distance: float = np.inf
    best_cycle: int = 0


@dataclass(frozen=True)
class TeleopReport:
    """One cycle of teleoperation, for the GUI, recordings and checks."""

    cycle: int
    mode: Mode
    motion: str  # "idle", "jog", "gizmo", "home", "view 1", ...
    delta_g_x_d: NDArray[np.float64]  # this cycle's commanded gaze displacement (gaze frame, m/rad)
    delta_g_x: NDArray[np.float64]  # what the gaze frame actually did (its own frame)
    tracking_error: NDArray[np.float64]  # Σ(actual − commanded) since the motion began (m, rad)
    # ‖tracking_error‖ over the H, M and L rows of the mode's task-frame objective (m, rotations as
    # arcs at the gaze distance): the trade-off the weights make (Section 4), see Teleoperator.row_errors
    row_errors: tuple[float, float, float]
    fulcrum_motion: NDArray[np.float64]  # the instrument's point at the fulcrum this cycle, in {f} (m)
    singularity_distance: float  # m, Eq. (9) (Eq. 9' on the 8-axis arm): the wrist from the torso axis
    blocked_by: tuple[str, ...]  # limits the commanded motion is pressing against
    refusal: str | None  # why motion was refused or stopped this cycle, if it was
    cycle_report: CycleReport
    stopped: str | None = None  # why motion is latched off until Resume, if it is
    instrument: Instrument | None = None  # the second instrument (hisar.follow), if there is one
    instrument_view: TipInImage | None = None  # its tip in the image, from the plant's true joints


class Teleoperator:
    """Commands in, Simulation cycles out. Call :meth:`submit` for commands, :meth:`cycle` per period."""

    def __init__(self, sim: Simulation, limits: TeleopLimits | None = None) -> None:
        self.sim = sim
        self.limits = limits or TeleopLimits()
        self.dt = sim.dt
        self.mode = Mode.TRANSLATE_GAZE
        self.speed_fraction = 0.5
        self.horizon = False
        self.weights: Weights = PAPER_WEIGHTS
        self.home_q = sim.plant.q
        self.views: dict[int, NDArray[np.float64]] = {}
        self.cycle_index = 0
        self._jog: _Jog | None = None
        self._drag: _Drag | None = None
        self._goal: _JointGoal | None = None
        self._centre: _CentreGoal | None = None
        self._tracking_error = np.zeros(6)
        self._pending_refusal: str | None = None
        self.stopped: str | None = None  # why motion is latched off until Resume, if it is
        self._drag_cancelled: str | None = None  # why the current drag was ended before its release
        self._near_singularity = False
        self.instrument: Instrument | None = None  # the second instrument, as last placed
        self._follow = FollowLaw()

    def settings(self) -> dict[str, Any]:
        """The operator settings a replay must start from (JSON-ready)."""
        return {
            "mode": self.mode.value,
            "speed_fraction": self.speed_fraction,
            "horizon": self.horizon,
            "weights": self.weights.to_json(),
            "home_q": self.home_q.tolist(),
            "views": {str(k): v.tolist() for k, v in self.views.items()},
            "stopped": self.stopped,
            # Only a run with a second instrument has it, so that every other session is as it was.
            **({"instrument": [self.instrument.port, self.instrument.tip]} if self.instrument else {}),
        }

    def apply_settings(self, settings: dict[str, Any]) -> None:
        if "instrument" in settings:  # first: placing it registers the Follow mode the settings may name
            port, tip = settings["instrument"]
            self._apply(cmd.MoveInstrument(tuple(port), tuple(tip)))
        self.mode = Mode(settings["mode"])
        self.speed_fraction = float(settings["speed_fraction"])
        self.horizon = bool(settings["horizon"])
        # Sessions recorded before the weights were live ran at the paper's.
        self.weights = Weights.from_json(settings["weights"]) if "weights" in settings else PAPER_WEIGHTS
        self.home_q = np.array(settings["home_q"], dtype=float)
        self.views = {int(k): np.array(v, dtype=float) for k, v in settings["views"].items()}
        self.stopped = settings["stopped"]

    def end_motion(self) -> None:
        """End any motion now (no latch) and forget how the last one ended: a recording starts here."""
        self._end_motion()
        self._drag_cancelled = None

    # -- commands ---------------------------------------------------------------------------

    @property
    def motion(self) -> str:
        if self._jog:
            return "jog"
        if self._drag:
            return "gizmo"
        if self._goal:
            return self._goal.name
        if self._centre:
            return "centre"
        if self._following and self._follow.moving:
            return "follow"
        return "stopped" if self.stopped else "idle"

    def submit(self, command: cmd.Command) -> str | None:
        """Apply a command now; returns why it was refused, or None. Never raises on bad input."""
        try:
            refusal = self._apply(command)
        except (TypeError, ValueError, AttributeError, KeyError, OverflowError) as error:
            # Malformed values (a mode that does not exist, a direction of strings): refuse, change nothing.
            refusal = f"malformed {type(command).__name__}: {error}"
        if refusal:
            self._pending_refusal = refusal
        return refusal

    def _apply(self, command: cmd.Command) -> str | None:
        if isinstance(command, cmd.Stop):
            self._end_motion("stopped")
            self.stopped = command.reason
            return None
        if isinstance(command, cmd.Resume):
            self.stopped = None
            return None
        if isinstance(command, cmd.SetMode):
            mode = Mode(command.mode)
            if mode is not self.mode:
                self._end_motion("the mode changed")
                self.mode = mode
            return None
        if isinstance(command, cmd.SetSpeed):
            if not np.isfinite(command.fraction) or not 0 < command.fraction <= 1:
                return f"speed must be in (0, 1], got {command.fraction}"
            self.speed_fraction = float(command.fraction)
            return None
        if isinstance(command, cmd.SetHorizon):
            self.horizon = bool(command.enabled)
            return None
        if isinstance(command, cmd.SetPortModel):
            if command.model not in PORT_MODELS:
                return f"port model must be one of {', '.join(PORT_MODELS)}, got {command.model!r}"
            self.sim.plant.switch_port(command.model)  # continuous: any motion goes on through it
            return None
        if isinstance(command, cmd.SetWeights):
            if not isinstance(command.weights, Weights):
                return f"weights must be a Weights, got {command.weights!r}"
            self.weights = command.weights  # valid by construction; the next cycle's task reads them
            return None
        if isinstance(command, cmd.Jog):
            return self._jog_command(command)
        if isinstance(command, cmd.GizmoTarget):
            return self._gizmo_command(command)
        if isinstance(command, cmd.HoldLost):
            return self._hold_lost(command.motion)
        if isinstance(command, cmd.CentreOn):
            return self._centre_command(command)
        if isinstance(command, cmd.MoveInstrument):
            return self._instrument_command(command)
        if self.stopped and isinstance(command, (cmd.Home, cmd.GoToView)):
            return self._stopped_refusal()
        if isinstance(command, cmd.Home):
            self._end_motion()
            self._goal = _JointGoal("home", self.home_q.copy())
            return None
        if isinstance(command, cmd.StoreView):
            if not isinstance(command.slot, int) or not 1 <= command.slot <= self.limits.view_slots:
                return f"no view slot {command.slot}"
            self.views[command.slot] = self.sim.plant.q
            return None
        if isinstance(command, cmd.GoToView):
            if command.slot not in self.views:
                return f"view {command.slot} has not been stored"
            self._end_motion()
            self._goal = _JointGoal(f"view {command.slot}", self.views[command.slot].copy())
            return None
        return f"unknown command {type(command).__name__}"

    def _jog_command(self, command: cmd.Jog) -> str | None:
        dofs = self.spec.dofs
        direction = np.asarray(command.direction, dtype=float)
        if (
            direction.shape != (len(dofs),)
            or not np.all(np.isfinite(direction))
            or np.max(np.abs(direction), initial=0.0) < MIN_JOG_ENTRY  # (a subnormal's norm underflows to 0)
        ):
            return f"a {self.mode.value} jog takes {len(dofs)} direction entries, got {command.direction}"
        if command.phase == "release":
            if self._jog is not None:
                self._jog.released = True
            return None
        if self.stopped:
            return self._stopped_refusal()
        six = np.zeros(6)
        six[list(dofs)] = np.clip(direction, -1.0, 1.0)
        # An analog device's deflection, the length of the direction (up to 1), is the fraction of the
        # jog speed; a button's ±1 gives exactly 1.0, so a digital jog runs exactly as before.
        length = float(np.linalg.norm(six))
        scale = min(1.0, length)
        six /= length
        jog = self._jog
        if jog is not None and np.allclose(jog.direction, six):
            jog.last_hold, jog.released, jog.scale = self.cycle_index, False, scale
            return None
        if jog is not None and not jog.released and float(jog.direction @ six) > STEER_COS:
            # A stick turning a little keeps the motion going (a button's new direction is ≥ 45° away).
            jog.direction, jog.last_hold, jog.scale = six, self.cycle_index, scale
            return None
        self._end_motion()
        self._jog = _Jog(direction=six, last_hold=self.cycle_index, scale=scale)
        return None

    def _centre_command(self, command: cmd.CentreOn) -> str | None:
        point = np.asarray(command.point, dtype=float)
        if point.shape != (3,) or not np.all(np.isfinite(point)) or np.any(np.abs(point) > GIZMO_WORLD):
            return f"cannot centre on {command.point}: not a point near the robot"
        if self.stopped:
            return self._stopped_refusal()
        self._end_motion()
        self._centre = _CentreGoal(point)
        return None

    def _instrument_command(self, command: cmd.MoveInstrument) -> str | None:
        instrument = Instrument(command.port, command.tip)  # (ValueError: refused as malformed)
        if np.any(np.abs(instrument.port) > GIZMO_WORLD) or np.any(np.abs(instrument.tip) > GIZMO_WORLD):
            return f"the instrument is not within {GIZMO_WORLD:.0f} m of the robot"
        if self.instrument is None:
            follow_mode()  # a run with a second instrument has the Follow mode
        self.instrument = instrument
        return None

    @property
    def _following(self) -> bool:
        return self.mode.value == FOLLOW.name and self.instrument is not None and not self.stopped

    def _follow_step(self) -> tuple[ViewTask | None, NDArray[np.float64], str | None]:
        """The Follow mode's cycle: the tip's image error, as the controller reads the joints, through
        the visual-servo law (hisar.follow) into a {g} displacement; the horizon kept level."""
        assert self.instrument is not None
        view = tip_in_image(self.sim.kinematics().poses["c"], self.instrument.tip, self.sim.geometry.angle_of_view)
        increment = self._follow.step(view, self.dt, self._mode_speed())
        if not self._follow.moving:
            return None, np.zeros(6), None
        return (
            follow_task(increment, self._gaze_distance, smoothing=self.weights.smooth, weights=self.weights),
            increment,
            None,
        )

    def _centre_step(self) -> tuple[ViewTask | None, NDArray[np.float64], str | None]:
        """Move the gaze point toward the clicked point: a translate-gaze task in all three directions
        (the gaze point rides on the scope, so reaching it centres the point at the viewing distance)."""
        goal, zero = self._centre, np.zeros(6)
        assert goal is not None
        g = self.gaze_pose()
        error = g[:3, :3].T @ (goal.point - g[:3, 3])  # in the gaze frame
        distance = float(np.linalg.norm(error))
        if distance < self.limits.centre_tolerance:
            self._end_motion()
            return None, zero, None
        if distance < goal.best_distance - 1e-5:
            goal.best_distance, goal.best_cycle = distance, self.cycle_index
        elif self.cycle_index - goal.best_cycle > self.limits.centre_patience / self.dt:
            self._end_motion()
            return (
                None,
                zero,
                (
                    f"cannot centre on that point: the port and the joint limits leave the gaze point "
                    f"{distance * 1e3:.0f} mm from it"
                ),
            )
        step = error * min(1.0, Mode.TRANSLATE_GAZE.spec.max_speed * self.speed_fraction * self.dt / distance)
        increment = np.concatenate([step, np.zeros(3)])
        task = build_task(
            Mode.TRANSLATE_GAZE,
            increment,
            horizon=self.horizon,
            smoothing=self.weights.smooth,
            gaze_distance=self._gaze_distance,
            weights=self.weights,
        )
        return task, increment, None

    @property
    def held_motion(self) -> str | None:
        """The motion that lives on hold signals now: "jog" (held, not released), "drag", or None."""
        if self._jog is not None and not self._jog.released:
            return "jog"
        return "drag" if self._drag is not None else None

    def _hold_lost(self, motion: str) -> str | None:
        if motion not in ("jog", "drag"):
            raise ValueError(f"no motion {motion!r}")
        if motion != self.held_motion:
            return None  # it ended meanwhile
        if motion == "jog":
            self._end_motion("no hold signal")
            return HOLD_LOST
        self._end_motion("no gizmo update arrived")
        return DRAG_LOST

    def _gizmo_command(self, command: cmd.GizmoTarget) -> str | None:
        position = np.asarray(command.position, dtype=float)
        wxyz = np.asarray(command.wxyz, dtype=float)
        if (
            position.shape != (3,)
            or wxyz.shape != (4,)
            or not (np.all(np.isfinite(position)) and np.all(np.isfinite(wxyz)))
        ):
            return "gizmo pose must be finite"
        if np.any(np.abs(position) > GIZMO_WORLD) or np.any(np.abs(wxyz) > GIZMO_WORLD):
            return f"gizmo pose is not within {GIZMO_WORLD:.0f} m of the robot"
        if command.phase == "end":
            if self._drag is not None:
                self._end_motion()
            self._drag_cancelled = None
            return None
        if self.stopped:
            return self._stopped_refusal()
        norm = np.linalg.norm(wxyz)
        if not np.isfinite(norm) or norm < 1e-9:
            return "gizmo orientation is not a rotation"
        if command.phase != "start" and self._drag is None and self._drag_cancelled:
            # The drag was ended under the operator's hand: only a new drag may move again.
            return f"drag ended ({self._drag_cancelled}): release the gizmo and drag again"
        if command.phase == "start" or self._drag is None:
            self._end_motion()
            self._drag_cancelled = None
            self._drag = _Drag(self.gaze_pose(), self.gaze_pose(), self.cycle_index)
        target = make_pose(rotation_from_quat_wxyz(wxyz / norm), position)
        self._drag.target = self._project_target(self._drag.start, target)
        self._drag.last_update = self.cycle_index
        return None

    def _project_target(self, start: Mat, target: Mat) -> Mat:
        """Keep only the mode's DOF of the drag (in the gaze frame at drag start), within reach."""
        masked = self._mode_part(pose_displacement(start, target))
        lin, ang = np.linalg.norm(masked[:3]), np.linalg.norm(masked[3:])
        if lin > self.limits.gizmo_reach:
            masked[:3] *= self.limits.gizmo_reach / lin
        if ang > self.limits.gizmo_turn:
            masked[3:] *= self.limits.gizmo_turn / ang
        return start @ make_pose(rotation_from_vector(masked[3:]), masked[:3])

    def _end_motion(self, why: str | None = None) -> None:
        if self._drag is not None and why:
            self._drag_cancelled = why
        self._jog = self._drag = self._goal = self._centre = None
        self._tracking_error = np.zeros(6)
        self._follow.reset()

    def _stopped_refusal(self) -> str:
        return f"motion is stopped ({self.stopped}): press Resume first"

    def protective_stop(self, reason: str) -> None:
        """Latch a stop for a fault: motion ends now and waits for an explicit Resume."""
        self._end_motion("protective stop")
        self.stopped = f"protective stop: {reason}"

    # -- the cycle --------------------------------------------------------------------------

    @property
    def spec(self) -> ModeSpec:
        """The current mode's spec: its DOF, frame, speeds (hisar.modes)."""
        return self.mode.spec

    def gaze_pose(self) -> Mat:
        return self.sim.kinematics().poses["g"]

    def _mode_speed(self) -> float:
        return self.spec.max_speed * self.speed_fraction

    def _increment(self) -> tuple[ViewTask | None, NDArray[np.float64], str | None]:
        """This cycle's task, its commanded gaze displacement, and a refusal if a motion ended."""
        zero = np.zeros(6)
        if self._jog is not None:
            jog = self._jog
            if self.cycle_index - jog.last_hold > self.limits.hold_timeout / self.dt and not jog.released:
                self._end_motion("no hold signal")
                return None, zero, HOLD_LOST
            full = self._mode_speed()
            accel = full * self.dt / self.limits.ramp_time
            top = full * jog.scale
            if jog.released and jog.traveled >= self.spec.click_step:
                jog.speed = max(0.0, jog.speed - accel)  # released: ramp down as it ramped up
                if jog.speed == 0.0:
                    self._end_motion()
                    return None, zero, None
            elif jog.speed > top:  # the deflection was eased: slow down at the ramp's rate
                jog.speed = max(top, jog.speed - accel)
            else:
                jog.speed = min(top, jog.speed + accel)
            distance = jog.speed * self.dt
            step = jog.direction * distance
            jog.traveled += distance
            return self._task(step), self.spec.to_gaze(step, self._gaze_distance), None
        if self._drag is not None:
            drag = self._drag
            if self.cycle_index - drag.last_update > self.limits.drag_timeout / self.dt:
                self._end_motion("no gizmo update arrived")
                return None, zero, DRAG_LOST
            masked = self._mode_part(pose_displacement(self.gaze_pose(), drag.target))
            top = self._mode_speed() * self.limits.gizmo_speed_factor * self.dt
            part = masked[:3] if self.spec.linear else masked[3:]
            size = np.linalg.norm(part)
            if size > top:
                masked *= top / size
            return self._task(self.spec.from_gaze(masked, self._gaze_distance)), masked, None
        if self._centre is not None:
            return self._centre_step()
        if self._goal is None and self._following:
            return self._follow_step()
        if self._goal is not None:
            goal = self._goal
            q = self.sim.plant.q
            distance = float(np.max(np.abs(goal.q_goal - q)))
            if distance < self.limits.joint_goal_tolerance:
                self._end_motion()
                return None, zero, None
            if distance < goal.best_distance - 1e-6:
                goal.best_distance, goal.best_cycle = distance, self.cycle_index
            elif self.cycle_index - goal.best_cycle > 2.0 / self.dt:
                self._end_motion()
                return None, zero, f"{goal.name} not reachable from here (stuck {np.rad2deg(distance):.1f}° away)"
            step = np.clip(
                goal.q_goal - q, -self.limits.joint_goal_speed * self.dt, self.limits.joint_goal_speed * self.dt
            )
            return joint_goal(step, smoothing=self.weights.smooth, weights=self.weights), zero, None
        return None, zero, None

    @property
    def _gaze_distance(self) -> float:
        return self.sim.geometry.gaze_distance

    def _task(
        self, increment: NDArray[np.float64], horizon: bool | None = None, smoothing: float | None = None
    ) -> ViewTask:
        """This cycle's task for an increment in the mode's frame, at the weights in force."""
        horizon = self.horizon if horizon is None else horizon
        smoothing = self.weights.smooth if smoothing is None else smoothing
        return build_task(
            self.mode,
            increment,
            horizon=horizon,
            smoothing=smoothing,
            gaze_distance=self._gaze_distance,
            weights=self.weights,
        )

    def row_errors(self, tracking_error: NDArray[np.float64]) -> tuple[float, float, float]:
        """The (H, M, L) rows' share of a gaze-frame tracking error in the mode's objective (m,
        rotations as arcs; hisar.weights.task_row_errors)."""
        if not tracking_error.any():
            return 0.0, 0.0, 0.0  # at rest (every cycle of it): nothing to split
        rows = task_row_errors(self.spec, tracking_error, self._gaze_distance)
        return rows["H"], rows["M"], rows["L"]

    def _mode_part(self, delta_g: NDArray[np.float64]) -> NDArray[np.float64]:
        """Only the mode's DOF (ModeSpec.dofs, in its frame) of a gaze-frame displacement, still in {g}."""
        spec = self.spec
        command = spec.from_gaze(delta_g, self._gaze_distance)
        part = np.zeros(6)
        dofs = list(spec.dofs)
        part[dofs] = command[dofs]
        return spec.to_gaze(part, self._gaze_distance)

    def _true_view(self, report: CycleReport) -> TipInImage | None:
        """The tip in the image of the camera where the plant truly is (not as the encoders read)."""
        if self.instrument is None:
            return None
        c_pose = self.sim.robot.pose(report.q, "c")
        return tip_in_image(c_pose, self.instrument.tip, self.sim.geometry.angle_of_view)

    def cycle(self) -> TeleopReport:
        task, commanded, refusal = self._increment()
        if task is None and self.horizon and not self.stopped:
            # At rest the horizon still acts. Without the smoothing term, so that Stop and the
            # dead-man stops halt within this cycle.
            task = self._task(np.zeros(6), horizon=True, smoothing=0.0)
        before = self.gaze_pose()
        report = self.sim.step(task)
        after = report.kinematics_after.poses["g"]
        actual = pose_displacement(before, after)
        if self.motion != "idle":
            self._tracking_error += actual - commanded
        if not report.qp.ok:
            refusal = f"holding still, QP {report.qp.status}: {report.qp.detail}"
        elif report.plant.status != "ok":
            # The passive wrist cannot follow: stop, and let the operator decide when to go on.
            self.protective_stop(f"passive wrist {report.plant.status} ({report.plant.detail})")
            refusal = self.stopped
        singularity_distance = torso_axis_distance_of(report.q, self.sim.geometry)
        # What holds the motion back comes from the terms themselves (QPResult.binding).
        binding = report.qp.binding
        slowing = tuple(b.limit for b in binding if b.term == SingularityDamper.name)
        if slowing and not self._near_singularity and refusal is None:
            refusal = "approaching the torso-axis singularity (Eq. 9): motion slowed"
        self._near_singularity = bool(slowing)
        if self._pending_refusal and refusal is None:
            refusal = self._pending_refusal
        self._pending_refusal = None
        motion = self.motion
        blocked = slowing  # the damper slows rather than stops: reported whenever it binds
        if motion not in ("idle", "stopped") and _little_headway(commanded, actual):
            blocked = tuple(b.limit for b in binding)
        out = TeleopReport(
            cycle=self.cycle_index,
            mode=self.mode,
            motion=motion,
            delta_g_x_d=commanded,
            delta_g_x=actual,
            tracking_error=self._tracking_error.copy(),
            row_errors=self.row_errors(self._tracking_error),
            fulcrum_motion=fulcrum_point_motion(report),
            singularity_distance=singularity_distance,
            blocked_by=blocked,
            refusal=refusal,
            cycle_report=report,
            stopped=self.stopped,
            instrument=self.instrument,
            instrument_view=self._true_view(report),
        )
        self.cycle_index += 1
        return out


def _little_headway(commanded: NDArray[np.float64], actual: NDArray[np.float64]) -> bool:
    """The commanded motion is asked for but less than half of it is done: something blocks it."""
    wanted = float(commanded @ commanded)
    return wanted > 0 and float(actual @ commanded) <= 0.5 * wanted
