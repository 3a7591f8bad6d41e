"""Invariant checks over a run: the figures of a headless smoke run's summary.

Checked every cycle: joints within limits, |Δq| within the velocity limits of one period, the true
port on the instrument axis (≤ 1e-9 m), the commanded step's fulcrum x, y motion within ε_f (Eq. 6,
the linear bound the QP enforces), nothing non-finite. The fulcrum point's measured motion is
reported too: it adds the linearisation's second-order error (up to ~2e-7 m per cycle when pivoting
at full speed), which Eq. 6 does not bound. Two figures of how well the run went, not invariants:
the wrist's closest approach to the torso axis (Eq. 9, 9'), and the gaze error the operator's
Cartesian commands (jogs and drags) were left with. And, for a run with a second instrument (hisar.follow),
how often its tip was in the scope's view (the 70° cone) and in the image's central third, from the
plant's true joints, and how far the camera travelled.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from hisar.control.constraints import FULCRUM_EPSILON
from hisar.geometry import Geometry
from hisar.teleop import TeleopReport

PORT_DISTANCE_BOUND = 1e-9  # m, the plant's passive solution
FULCRUM_STEP_BOUND = FULCRUM_EPSILON  # m, Eq. (6) on the commanded step


@dataclass
class InvariantMonitor:
    """Feed it every cycle's report (``on_cycle``); read the maxima and :attr:`broken` afterwards."""

    steps: int = 0
    qp_failures: int = 0
    max_port_distance_m: float = 0.0
    max_fulcrum_xy_step_m: float = 0.0  # measured motion of the fulcrum point
    max_fulcrum_xy_commanded_m: float = 0.0  # ‖ᶠJ_xy Δq‖ of the QP's answer: what Eq. (6) bounds
    max_joint_limit_excess_rad: float = 0.0
    velocity_violations: int = 0  # cycles whose |Δq| exceeded the velocity limits of one period
    non_finite: int = 0
    min_singularity_distance_m: float = float("inf")  # the wrist's closest approach to the torso axis
    # Σ (Δᵍx − Δᵍx_d) over the cycles of jogs and drags, each cycle's shortfall in its own gaze frame
    # (as TeleopReport.tracking_error, which restarts with every motion): the commanded motion not delivered.
    gaze_shortfall: np.ndarray = field(default_factory=lambda: np.zeros(3))
    instrument_cycles: int = 0  # cycles with a second instrument
    instrument_in_view: int = 0  # ... whose tip was inside the view cone
    instrument_in_central_third: int = 0
    camera_path_m: float = 0.0  # Σ ‖Δ o_c‖: the lens's path in {b}, as the joints are read
    last: TeleopReport | None = None
    _last_lens: list[float] | None = field(default=None, repr=False)  # the lens in {b} after the last cycle
    _limits_for: tuple[Geometry, float] | None = field(default=None, repr=False)
    _limits_of: tuple[list[float], list[float], list[float]] = field(default=((), (), ()), repr=False)  # type: ignore[assignment]

    def __call__(self, report: TeleopReport) -> None:
        # Every cycle, so scalar math on the short vectors (a numpy call costs about a microsecond).
        cycle = report.cycle_report
        q, q_before = cycle.q.tolist(), cycle.kinematics.q.tolist()  # the cycle linearised at its starting joints
        fulcrum = report.fulcrum_motion.tolist()
        self.steps += 1
        self.qp_failures += not cycle.qp.ok
        if not math.isfinite(sum(q) + sum(fulcrum)) and not (np.all(np.isfinite(q)) and np.all(np.isfinite(fulcrum))):
            self.non_finite += 1
            return
        ctx = cycle.context
        g = ctx.geometry
        limits = self._limits(g, ctx.dt)
        self.max_port_distance_m = max(self.max_port_distance_m, cycle.plant.port_distance)
        self.max_fulcrum_xy_step_m = max(self.max_fulcrum_xy_step_m, math.hypot(fulcrum[0], fulcrum[1]))
        # What Eq. (6) bounds: ‖ᶠJ_xy Δq‖ of the answer, with the cycle's own ᶠJ (computed once for it).
        fx, fy = (ctx.fulcrum_jacobian[:2] @ cycle.qp.dq).tolist()
        self.max_fulcrum_xy_commanded_m = max(self.max_fulcrum_xy_commanded_m, math.hypot(fx, fy))
        step_max, q_min, q_max = limits
        self.velocity_violations += any(abs(a - b) > m for a, b, m in zip(q, q_before, step_max, strict=True))
        excess = max(max(lo - a, a - hi) for a, lo, hi in zip(q, q_min, q_max, strict=True))
        if excess > self.max_joint_limit_excess_rad:
            self.max_joint_limit_excess_rad = excess
        self.min_singularity_distance_m = min(self.min_singularity_distance_m, report.singularity_distance)
        if report.motion in ("jog", "gizmo"):
            self.gaze_shortfall += report.delta_g_x[:3] - report.delta_g_x_d[:3]
        lens = cycle.kinematics_after.poses["c"][:3, 3].tolist()
        if self._last_lens is not None:
            self.camera_path_m += math.dist(lens, self._last_lens)
        self._last_lens = lens
        view = report.instrument_view
        if view is not None:
            self.instrument_cycles += 1
            self.instrument_in_view += view.in_view()
            self.instrument_in_central_third += view.in_central_third()
        self.last = report

    def _limits(self, g: Geometry, dt: float) -> tuple[list[float], list[float], list[float]]:
        """The velocity limits of one period (with the tolerance of a scaled step) and the joint limits,
        as floats; the same every cycle of a run, so made once."""
        if self._limits_for != (g, dt):
            self._limits_for = (g, dt)
            self._limits_of = ((g.v_max * dt * (1 + 1e-9)).tolist(), g.q_min.tolist(), g.q_max.tolist())
        return self._limits_of

    @property
    def broken(self) -> list[str]:
        """The invariants that did not hold, in words (empty when all held)."""
        problems = []
        if self.non_finite:
            problems.append(f"{self.non_finite} cycles with non-finite state")
        if self.velocity_violations:
            problems.append(f"{self.velocity_violations} cycles moved faster than the velocity limits")
        if self.max_port_distance_m > PORT_DISTANCE_BOUND:
            problems.append(f"port distance {self.max_port_distance_m:.3g} m > {PORT_DISTANCE_BOUND:g} m")
        if self.max_fulcrum_xy_commanded_m > FULCRUM_STEP_BOUND:
            problems.append(f"Eq. 6: fulcrum x, y step {self.max_fulcrum_xy_commanded_m:.3g} m > ε_f")
        if self.max_joint_limit_excess_rad > 0:
            problems.append(f"joint limit exceeded by {self.max_joint_limit_excess_rad:.3g} rad")
        return problems

    def final_gaze_error_m(self) -> float:
        """How far (m) the gaze ended from where the run's jogs and drags asked it to go (0 if none)."""
        return float(np.linalg.norm(self.gaze_shortfall))

    def instrument_in_view_fraction(self) -> float | None:
        """The fraction of the cycles with a second instrument whose tip was in view (None: no instrument)."""
        return self.instrument_in_view / self.instrument_cycles if self.instrument_cycles else None

    def instrument_in_central_third_fraction(self) -> float | None:
        return self.instrument_in_central_third / self.instrument_cycles if self.instrument_cycles else None

    def final_lambda_error_m(self) -> float:
        if self.last is None:
            return float("nan")
        cycle = self.last.cycle_report
        return abs(cycle.estimator.lambda_hat - cycle.plant.lambda_true)
