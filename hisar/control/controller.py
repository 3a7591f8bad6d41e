"""The controller: stack the terms into Eq. (4) and solve one QP per cycle.

    minimize ‖E Δq − f‖   subject to   G Δq ≥ h,  lb ≤ Δq ≤ ub

becomes the QP ½ Δqᵀ (EᵀE) Δq − (Eᵀf)ᵀ Δq with h ≤ G Δq for daqp (−G Δq ≤ −h for qpsolvers).
A solve that fails, or returns something that does not satisfy the constraints, is a status with
Δq = 0, never an exception: the robot holds still.
"""

from __future__ import annotations

import math
import operator
import time
from collections.abc import Sequence
from dataclasses import dataclass

import daqp
import numpy as np
import qpsolvers
from numpy.typing import NDArray

from hisar.control.constraints import Bound, Constraint
from hisar.control.context import ControlContext
from hisar.control.objectives import JointObjective, Objective

QP_OK = "ok"
QP_INFEASIBLE = "infeasible"  # the solver found no solution
QP_SOLVER_ERROR = "solver_error"  # the solver raised
QP_NON_FINITE = "non_finite"  # NaN or inf in the problem or the answer
QP_VIOLATION = "constraint_violation"  # the answer breaks a constraint beyond tolerance

# The fastest installed backend that meets the 1e-7 m fulcrum bound on every cycle (bench/solvers.py:
# daqp ~30 µs per solve against piqp ~80 µs, quadprog ~55 µs; OSQP and proxqp at their defaults
# return answers the feasibility check refuses).
DEFAULT_SOLVER = "daqp"
# The weights span 1e5 (H on mm rows against L on rad), so P = EᵀE has a condition number near 1e10.
# daqp's default primal tolerance lets Eq. 6 overshoot ε_f by ~0.4 %; 1e-10 holds it. piqp at its
# default tolerances stops ~1e-6 rad short of the optimum in the weakly weighted directions.
SOLVER_OPTIONS: dict[str, dict[str, float]] = {
    "daqp": {"primal_tol": 1e-10},
    "piqp": {"eps_abs": 1e-12, "eps_rel": 1e-12},
}
# Accepted constraint residual, in the QP's scaled units (mm for positions): 1e-6 mm = 1 nm, far below
# ε_f/√2 ≈ 7e-5 mm, so an accepted answer always meets Eq. (6).
FEASIBILITY_TOLERANCE = 1e-6


@dataclass(frozen=True)
class QPResult:
    dq: NDArray[np.float64]  # rad; zeros unless status is "ok"
    status: str
    solve_time: float  # s, the solver call alone
    max_violation: float  # the largest constraint residual of the answer, scaled units
    detail: str = ""

    @property
    def ok(self) -> bool:
        return self.status == QP_OK


