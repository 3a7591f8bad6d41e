"""The controller: the terms fill the shared tableau of Eq. (4), and one QP is solved per cycle.

    minimize ‖E Δq − f‖   subject to   G Δq ≥ h,  lb ≤ Δq ≤ ub

becomes the QP ½ Δqᵀ (EᵀE) Δq − (Eᵀf)ᵀ Δq with h ≤ G Δq for daqp (−G Δq ≤ −h for qpsolvers). The
tableau (hisar.control.tableau) is reserved once per task shape and filled in place every cycle.
A solve that fails, or returns something that does not satisfy the constraints, is a status with
Δq = 0, never an exception: the robot holds still.
"""

from __future__ import annotations

import functools
import time
from collections.abc import Sequence
from typing import NamedTuple

import daqp
import numpy as np
import qpsolvers
from numpy.typing import NDArray

from hisar.control.context import ControlContext
from hisar.control.tableau import CROSSED_BOUNDS, NON_FINITE_PROBLEM, Binding, Tableau, Term
from hisar.geometry import N_JOINTS  # the default arm's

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


class QPResult(NamedTuple):
    dq: NDArray[np.float64]  # rad; zeros unless status is "ok"
    status: str
    solve_time: float  # s, the solver call alone
    max_violation: float  # the largest constraint residual of the answer, scaled units
    detail: str = ""
    binding: tuple[Binding, ...] = ()  # the constraint terms holding an ok answer, and what they hold

    @property
    def ok(self) -> bool:
        return self.status == QP_OK


@functools.cache
def _still(n: int) -> NDArray[np.float64]:
    """n zeros, read-only (shared by every answer that holds still)."""
    zero = np.zeros(n)
    zero.setflags(write=False)
    return zero


class Controller:
    """Fills a task's tableau and solves it with a qpsolvers backend (daqp by default, see DEFAULT_SOLVER).

    daqp is called directly (its Python API is the same C solver that qpsolvers wraps, without the
    conversions); every other backend goes through qpsolvers. A controller owns its tableaus and
    refills them every cycle: one controller per control loop (each Simulation has its own).
    """

    def __init__(self, solver: str = DEFAULT_SOLVER) -> None:
        if solver not in qpsolvers.available_solvers:
            raise ValueError(
                f"QP solver {solver!r} is not installed; available: {', '.join(qpsolvers.available_solvers)}"
            )
        self.solver = solver
        self._backend = self._solve_daqp if solver == "daqp" else self._solve_qpsolvers
        self._tableaus: dict[tuple[object, ...], Tableau] = {}  # one per task shape and joint count

    def tableau(self, terms: tuple[Term, ...], n: int = N_JOINTS) -> Tableau:
        """The tableau for this task shape (its terms' classes, in order) over n joints, reserved on first use."""
        key = (n, *map(type, terms))
        tableau = self._tableaus.get(key)
        if tableau is None:
            tableau = self._tableaus[key] = Tableau(terms, n)
        return tableau

    def fill(self, ctx: ControlContext, terms: tuple[Term, ...]) -> Tableau:
        """This cycle's problem: the terms fill their rows of the tableau of their shape."""
        tableau = self.tableau(terms, len(ctx.q))
        tableau.fill(ctx, terms)
        return tableau

    def solve(self, ctx: ControlContext, objectives: Sequence[Term], constraints: Sequence[Term]) -> QPResult:
        return self.solve_tableau(self.fill(ctx, (*objectives, *constraints)))

    def solve_tableau(self, tableau: Tableau) -> QPResult:
        """Solve the tableau as its terms last filled it; an ok answer says which terms bind."""
        zero = _still(tableau.n)  # Δq of every failed solve: hold still
        problem = tableau.problem  # (found as the tableau was filled)
        if problem == NON_FINITE_PROBLEM:
            return QPResult(zero, QP_NON_FINITE, 0.0, np.inf, "the problem contains NaN or inf")
        if problem == CROSSED_BOUNDS:  # (infinite bounds are allowed)
            return QPResult(zero, QP_INFEASIBLE, 0.0, np.inf, "joint bounds cross (lb > ub)")
        start = time.perf_counter()
        try:
            dq = self._backend(tableau)
        except Exception as error:  # a backend may raise anything; the loop must not die of it
            return QPResult(
                zero, QP_SOLVER_ERROR, time.perf_counter() - start, np.inf, f"{type(error).__name__}: {error}"
            )
        elapsed = time.perf_counter() - start
        if dq is None:
            return QPResult(zero, QP_INFEASIBLE, elapsed, np.inf, f"{self.solver} found no solution")
        violation = tableau.violation(dq)  # (NaN when dq is not finite)
        if violation != violation:
            return QPResult(zero, QP_NON_FINITE, elapsed, np.inf, f"{self.solver} returned non-finite values")
        if violation > FEASIBILITY_TOLERANCE:
            return QPResult(
                zero, QP_VIOLATION, elapsed, violation, f"residual {violation:.2e} exceeds {FEASIBILITY_TOLERANCE:.0e}"
            )
        return QPResult(dq, QP_OK, elapsed, violation, binding=tableau.binding(dq))

    def _solve_daqp(self, tableau: Tableau) -> NDArray[np.float64] | None:
        """daqp.solve on lower ≤ [I; G] Δq ≤ upper: the first n rows are simple bounds on Δq."""
        options = SOLVER_OPTIONS.get(self.solver, {})  # read per call: bench/solvers.py varies them
        P, c = tableau.cost()
        x, _, exitflag, _ = daqp.solve(P, c, tableau.G, tableau.upper, tableau.lower, tableau.sense, **options)
        return np.asarray(x, dtype=float) if exitflag > 0 else None  # as qpsolvers: found when exitflag > 0

    def _solve_qpsolvers(self, tableau: Tableau) -> NDArray[np.float64] | None:
        G, h = tableau.active_rows()
        P, c = tableau.cost()
        qp = qpsolvers.Problem(P, c, -G if len(h) else None, -h if len(h) else None, lb=tableau.lb, ub=tableau.ub)
        solution = qpsolvers.solve_problem(qp, solver=self.solver, **SOLVER_OPTIONS.get(self.solver, {}))
        if not solution.found or solution.x is None:
            return None
        return np.asarray(solution.x, dtype=float)
