"""The controller: stack the terms into Eq. (4) and solve one QP per cycle.

    minimize ‖E Δq − f‖   subject to   G Δq ≥ h,  lb ≤ Δq ≤ ub

becomes the QP ½ Δqᵀ (EᵀE) Δq − (Eᵀf)ᵀ Δq with −G Δq ≤ −h for qpsolvers. A solve that fails, or
returns something that does not satisfy the constraints, is a status with Δq = 0, never an
exception: the robot holds still.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import qpsolvers
from numpy.typing import NDArray

from hisar.control.constraints import Bound, Constraint
from hisar.control.context import ControlContext
from hisar.control.objectives import Objective
from hisar.geometry import N_JOINTS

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
    E: NDArray[np.float64]
    f: NDArray[np.float64]
    G: NDArray[np.float64]
    h: NDArray[np.float64]
    lb: NDArray[np.float64]
    ub: NDArray[np.float64]


def stack(
    ctx: ControlContext, objectives: Sequence[Objective], constraints: Sequence[Constraint | Bound]
) -> StackedProblem:
    """Eq. (4): the block-diagonal weights and Jacobians of Eqs. (1, 2) stacked into E, f, G, h."""
    E_rows, f_rows, G_rows, h_rows = [], [], [], []
    lb, ub = np.full(N_JOINTS, -np.inf), np.full(N_JOINTS, np.inf)
    for term in objectives:
        E, f = term.objective_rows(ctx)
        E_rows.append(E)
        f_rows.append(f)
    for term in constraints:
        if hasattr(term, "bounds"):
            lo, hi = term.bounds(ctx)
            lb, ub = np.maximum(lb, lo), np.minimum(ub, hi)
        else:
            G, h = term.constraint_rows(ctx)
            G_rows.append(G)
            h_rows.append(h)
    empty = np.zeros((0, N_JOINTS))
    return StackedProblem(
        E=np.vstack(E_rows) if E_rows else empty,
        f=np.concatenate(f_rows) if f_rows else np.zeros(0),
        G=np.vstack(G_rows) if G_rows else empty,
        h=np.concatenate(h_rows) if h_rows else np.zeros(0),
        lb=lb,
        ub=ub,
    )


def max_violation(problem: StackedProblem, dq: NDArray[np.float64]) -> float:
    residuals = [np.zeros(1), problem.lb - dq, dq - problem.ub]
    if problem.G.shape[0]:
        residuals.append(problem.h - problem.G @ dq)
    return float(max(np.max(r) for r in residuals))


class Controller:
    """Solves the stacked problem with a qpsolvers backend (daqp by default, see DEFAULT_SOLVER)."""

    def __init__(self, solver: str = DEFAULT_SOLVER) -> None:
        if solver not in qpsolvers.available_solvers:
            raise ValueError(
                f"QP solver {solver!r} is not installed; available: {', '.join(qpsolvers.available_solvers)}"
            )
        self.solver = solver

    def solve(
        self,
        ctx: ControlContext,
        objectives: Sequence[Objective],
        constraints: Sequence[Constraint | Bound],
    ) -> QPResult:
        problem = stack(ctx, objectives, constraints)
        return self.solve_stacked(problem)

    def solve_stacked(self, problem: StackedProblem) -> QPResult:
        zero = np.zeros(N_JOINTS)
        arrays = (problem.E, problem.f, problem.G, problem.h)
        if (
            not all(np.all(np.isfinite(a)) for a in arrays)
            or np.any(np.isnan(problem.lb))
            or np.any(np.isnan(problem.ub))
        ):
            return QPResult(zero, QP_NON_FINITE, 0.0, np.inf, "the problem contains NaN or inf")
        if np.any(problem.lb > problem.ub):
            return QPResult(zero, QP_INFEASIBLE, 0.0, np.inf, "joint bounds cross (lb > ub)")
        P = problem.E.T @ problem.E
        q = -problem.E.T @ problem.f
        G = -problem.G if problem.G.shape[0] else None
        h = -problem.h if problem.G.shape[0] else None
        qp = qpsolvers.Problem(P, q, G, h, lb=problem.lb, ub=problem.ub)
        start = time.perf_counter()
        try:
            solution = qpsolvers.solve_problem(qp, solver=self.solver, **SOLVER_OPTIONS.get(self.solver, {}))
        except Exception as error:  # a backend may raise anything; the loop must not die of it
            return QPResult(
                zero, QP_SOLVER_ERROR, time.perf_counter() - start, np.inf, f"{type(error).__name__}: {error}"
            )
        elapsed = time.perf_counter() - start
        if not solution.found or solution.x is None:
            return QPResult(zero, QP_INFEASIBLE, elapsed, np.inf, f"{self.solver} found no solution")
        dq = np.asarray(solution.x, dtype=float)
        if not np.all(np.isfinite(dq)):
            return QPResult(zero, QP_NON_FINITE, elapsed, np.inf, f"{self.solver} returned non-finite values")
        violation = max_violation(problem, dq)
        if violation > FEASIBILITY_TOLERANCE:
            return QPResult(
                zero, QP_VIOLATION, elapsed, violation, f"residual {violation:.2e} exceeds {FEASIBILITY_TOLERANCE:.0e}"
            )
        return QPResult(dq, QP_OK, elapsed, violation)
