"""Invariant checks over a run: the figures of a headless smoke run's summary.

Checked every cycle: joints within limits, |Δq| within the velocity limits of one period, the true
port on the instrument axis (≤ 1e-9 m), the commanded step's fulcrum x, y motion within ε_f (Eq. 6,
the linear bound the QP enforces), nothing non-finite. The fulcrum point's measured motion is
reported too: it adds the linearisation's second-order error (up to ~2e-7 m per cycle when pivoting
at full speed), which Eq. 6 does not bound. Three figures of how well the run went, not invariants:
the wrist's closest approach to the torso axis (Eq. 9, 9'), the scope's to tissue (issue 22), and the
gaze error the operator's Cartesian commands (jogs and drags) were left with. And, for a run with a
second instrument (hisar.follow), how often its tip was in the scope's view (the 70° cone) and in
the image's central third, from the plant's true joints, and how far the camera travelled.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from hisar.control.constraints import FULCRUM_EPSILON
from hisar.geometry import Geometry
from hisar.jit import kernel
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
    min_tissue_distance_m: float = float("inf")  # the scope's closest approach to tissue (the clearance's reading)
    # Σ (Δᵍx − Δᵍx_d) over the cycles of jogs and drags, each cycle's shortfall in its own gaze frame
    # (as TeleopReport.tracking_error, which restarts with every motion): the commanded motion not delivered.
    gaze_shortfall: np.ndarray = field(default_factory=lambda: np.zeros(3))
    instrument_cycles: int = 0  # cycles with a second instrument
    instrument_in_view: int = 0  # ... whose tip was inside the view cone
    instrument_in_central_third: int = 0
    camera_path_m: float = 0.0  # Σ ‖Δ o_c‖: the lens's path in {b}, as the joints are read
    last: TeleopReport | None = None
    _last_lens: list[float] | None = field(default=None, repr=False)  # the lens in {b} after the last cycle
    _limits_for: tuple[Geometry, float, NDArray[np.float64]] | None = field(default=None, repr=False)
    _results: NDArray[np.float64] = field(default_factory=lambda: np.zeros(5), repr=False)  # _check_cycle's

    def __call__(self, report: TeleopReport) -> None:
        cycle = report.cycle_report
        ctx = cycle.context
        g = ctx.geometry
        self.steps += 1
        self.qp_failures += not cycle.qp.ok
        # The checks on the joints and the fulcrum in one kernel (every cycle: a dozen numpy calls before).
        results = self._results
        _check_cycle(
            cycle.q,
            cycle.kinematics.q,  # the cycle linearised at its starting joints
            report.fulcrum_motion,
            ctx.fulcrum_jacobian,  # the cycle's own ᶠJ (computed once for it): what Eq. (6) bounds
            cycle.qp.dq,
            self._step_limits(g, ctx.dt),
            g.q_min,
            g.q_max,
            report.delta_g_x,
            report.delta_g_x_d,
            report.motion in ("jog", "gizmo"),
            self.gaze_shortfall,
            results,
        )
        finite, xy_step, xy_commanded, too_fast, excess = results.tolist()
        if not finite:
            self.non_finite += 1
            return
        self.max_port_distance_m = max(self.max_port_distance_m, cycle.plant.port_distance)
        self.max_fulcrum_xy_step_m = max(self.max_fulcrum_xy_step_m, xy_step)
        self.max_fulcrum_xy_commanded_m = max(self.max_fulcrum_xy_commanded_m, xy_commanded)
        self.velocity_violations += bool(too_fast)
        self.max_joint_limit_excess_rad = max(self.max_joint_limit_excess_rad, excess)
        self.min_singularity_distance_m = min(self.min_singularity_distance_m, report.singularity_distance)
        if report.tissue is not None and report.tissue.distance is not None:
            self.min_tissue_distance_m = min(self.min_tissue_distance_m, report.tissue.distance)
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

    def _step_limits(self, g: Geometry, dt: float) -> NDArray[np.float64]:
        """The velocity limits of one period, with the tolerance of a scaled step; made once per run."""
        last = self._limits_for
        if last is None or last[0] is not g or last[1] != dt:
            self._limits_for = (g, dt, g.v_max * dt * (1 + 1e-9))
        return self._limits_for[2]  # type: ignore[index]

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


@kernel
def _check_cycle(
    q: NDArray[np.float64],
    q_before: NDArray[np.float64],
    fulcrum: NDArray[np.float64],
    J_f: NDArray[np.float64],
    dq: NDArray[np.float64],
    step_limits: NDArray[np.float64],
    q_min: NDArray[np.float64],
    q_max: NDArray[np.float64],
    delta_g_x: NDArray[np.float64],
    delta_g_x_d: NDArray[np.float64],
    cartesian: bool,
    shortfall: NDArray[np.float64],
    out: NDArray[np.float64],
) -> None:
    """out = (finite, ‖fulcrum_xy‖, ‖ᶠJ_xy Δq‖, a joint faster than its limit, the largest excess
    over a joint limit (≥ 0)); a Cartesian motion's gaze shortfall added to ``shortfall``."""
    finite = True
    for i in range(len(q)):
        finite = finite and math.isfinite(q[i])
    for i in range(3):
        finite = finite and math.isfinite(fulcrum[i])
    out[0] = finite
    if not finite:
        return
    out[1] = math.hypot(fulcrum[0], fulcrum[1])
    fx, fy = 0.0, 0.0
    for j in range(len(dq)):
        fx += J_f[0, j] * dq[j]
        fy += J_f[1, j] * dq[j]
    out[2] = math.hypot(fx, fy)
    too_fast, excess = 0.0, 0.0
    for i in range(len(q)):
        if abs(q[i] - q_before[i]) > step_limits[i]:
            too_fast = 1.0
        excess = max(excess, q_min[i] - q[i], q[i] - q_max[i])
    out[3], out[4] = too_fast, excess
    if cartesian:
        for i in range(3):
            shortfall[i] += delta_g_x[i] - delta_g_x_d[i]
