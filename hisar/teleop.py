"""The teleoperator: operator commands in, one view task per control cycle out.

It turns what a GUI (or a script) asks for into the per-cycle increments Δx_d of the Appendix I
tasks through one active motion (:mod:`hisar.motions`: a jog, a gizmo drag, a joint-space goal, a
centring), or, in the Follow mode, the visual-servo law (:mod:`hisar.follow`). Commands are
dispatched by their type through one table (:data:`Teleoperator.HANDLERS`). It is deterministic:
time is counted in control cycles, never read from a clock, so a recorded command sequence replays
exactly.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple

import numpy as np
from numpy.typing import NDArray

from hisar import commands as cmd
from hisar import hold
from hisar.control.clearance import HOLDING, Clearance, ClearanceReading
from hisar.control.constraints import SingularityDamper
from hisar.follow import FOLLOW, FollowLaw, Instrument, TipInImage, follow_mode, follow_task, tip_in_image
from hisar.jit import kernel
from hisar.modes import Mode, ModeSpec
from hisar.motions import DRAG_LOST, HOLD_LOST, IDLE, CentreGoal, Drag, HeldBy, Jog, JointGoal, Motion, MotionStep
from hisar.port import PORT_MODELS
from hisar.simulation import CycleReport, Simulation, fulcrum_point_motion
from hisar.singularity import singularity_distance as torso_axis_distance_of
from hisar.tasks import GAZE_DISTANCE, LiveTask, ViewTask
from hisar.transforms import (
    Mat,
    make_pose,
    pose_displacement,
    pose_displacement_into,
    rotation_from_quat_wxyz,
    rotation_from_vector,
)
from hisar.weights import PAPER_WEIGHTS, Weights, task_row_errors

__all__ = ["DRAG_LOST", "HOLD_LOST", "TeleopLimits", "TeleopReport", "Teleoperator"]

DEG = np.pi / 180
GIZMO_WORLD = 10.0  # m: a gizmo pose further than this from {b} is garbage, not a far target
MIN_JOG_ENTRY = 1e-6  # a jog direction whose largest entry is below this is no direction
TASKS_KEPT = 64  # live tasks (hisar.tasks.LiveTask) kept, one per mode, horizon, smoothing and weights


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


class TeleopReport(NamedTuple):
    """One cycle of teleoperation, for the GUI, recordings and checks."""

    cycle: int
    mode: Mode
    motion: str  # "idle", "jog", "gizmo", "home", "view 1", ...
    delta_g_x_d: NDArray[np.float64]  # this cycle's commanded gaze displacement (gaze frame, m/rad)
    delta_g_x: NDArray[np.float64]  # what the gaze frame actually did (its own frame)
    tracking_error: NDArray[np.float64]  # Σ(actual − commanded) since the motion began (m, rad)
    fulcrum_motion: NDArray[np.float64]  # the instrument's point at the fulcrum this cycle, in {f} (m)
    singularity_distance: float  # m, Eq. (9) (Eq. 9' on the 8-axis arm): the wrist from the torso axis
    blocked_by: tuple[str, ...]  # limits the commanded motion is pressing against
    refusal: str | None  # why motion was refused or stopped this cycle, if it was
    cycle_report: CycleReport
    stopped: str | None = None  # why motion is latched off until Resume, if it is
    instrument: Instrument | None = None  # the second instrument (hisar.follow), if there is one
    instrument_view: TipInImage | None = None  # its tip in the image, from the plant's true joints
    gaze_distance: float = GAZE_DISTANCE  # m, of the geometry: where {g} sits on the optical axis
    tissue: ClearanceReading | None = None  # the scope's nearest tissue and the clearance's status (issue 22)

    @property
    def row_errors(self) -> tuple[float, float, float]:
        """‖tracking_error‖ over the H, M and L rows of the mode's task-frame objective (m, rotations as
        arcs at the gaze distance): the trade-off the weights make (Section 4). Computed when asked for
        (the plots do it over their window, hisar.weights.task_row_errors_over), not every cycle."""
        if not self.tracking_error.any():
            return 0.0, 0.0, 0.0
        rows = task_row_errors(self.mode.spec, self.tracking_error, self.gaze_distance)
        return rows["H"], rows["M"], rows["L"]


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
        self.active: Motion | None = None  # the one motion in progress
        self._tracking_error = np.zeros(6)
        self._pending_refusal: str | None = None
        self.stopped: str | None = None  # why motion is latched off until Resume, if it is
        self._drag_cancelled: str | None = None  # why the current drag was ended before its release
        self._near_singularity = False
        self._holding: str | None = None  # what the clearance held the scope at last cycle, if it did
        self.instrument: Instrument | None = None  # the second instrument, as last placed
        self._follow = FollowLaw()
        self._tasks: dict[tuple[Mode, bool, float, Weights], LiveTask] = {}  # see mode_task
        self._last_task: tuple[tuple[Mode, bool, float, Weights], LiveTask] | None = None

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
            "clearance": self.sim.keep_clear.settings(),
        }

    def apply_settings(self, settings: dict[str, Any]) -> None:
        if "instrument" in settings:  # first: placing it registers the Follow mode the settings may name
            port, tip = settings["instrument"]
            self._instrument_command(cmd.MoveInstrument(tuple(port), tuple(tip)))
        self.mode = Mode(settings["mode"])
        self.speed_fraction = float(settings["speed_fraction"])
        self.horizon = bool(settings["horizon"])
        # Sessions recorded before the weights were live ran at the paper's.
        self.weights = Weights.from_json(settings["weights"]) if "weights" in settings else PAPER_WEIGHTS
        self.home_q = np.array(settings["home_q"], dtype=float)
        self.views = {int(k): np.array(v, dtype=float) for k, v in settings["views"].items()}
        self.stopped = settings["stopped"]
        self.sim.keep_clear.apply_settings(settings.get("clearance"))  # (none: recorded before it, issue 22)

    def end_motion(self) -> None:
        """End any motion now (no latch) and forget how the last one ended: a recording starts here."""
        self._end_motion()
        self._drag_cancelled = None
        self.sim.keep_clear.clearance.reset()  # its memory of past states, which a replay starts without

    # -- commands ---------------------------------------------------------------------------

    @property
    def motion(self) -> str:
        if self.active is not None:
            return self.active.name
        if self._following and self._follow.moving:
            return "follow"
        return "stopped" if self.stopped else "idle"

    @property
    def held_motion(self) -> HeldBy | None:
        """The motion that lives on hold signals now: "jog" (held, not released), "drag", or None."""
        return self.active.held_by if self.active is not None else None

    def submit(self, command: cmd.Command) -> str | None:
        """Apply a command now; returns why it was refused, or None. Never raises on bad input."""
        handler = self.HANDLERS.get(type(command))
        try:
            refusal = handler(self, command) if handler else f"unknown command {type(command).__name__}"
        except (TypeError, ValueError, AttributeError, KeyError, OverflowError) as error:
            # Malformed values (a mode that does not exist, a direction of strings): refuse, change nothing.
            refusal = f"malformed {type(command).__name__}: {error}"
        if refusal:
            self._pending_refusal = refusal
        return refusal

    def _stop(self, command: cmd.Stop) -> None:
        self._end_motion("stopped")
        self.stopped = command.reason

    def _resume(self, command: cmd.Resume) -> None:
        self.stopped = None

    def _set_mode(self, command: cmd.SetMode) -> None:
        mode = Mode(command.mode)
        if mode is not self.mode:
            self._end_motion("the mode changed")
            self.mode = mode

    def _set_speed(self, command: cmd.SetSpeed) -> str | None:
        if not np.isfinite(command.fraction) or not 0 < command.fraction <= 1:
            return f"speed must be in (0, 1], got {command.fraction}"
        self.speed_fraction = float(command.fraction)
        return None

    def _set_horizon(self, command: cmd.SetHorizon) -> None:
        self.horizon = bool(command.enabled)

    def _set_port_model(self, command: cmd.SetPortModel) -> str | None:
        if command.model not in PORT_MODELS:
            return f"port model must be one of {', '.join(PORT_MODELS)}, got {command.model!r}"
        self.sim.plant.switch_port(command.model)  # continuous: any motion goes on through it
        return None

    def _set_weights(self, command: cmd.SetWeights) -> str | None:
        if not isinstance(command.weights, Weights):
            return f"weights must be a Weights, got {command.weights!r}"
        self.weights = command.weights  # valid by construction; the next cycle's task reads them
        return None

    def _home(self, command: cmd.Home) -> str | None:
        if self.stopped:
            return self._stopped_refusal()
        self._start(JointGoal("home", self.home_q.copy()))
        return None

    def _store_view(self, command: cmd.StoreView) -> str | None:
        if not isinstance(command.slot, int) or not 1 <= command.slot <= self.limits.view_slots:
            return f"no view slot {command.slot}"
        self.views[command.slot] = self.sim.plant.q
        return None

    def _go_to_view(self, command: cmd.GoToView) -> str | None:
        if self.stopped:
            return self._stopped_refusal()
        if command.slot not in self.views:
            return f"view {command.slot} has not been stored"
        self._start(JointGoal(f"view {command.slot}", self.views[command.slot].copy()))
        return None

    def _jog_command(self, command: cmd.Jog) -> str | None:
        dofs = self.spec.dofs
        direction = np.asarray(command.direction, dtype=float)
        if (
            direction.shape != (len(dofs),)
            or not np.all(np.isfinite(direction))
            or np.max(np.abs(direction), initial=0.0) < MIN_JOG_ENTRY  # (a subnormal's norm underflows to 0)
        ):
            return f"a {self.mode.value} jog takes {len(dofs)} direction entries, got {command.direction}"
        jog = self.active if isinstance(self.active, Jog) else None
        if command.phase == "release":
            if jog is not None:
                jog.released = True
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
        if jog is None or not jog.renew(six, self.cycle_index, scale):
            self._start(Jog(six, self.cycle_index, scale))
        return None

    def _centre_command(self, command: cmd.CentreOn) -> str | None:
        point = np.asarray(command.point, dtype=float)
        if point.shape != (3,) or not np.all(np.isfinite(point)) or np.any(np.abs(point) > GIZMO_WORLD):
            return f"cannot centre on {command.point}: not a point near the robot"
        if self.stopped:
            return self._stopped_refusal()
        self._start(CentreGoal(point))
        return None

    def _instrument_command(self, command: cmd.MoveInstrument) -> str | None:
        instrument = Instrument(command.port, command.tip)  # (ValueError: refused as malformed)
        if np.any(np.abs(instrument.port) > GIZMO_WORLD) or np.any(np.abs(instrument.tip) > GIZMO_WORLD):
            return f"the instrument is not within {GIZMO_WORLD:.0f} m of the robot"
        if self.instrument is None:
            follow_mode()  # a run with a second instrument has the Follow mode
        self.instrument = instrument
        return None

    def _hold_lost(self, command: cmd.HoldLost) -> str | None:
        motion = command.motion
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
        drag = self.active if isinstance(self.active, Drag) else None
        if command.phase == "end":
            if drag is not None:
                self._end_motion()
            self._drag_cancelled = None
            return None
        if self.stopped:
            return self._stopped_refusal()
        norm = np.linalg.norm(wxyz)
        if not np.isfinite(norm) or norm < 1e-9:
            return "gizmo orientation is not a rotation"
        if command.phase != "start" and drag is None and self._drag_cancelled:
            # The drag was ended under the operator's hand: only a new drag may move again.
            return f"drag ended ({self._drag_cancelled}): release the gizmo and drag again"
        if command.phase == "start" or drag is None:
            self._drag_cancelled = None
            drag = self._start(Drag(self.gaze_pose(), self.cycle_index))
        target = make_pose(rotation_from_quat_wxyz(wxyz / norm), position)
        drag.target = self._project_target(drag.start, target)
        drag.last_update = self.cycle_index
        return None

    def _no_go(self, command: cmd.AddNoGo | cmd.ClearNoGo) -> str | None:
        return self.sim.keep_clear.command(command, self.sim.kinematics(), self.sim.estimator.lambda_hat)

    HANDLERS: ClassVar[dict[type, Callable[[Teleoperator, Any], str | None]]] = {
        cmd.Stop: _stop,
        cmd.Resume: _resume,
        cmd.SetMode: _set_mode,
        cmd.SetSpeed: _set_speed,
        cmd.SetHorizon: _set_horizon,
        cmd.SetPortModel: _set_port_model,
        cmd.SetWeights: _set_weights,
        cmd.Jog: _jog_command,
        cmd.GizmoTarget: _gizmo_command,
        cmd.HoldLost: _hold_lost,
        cmd.CentreOn: _centre_command,
        cmd.MoveInstrument: _instrument_command,
        cmd.Home: _home,
        cmd.StoreView: _store_view,
        cmd.GoToView: _go_to_view,
        cmd.AddNoGo: _no_go,
        cmd.ClearNoGo: _no_go,
    }

    def _project_target(self, start: Mat, target: Mat) -> Mat:
        """Keep only the mode's DOF of the drag (in the gaze frame at drag start), within reach."""
        masked = self.mode_part(pose_displacement(start, target))
        lin, ang = np.linalg.norm(masked[:3]), np.linalg.norm(masked[3:])
        if lin > self.limits.gizmo_reach:
            masked[:3] *= self.limits.gizmo_reach / lin
        if ang > self.limits.gizmo_turn:
            masked[3:] *= self.limits.gizmo_turn / ang
        return start @ make_pose(rotation_from_vector(masked[3:]), masked[:3])

    def _start(self, motion: Any) -> Any:
        """End what was moving and make ``motion`` the active one (returned, for its caller)."""
        self._end_motion()
        self.active = motion
        return motion

    def _end_motion(self, why: str | None = None) -> None:
        if isinstance(self.active, Drag) and why:
            self._drag_cancelled = why
        self.active = None
        self._tracking_error = np.zeros(6)
        self._follow.reset()

    def _stopped_refusal(self) -> str:
        return f"motion is stopped ({self.stopped}): press Resume first"

    def protective_stop(self, reason: str) -> None:
        """Latch a stop for a fault: motion ends now and waits for an explicit Resume."""
        self._end_motion("protective stop")
        self.stopped = f"protective stop: {reason}"

    # -- what motions read ------------------------------------------------------------------

    @property
    def spec(self) -> ModeSpec:
        """The current mode's spec: its DOF, frame, speeds (hisar.modes)."""
        return self.mode.spec

    def gaze_pose(self) -> Mat:
        return self.sim.kinematics().poses["g"]

    @property
    def mode_speed(self) -> float:
        """The current mode's jog speed at the speed setting (m/s or rad/s)."""
        return self.spec.max_speed * self.speed_fraction

    @property
    def gaze_distance(self) -> float:
        return self.sim.geometry.gaze_distance

    def mode_task(
        self,
        increment: NDArray[np.float64],
        horizon: bool | None = None,
        smoothing: float | None = None,
        mode: Mode | None = None,
    ) -> ViewTask:
        """This cycle's task for an increment in the mode's frame, at the weights in force (good for this cycle)."""
        weights = self.weights
        key = (
            self.mode if mode is None else mode,
            self.horizon if horizon is None else horizon,
            weights.smooth if smoothing is None else smoothing,
            weights,
        )
        last = self._last_task  # mostly the same as last cycle's: compared without hashing the weights
        if last is not None and last[0][0] is key[0] and last[0][1:3] == key[1:3] and last[0][3] is weights:
            return last[1].at(increment)
        live = self._tasks.get(key)
        if live is None:
            if len(self._tasks) >= TASKS_KEPT:  # (weights changed many times: start again)
                self._tasks.clear()
            mode_, horizon_, smoothing_, weights = key
            live = self._tasks[key] = LiveTask(
                mode_, horizon=horizon_, smoothing=smoothing_, gaze_distance=self.gaze_distance, weights=weights
            )
        self._last_task = (key, live)
        return live.at(increment)

    def mode_part(self, delta_g: NDArray[np.float64]) -> NDArray[np.float64]:
        """Only the mode's DOF (ModeSpec.dofs, in its frame) of a gaze-frame displacement, still in {g}."""
        spec = self.spec
        command = spec.from_gaze(delta_g, self.gaze_distance)
        part = np.zeros(6)
        dofs = list(spec.dofs)
        part[dofs] = command[dofs]
        return spec.to_gaze(part, self.gaze_distance)

    # -- the cycle --------------------------------------------------------------------------

    @property
    def _following(self) -> bool:
        return self.mode.value == FOLLOW.name and self.instrument is not None and not self.stopped

    def _follow_step(self) -> MotionStep:
        """The Follow mode's cycle: the tip's image error, as the controller reads the joints, through
        the visual-servo law (hisar.follow) into a {g} displacement; the horizon kept level."""
        assert self.instrument is not None
        view = tip_in_image(self.sim.kinematics().poses["c"], self.instrument.tip, self.sim.geometry.angle_of_view)
        increment = self._follow.step(view, self.dt, self.mode_speed)
        if not self._follow.moving:
            return IDLE
        task = follow_task(increment, self.gaze_distance, smoothing=self.weights.smooth, weights=self.weights)
        return MotionStep(task, increment)

    def _motion_step(self) -> MotionStep:
        """This cycle's step of the active motion (ended here if it ends), or of the Follow mode."""
        if self.active is not None:
            step = self.active.step(self)
            if step.ended:
                self._end_motion(step.why)
            return step
        return self._follow_step() if self._following else IDLE

    def _true_view(self, report: CycleReport) -> TipInImage | None:
        """The tip in the image of the camera where the plant truly is (not as the encoders read)."""
        if self.instrument is None:
            return None
        c_pose = self.sim.robot.pose(report.q, "c")
        return tip_in_image(c_pose, self.instrument.tip, self.sim.geometry.angle_of_view)

    def cycle(self) -> TeleopReport:
        task, commanded, refusal = self._motion_step()[:3]
        if task is None and self.horizon and not self.stopped:
            # At rest the horizon still acts. Without the smoothing term, so that Stop and the
            # dead-man stops halt within this cycle.
            task = self.mode_task(np.zeros(6), horizon=True, smoothing=0.0)
        before = self.gaze_pose()
        report = self.sim.step(task)
        actual = np.empty(6)  # what the gaze frame did, in its own frame (Fig. 4's axes)
        little_headway = _gaze_step(
            before, report.kinematics_after.poses["g"], commanded, self.motion != "idle", self._tracking_error, actual
        )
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
        tissue = report.clearance
        holding = tissue.status if tissue is not None and tissue.holding else None
        if holding and not self._holding and refusal is None:
            refusal = holding  # "holding: clearance reached (10 mm to the liver)", once as it begins
            if isinstance(self.active, (JointGoal, CentreGoal)):  # a goal goes no further: it ends here
                what = holding.removeprefix(HOLDING).strip()  # "clearance reached (10 mm to the liver)"
                centring = isinstance(self.active, CentreGoal)
                refusal = f"cannot centre on that point: {what}" if centring else f"{self.active.name} stopped: {what}"
                self._end_motion()
        self._holding = holding
        # The clearance slows, then holds: news whenever it binds, as the singularity damper's.
        slowing += tuple(b.limit for b in binding if b.term == Clearance.name)
        if self._pending_refusal and refusal is None:
            refusal = self._pending_refusal
        self._pending_refusal = None
        motion = self.motion
        blocked = slowing  # the damper slows rather than stops: reported whenever it binds
        if motion not in ("idle", "stopped") and little_headway:
            blocked = tuple(b.limit for b in binding)
        out = TeleopReport(
            cycle=self.cycle_index,
            mode=self.mode,
            motion=motion,
            delta_g_x_d=commanded,
            delta_g_x=actual,
            tracking_error=self._tracking_error.copy(),
            fulcrum_motion=fulcrum_point_motion(report),
            singularity_distance=singularity_distance,
            blocked_by=blocked,
            refusal=refusal,
            cycle_report=report,
            stopped=self.stopped,
            instrument=self.instrument,
            instrument_view=self._true_view(report),
            gaze_distance=self.gaze_distance,
            tissue=tissue,
        )
        self.cycle_index += 1
        return out


@kernel
def _gaze_step(
    before: Mat,
    after: Mat,
    commanded: NDArray[np.float64],
    tracking: bool,
    tracking_error: NDArray[np.float64],
    actual: NDArray[np.float64],
) -> bool:
    """The gaze frame's displacement this cycle into ``actual`` (hisar.transforms.pose_displacement), its
    shortfall added to ``tracking_error`` if ``tracking``; True when the commanded motion is asked for
    but less than half of it is done: something blocks it."""
    pose_displacement_into(before, after, actual)
    wanted, done = 0.0, 0.0
    for i in range(6):
        if tracking:
            tracking_error[i] += actual[i] - commanded[i]
        wanted += commanded[i] * commanded[i]
        done += actual[i] * commanded[i]
    return wanted > 0 and done <= 0.5 * wanted
