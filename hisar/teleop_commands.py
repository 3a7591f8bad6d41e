"""How each operator command changes the teleoperator: one handler per command type, one table.

:class:`CommandHandlers` is the command half of :class:`hisar.teleop.Teleoperator` (which inherits it):
:meth:`~CommandHandlers.submit` looks the command's type up in :data:`~CommandHandlers.HANDLERS` and
never raises on bad input (a malformed value is a refusal, and changes nothing). Starting and ending
the one active motion (:mod:`hisar.motions`) lives here too, since commands are what start and end it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from hisar import commands as cmd
from hisar import hold
from hisar.follow import FollowLaw, Instrument, follow_mode
from hisar.modes import Mode, ModeSpec
from hisar.motions import DRAG_LOST, HOLD_LOST, CentreGoal, Drag, HeldBy, Jog, JointGoal, Motion
from hisar.port import PORT_MODELS
from hisar.transforms import Mat, make_pose, pose_displacement, rotation_from_quat_wxyz, rotation_from_vector
from hisar.weights import Weights

if TYPE_CHECKING:
    from hisar.simulation import Simulation

GIZMO_WORLD = 10.0  # m: a gizmo pose further than this from {b} is garbage, not a far target
MIN_JOG_ENTRY = 1e-6  # a jog direction whose largest entry is below this is no direction
DEG = np.pi / 180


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


class CommandHandlers:
    """The commands' effects on the teleoperator's state (the attributes below are the Teleoperator's)."""

    sim: Simulation
    limits: TeleopLimits
    mode: Mode
    speed_fraction: float
    horizon: bool
    weights: Weights
    home_q: NDArray[np.float64]
    views: dict[int, NDArray[np.float64]]
    cycle_index: int
    active: Motion | None
    stopped: str | None
    instrument: Instrument | None
    _tracking_error: NDArray[np.float64]
    _pending_refusal: str | None
    _drag_cancelled: str | None
    _follow: FollowLaw

    # (read from the Teleoperator: its mode's spec, where the gaze is, the mode's part of a motion)
    spec: ModeSpec
    held_motion: HeldBy | None
    gaze_pose: Callable[[], Mat]
    mode_part: Callable[[NDArray[np.float64]], NDArray[np.float64]]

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
        # A latched stop keeps its first reason: what stopped the arm (Space, a fault), not what came
        # after it (the driving browser leaving an arm already stopped).
        self.stopped = self.stopped or command.reason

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
        if direction.shape != (len(dofs),) or not np.all(np.isfinite(direction)):
            return f"a {self.mode.value} jog takes {len(dofs)} direction entries, got {command.direction}"
        jog = self.active if isinstance(self.active, Jog) else None
        if command.phase == "release":  # ends the jog whatever its direction (a device releases with zeros)
            if jog is not None:
                jog.released = True
            return None
        if np.max(np.abs(direction), initial=0.0) < MIN_JOG_ENTRY:  # (a subnormal's norm underflows to 0)
            return f"a jog needs a direction, got {command.direction}"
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

    HANDLERS: ClassVar[dict[type, Callable[[Any, Any], str | None]]] = {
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
