"""The teleoperator: operator commands in, one view task per control cycle out.

It turns what a GUI (or a script) asks for into the per-cycle increments Δx_d of the Appendix I
tasks through one active motion (:mod:`hisar.motions`: a jog, a gizmo drag, a joint-space goal, a
centring), or, in the Follow mode, the visual-servo law (:mod:`hisar.follow`). Commands are
dispatched by their type through one table (:data:`Teleoperator.HANDLERS`). It is deterministic:
time is counted in control cycles, never read from a clock, so a recorded command sequence replays
exactly.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np
from numpy.typing import NDArray

from hisar import commands as cmd
from hisar.control.clearance import HOLDING, Clearance, ClearanceReading
from hisar.control.constraints import SingularityDamper
from hisar.follow import FOLLOW, FollowLaw, Instrument, TipInImage, follow_task, tip_in_image
from hisar.jit import kernel
from hisar.modes import Mode, ModeSpec
from hisar.motions import DRAG_LOST, HOLD_LOST, IDLE, CentreGoal, HeldBy, JointGoal, Motion, MotionStep
from hisar.simulation import CycleReport, Simulation, fulcrum_point_motion
from hisar.singularity import singularity_distance as torso_axis_distance_of
from hisar.tasks import GAZE_DISTANCE, LiveTask, ViewTask
from hisar.teleop_commands import CommandHandlers, TeleopLimits
from hisar.transforms import (
    Mat,
    pose_displacement_into,
)
from hisar.weights import PAPER_WEIGHTS, Weights, task_row_errors

__all__ = ["DRAG_LOST", "HOLD_LOST", "TeleopLimits", "TeleopReport", "Teleoperator"]

TASKS_KEPT = 64  # live tasks (hisar.tasks.LiveTask) kept, one per mode, horizon, smoothing and weights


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


class Teleoperator(CommandHandlers):
    """Commands in, Simulation cycles out. Call :meth:`submit` for commands (their handlers:
    :mod:`hisar.teleop_commands`), :meth:`cycle` per period."""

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

    # -- the motion in progress ------------------------------------------------------------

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