@dataclass(frozen=True)
class StackedProblem:
    """Eq. (4) with the joint-space objectives kept apart: their ʲJ = I rows only add to the diagonal.

    The cost is ‖E Δq − f‖² + Σ_j ‖W_j (Δq − Δq_d)‖² = ½ Δqᵀ P Δq + cᵀ Δq + const (see :meth:`cost`).
    """

    E: NDArray[np.float64]  # task-frame rows (Eq. 1), weighted
    f: NDArray[np.float64]
    G: NDArray[np.float64]  # G Δq ≥ h (Eq. 2, 3)
    h: NDArray[np.float64]
    lb: NDArray[np.float64]  # lb ≤ Δq ≤ ub (ʲJ = I constraints)
    ub: NDArray[np.float64]
    joint_diagonal: float | NDArray[np.float64] = 0.0  # Σ w², one per joint (or for all)
    joint_target: float | NDArray[np.float64] = 0.0  # Σ w² Δq_d

    def cost(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """P = EᵀE + Σ W_j² and c = −(Eᵀf + Σ W_j² Δq_d): the QP ½ Δqᵀ P Δq + cᵀ Δq."""
        P = self.E.T @ self.E
        P.flat[:: len(self.lb) + 1] += self.joint_diagonal
        c = self.E.T @ self.f
        c += self.joint_target
        return P, -c


def stack(
    ctx: ControlContext,
    objectives: Sequence[Objective | JointObjective],
    constraints: Sequence[Constraint | Bound],
) -> StackedProblem:
    """Eq. (4): the block-diagonal weights and Jacobians of Eqs. (1, 2) stacked into E, f, G, h.

    Joint-space objectives (ʲJ = I) add their W² to the diagonal instead of rows (StackedProblem),
    joint-space constraints are intersected into the box lb ≤ Δq ≤ ub.
    """
    E_rows, f_rows, G_rows, h_rows = [], [], [], []
    n = len(ctx.q)  # 7, or 8 on the redundant arm
    diagonal, target = np.zeros(n), np.zeros(n)
    lb = ub = None
    for term in objectives:
        if hasattr(term, "joint_weights"):
            w, delta_q_d = term.joint_weights(ctx)
            w2 = w * w
            diagonal += w2
            target += w2 * delta_q_d
        else:
            E, f = term.objective_rows(ctx)
            E_rows.append(E)
            f_rows.append(f)
    for term in constraints:
        if hasattr(term, "bounds"):
            lo, hi = term.bounds(ctx)
            lb, ub = (lo, hi) if lb is None else (np.maximum(lb, lo), np.minimum(ub, hi))
        else:
            G, h = term.constraint_rows(ctx)
            G_rows.append(G)
            h_rows.append(h)
    return StackedProblem(
        E=_rows(E_rows, (0, n)),
        f=_rows(f_rows, (0,)),
        G=_rows(G_rows, (0, n)),
        h=_rows(h_rows, (0,)),
        lb=np.full(n, -np.inf) if lb is None else lb,
        ub=np.full(n, np.inf) if ub is None else ub,
        joint_diagonal=diagonal,
        joint_target=target,
    )


def _rows(blocks: list[NDArray[np.float64]], empty: tuple[int, ...]) -> NDArray[np.float64]:
    """The blocks stacked; a single block is used as it is (nothing writes to a problem's arrays)."""
    if len(blocks) == 1:
        return blocks[0]
    return np.concatenate(blocks) if blocks else np.zeros(empty)


def max_violation(problem: StackedProblem, dq: NDArray[np.float64]) -> float:
    """The largest constraint residual of dq (0 when all hold), in the QP's scaled units."""
    # One array and Python's max over its list: numpy's reductions cost ~1 µs each on a few entries.
    residuals = [problem.lb - dq, dq - problem.ub]
    if problem.G.shape[0]:
        residuals.append(problem.h - problem.G @ dq)
    return max(0.0, *np.concatenate(residuals).tolist())


# daqp takes two-sided rows l ≤ A x ≤ u; this stands for "no upper bound" (qpsolvers uses the same).
DAQP_INFINITY = 1e30


class Controller:
    """Solves the stacked problem with a qpsolvers backend (daqp by default, see DEFAULT_SOLVER).

    daqp is called directly (its Python API is the same C solver that qpsolvers wraps, without the
    conversions); every other backend goes through qpsolvers.
    """

    def __init__(self, solver: str = DEFAULT_SOLVER) -> None:
        if solver not in qpsolvers.available_solvers:
            raise ValueError(
                f"QP solver {solver!r} is not installed; available: {', '.join(qpsolvers.available_solvers)}"
            )
        self.solver = solver
        self._backend = self._solve_daqp if solver == "daqp" else self._solve_qpsolvers

    def solve(
        self,
        ctx: ControlContext,
        objectives: Sequence[Objective | JointObjective],
        constraints: Sequence[Constraint | Bound],
    ) -> QPResult:
        problem = stack(ctx, objectives, constraints)
        return self.solve_stacked(problem)

    def solve_stacked(self, problem: StackedProblem) -> QPResult:
        zero = np.zeros(len(problem.lb))
        P, c = problem.cost()
        G, h = problem.G, problem.h
        # NaN or inf anywhere in E, f, G, h shows in P, c, G, h. Their sum is finite only if every
        # entry is (a NaN or an inf survives any sum); only a sum that is not (overflow included) is
        # looked at entry by entry.
        values = np.concatenate((P.ravel(), c, G.ravel(), h))
        if not math.isfinite(values.sum()) and not np.isfinite(values).all():
            return QPResult(zero, QP_NON_FINITE, 0.0, np.inf, "the problem contains NaN or inf")
        lb, ub = problem.lb.tolist(), problem.ub.tolist()
        if not all(map(operator.le, lb, ub)):  # fails on NaN too; infinite bounds are allowed
            if any(map(math.isnan, lb)) or any(map(math.isnan, ub)):
                return QPResult(zero, QP_NON_FINITE, 0.0, np.inf, "the problem contains NaN or inf")
            return QPResult(zero, QP_INFEASIBLE, 0.0, np.inf, "joint bounds cross (lb > ub)")
        start = time.perf_counter()
        try:
            dq = self._backend(P, c, problem)
        except Exception as error:  # a backend may raise anything; the loop must not die of it
            return QPResult(
                zero, QP_SOLVER_ERROR, time.perf_counter() - start, np.inf, f"{type(error).__name__}: {error}"
            )
        elapsed = time.perf_counter() - start
        if dq is None:
            return QPResult(zero, QP_INFEASIBLE, elapsed, np.inf, f"{self.solver} found no solution")
        if not np.isfinite(dq).all():
            return QPResult(zero, QP_NON_FINITE, elapsed, np.inf, f"{self.solver} returned non-finite values")
        violation = max_violation(problem, dq)
        if violation > FEASIBILITY_TOLERANCE:
            return QPResult(
                zero, QP_VIOLATION, elapsed, violation, f"residual {violation:.2e} exceeds {FEASIBILITY_TOLERANCE:.0e}"
            )
        return QPResult(dq, QP_OK, elapsed, violation)

    def _solve_daqp(
        self, P: NDArray[np.float64], c: NDArray[np.float64], problem: StackedProblem
    ) -> NDArray[np.float64] | None:
        """daqp.solve: the first n bounds are simple bounds on Δq (n joints), the rest h ≤ G Δq ≤ ∞."""
        n, m = len(problem.lb), problem.G.shape[0]
        upper, lower = np.empty(n + m), np.empty(n + m)
        upper[:n], upper[n:] = problem.ub, DAQP_INFINITY
        lower[:n], lower[n:] = problem.lb, problem.h
        sense = np.zeros(n + m, dtype=np.intc)  # all plain inequalities
        options = SOLVER_OPTIONS.get(self.solver, {})  # read per call: bench/solvers.py varies them
        x, _, exitflag, _ = daqp.solve(P, c, problem.G, upper, lower, sense, **options)
        return np.asarray(x, dtype=float) if exitflag > 0 else None  # as qpsolvers: found when exitflag > 0

    def _solve_qpsolvers(
        self, P: NDArray[np.float64], c: NDArray[np.float64], problem: StackedProblem
    ) -> NDArray[np.float64] | None:
        G = -problem.G if problem.G.shape[0] else None
        h = -problem.h if problem.G.shape[0] else None
        qp = qpsolvers.Problem(P, c, G, h, lb=problem.lb, ub=problem.ub)
        solution = qpsolvers.solve_problem(qp, solver=self.solver, **SOLVER_OPTIONS.get(self.solver, {}))
        if not solution.found or solution.x is None:
            return None
        return np.asarray(solution.x, dtype=float)
