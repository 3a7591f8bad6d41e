"""The shared tableau of Eq. (4): rows reserved once per task shape, each term fills its own.

    minimize ‖E Δq − f‖² + Σ_j ‖W_j (Δq − Δq_d)‖²   subject to   G Δq ≥ h,  lb ≤ Δq ≤ ub

As in sawConstraintController (the C++ descendant of this paper's controller), a task's terms are
laid out once: every term owns a fixed block of rows of one part of the tableau, and each cycle it
writes into views of those rows. No array is stacked or allocated for the problem per cycle: the
solver reads the same arrays every cycle.

The four kinds of term and the rows they fill:

===================  ========================================================  =========================
kind                 rows                                                      example
===================  ========================================================  =========================
``OBJECTIVE``        ``rows`` rows of (E, f), already weighted (Eq. 1)         a task frame {g}, {c}
``JOINT_OBJECTIVE``  one row of (W, Δq_d): ‖diag(w) (Δq − Δq_d)‖², ʲJ = I       minimum motion
``CONSTRAINT``       ``rows`` rows of (G, h), G Δq ≥ h (Eqs. 2, 3)              the fulcrum, Eq. (6)
``BOUND``            one row of (lb, ub), a constraint with ʲJ = I             joint and velocity limits
===================  ========================================================  =========================

A term's ``fill`` returns whether it is active this cycle (``Tableau.active`` keeps the flags of the
last fill). A term whose rows depend only on its own (immutable) fields, the geometry and the
period declares ``static = True``: the tableau fills it again only when one of those changes. An
inactive objective's rows are zero, an inactive bound's box is unbounded, and an inactive
constraint's rows are ``0 Δq ≥ FREE_ROW`` (never binding; daqp answers bit for bit as if the row
were absent), written once when the term goes inactive.

Joint-space objectives add W² to the diagonal of P (their rows stacked under E as blocks diag(w),
ʲJ = I), and the bound terms are intersected into one box, which the solver takes as simple
bounds. Constraint and bound terms also say what their rows mean when they bind (``Limit.limit``):
that is the panel's "blocked by".
"""

from __future__ import annotations

import math
from enum import Enum
from typing import NamedTuple, Protocol

import numpy as np
from numpy.typing import NDArray

from hisar.control.context import ControlContext
from hisar.geometry import N_JOINTS  # the default arm's
from hisar.jit import kernel

Vector = NDArray[np.float64]


class Kind(Enum):
    OBJECTIVE = "objective"
    JOINT_OBJECTIVE = "joint objective"
    CONSTRAINT = "constraint"
    BOUND = "bound"


OBJECTIVE, JOINT_OBJECTIVE, CONSTRAINT, BOUND = Kind

# daqp takes two-sided rows l ≤ A x ≤ u and reads |bounds| ≥ 1e30 as infinite (qpsolvers uses the same).
NO_UPPER = 1e30  # the upper side of G Δq ≥ h
FREE_ROW = -1e30  # the lower side of an inactive constraint row, 0 Δq ≥ FREE_ROW
# A constraint binds at an answer whose residual is within this of zero, in the QP's scaled units
# (mm, rad): far above the solvers' rounding on an active row, far below any motion.
BINDING_TOLERANCE = 1e-9


# What an inactive term's rows hold: nothing to the cost, nothing binding.
_INACTIVE = {
    OBJECTIVE: (0.0, 0.0),
    JOINT_OBJECTIVE: (0.0, 0.0),
    CONSTRAINT: (0.0, FREE_ROW),
    BOUND: (-np.inf, np.inf),
}


class Term(Protocol):
    """One objective or constraint: its kind, its rows, and how it fills them."""

    kind: Kind
    rows: int  # rows it owns in its part of the tableau (1 for JOINT_OBJECTIVE and BOUND)

    @property
    def name(self) -> str:
        """What the term is, for people (the panel, logs)."""
        ...

    def fill(self, ctx: ControlContext, A: Vector, b: Vector) -> bool:
        """Write this cycle's rows into the views A, b; False if the term is inactive this cycle.

        OBJECTIVE: A = E rows (rows × n joints), b = f. CONSTRAINT: A = G rows, b = h.
        JOINT_OBJECTIVE: A = w, b = Δq_d (n-vectors). BOUND: A = lb, b = ub (n-vectors).
        """
        ...


class Limit(Term, Protocol):
    """A constraint or bound term, which also says what its binding rows mean.

    A term whose binding is no news to the operator (the fulcrum, which binds whenever the scope
    pivots) sets the class attribute ``reports = False``; its rows are then never looked at.
    """

    def limit(self, ctx: ControlContext, row: int) -> str | None:
        """What holds the motion when ``row`` binds (BOUND: joint i's lower side is row i, its upper
        side row n + i), or None if that is no limit to tell the operator about."""
        ...


class Binding(NamedTuple):
    """A term holding this cycle's answer on one of its rows."""

    term: str  # the term's name
    limit: str  # what binds, for the operator


class Tableau:
    """The arrays of Eq. (4) for one task shape (the kinds and row counts of its terms, in order)."""

    def __init__(self, terms: tuple[Term, ...], n: int = N_JOINTS) -> None:
        """Reserve the arrays for these terms over n joints (7, or 8 on the redundant arm)."""
        counts = dict.fromkeys(Kind, 0)
        placement = []  # (kind, first row, rows) per term
        for term in terms:
            placement.append((term.kind, counts[term.kind], term.rows))
            counts[term.kind] += term.rows
        self.n = n
        m, k, rows, nb = counts[CONSTRAINT], counts[JOINT_OBJECTIVE], counts[OBJECTIVE], counts[BOUND]
        self._shape = (n, rows, k, nb, m)
        # What the terms write, in one buffer (the kernels are handed one array, not six): the
        # objectives' (E, f), the joint objectives' (W, Δq_d), the bound terms' (lb, ub) rows.
        sizes = (rows * n, rows, k * n, k * n, nb * n, nb * n)
        rows_buffer = np.zeros(sum(sizes))
        self._rows = rows_buffer
        E, f, W, delta_q_d, bound_lb, bound_ub = np.split(rows_buffer, np.cumsum(sizes)[:-1])
        self.E, self.f = E.reshape(rows, n), f
        self.W, self.delta_q_d = W.reshape(k, n), delta_q_d.reshape(k, n)
        self.bound_lb, self.bound_ub = bound_lb.reshape(nb, n), bound_ub.reshape(nb, n)
        # What the solver reads, in one buffer too: the cost ½ Δqᵀ P Δq + cᵀ Δq and lower ≤ A Δq ≤
        # upper, A = [I; G] (daqp's form: the box lb ≤ Δq ≤ ub, the intersection of the bound terms',
        # then h ≤ G Δq ≤ NO_UPPER); G, lb, ub and h are views.
        sizes = (n * n, n, (n + m) * n, n + m, n + m)
        numbers = np.zeros(sum(sizes))
        self._numbers = numbers
        P, c, A, lower, upper = np.split(numbers, np.cumsum(sizes)[:-1])
        self.P, self.c, self.A, self.lower, self.upper = P.reshape(n, n), c, A.reshape(n + m, n), lower, upper
        self.A[:n] = np.eye(n)
        self.G = self.A[n:]
        self.lower[:n], self.upper[:n], self.upper[n:] = -np.inf, np.inf, NO_UPPER
        self.lb, self.ub, self.h = self.lower[:n], self.upper[:n], self.lower[n:]
        self.sense = np.zeros(n + m, dtype=np.intc)  # all plain inequalities
        self.residual = np.zeros((2, n + m))  # lower − A Δq, A Δq − upper of the last answer
        # A residual at or above this binds; +inf where nothing is to be reported: G's upper side
        # (NO_UPPER) and the rows of terms that do not report their limits.
        self._binds_at = np.full((2, n + m), -BINDING_TOLERANCE)
        self._binds_at[1, n:] = np.inf
        self._binds = np.zeros((2, n + m), dtype=np.bool_)  # the last answer's binding rows
        self._any_binding = False
        self.problem = 0  # what the last fill found wrong: 0, NON_FINITE_PROBLEM or CROSSED_BOUNDS
        # This cycle's active flags, term by term. True before the first fill, so that a term inactive
        # from the start writes its inactive rows once (they then stay as written until it is active).
        self.active = [True] * len(terms)
        # A term whose rows depend only on its own fields, the geometry and the period (``static``):
        # filled again only when one of those changes (the same object: they are immutable).
        self._static = [bool(getattr(term, "static", False)) for term in terms]
        self._filled_for: list[tuple[object, object, float] | None] = [None] * len(terms)
        # The views each term fills, made once.
        parts = {
            OBJECTIVE: (self.E, self.f),
            JOINT_OBJECTIVE: (self.W, self.delta_q_d),
            CONSTRAINT: (self.G, self.h),
            BOUND: (self.bound_lb, self.bound_ub),
        }
        self.views: tuple[tuple[Vector, Vector], ...] = tuple(
            (parts[kind][0][i : i + r], parts[kind][1][i : i + r])
            if kind in (OBJECTIVE, CONSTRAINT)
            else (parts[kind][0][i], parts[kind][1][i])
            for kind, i, r in placement
        )
        # G row -> (term index, its own row), for "blocked by".
        self.constraint_owner = tuple(
            (t, r) for t, (kind, _, rows) in enumerate(placement) if kind is CONSTRAINT for r in range(rows)
        )
        self.bound_owner = tuple(t for t, (kind, _, _) in enumerate(placement) if kind is BOUND)
        for row, (t, _) in enumerate(self.constraint_owner):
            if not getattr(terms[t], "reports", True):
                self._binds_at[0, n + row] = np.inf
        self.filled_by: tuple[ControlContext, tuple[Term, ...]] | None = None  # the last fill's (ctx, terms)

    def fill(self, ctx: ControlContext, terms: tuple[Term, ...]) -> None:
        """Every term fills its rows; then the box and the cost are formed from them, in place."""
        self.filled_by = (ctx, terms)
        active, static, filled_for = self.active, self._static, self._filled_for
        for i, (term, (A, b)) in enumerate(zip(terms, self.views, strict=True)):
            if static[i]:
                last = filled_for[i]  # (by identity: terms compare their arrays by value)
                if last is not None and last[0] is term and last[1] is ctx.geometry and last[2] == ctx.dt:
                    continue  # its rows are as it wrote them
                filled_for[i] = (term, ctx.geometry, ctx.dt)
            on = term.fill(ctx, A, b)
            if not on and active[i]:
                A[...], b[...] = _INACTIVE[term.kind]
            active[i] = on
        self.problem = _finish(self._rows, self._numbers, *self._shape)

    def finite(self) -> bool:
        """Whether P, c, G, h and the box of the last fill are free of NaN (and, but for the box, of inf)."""
        return self.problem != NON_FINITE_PROBLEM

    def active_rows(self) -> tuple[Vector, Vector]:
        """(G, h) without the inactive rows (copies): for backends that would warn about 0 Δq ≥ FREE_ROW."""
        rows = self.h > FREE_ROW
        return self.G[rows], self.h[rows]

    def cost(self) -> tuple[Vector, Vector]:
        """(P, c) of the last fill: the QP ½ Δqᵀ P Δq + cᵀ Δq (read-only by convention)."""
        return self.P, self.c

    def copy(self) -> Tableau:
        """A snapshot of this cycle's problem (the arrays copied), e.g. to solve it again later; not fillable."""
        other = object.__new__(Tableau)
        other.__dict__.update(self.__dict__)
        n, rows, k, nb, m = self._shape
        other._rows, other._numbers = self._rows.copy(), self._numbers.copy()
        sizes = (rows * n, rows, k * n, k * n, nb * n, nb * n)
        E, f, W, delta_q_d, bound_lb, bound_ub = np.split(other._rows, np.cumsum(sizes)[:-1])
        other.E, other.f = E.reshape(rows, n), f
        other.W, other.delta_q_d = W.reshape(k, n), delta_q_d.reshape(k, n)
        other.bound_lb, other.bound_ub = bound_lb.reshape(nb, n), bound_ub.reshape(nb, n)
        sizes = (n * n, n, (n + m) * n, n + m, n + m)
        P, c, A, lower, upper = np.split(other._numbers, np.cumsum(sizes)[:-1])
        other.P, other.c, other.A, other.lower, other.upper = P.reshape(n, n), c, A.reshape(n + m, n), lower, upper
        other.G = other.A[n:]
        other.lb, other.ub, other.h = other.lower[:n], other.upper[:n], other.lower[n:]
        other.residual, other._binds = self.residual.copy(), self._binds.copy()
        other.views = ()
        other.active = list(self.active)
        return other

    def violation(self, dq: Vector) -> float:
        """The largest constraint residual of dq (0 when all hold; inf for a NaN), in the QP's scaled units."""
        n, _, _, _, m = self._shape
        worst = _residuals(self._numbers, dq, self.residual, self._binds_at, self._binds, n, m)
        self._any_binding = _any(self._binds)
        return worst

    def binding(self, dq: Vector) -> tuple[Binding, ...]:
        """The terms whose rows hold ``dq`` (the answer :meth:`violation` was last given), with what binds.

        A row binds when its residual is within BINDING_TOLERANCE of zero. A side of the box binds for
        the bound terms whose own side it is (the box is their intersection).
        """
        n = self.n
        if not self._any_binding or self.filled_by is None:
            return ()
        tight = np.flatnonzero(self._binds).tolist()
        ctx, terms = self.filled_by
        rows = n + len(self.constraint_owner)
        found = []
        for i in tight:
            upper, row = divmod(i, rows)  # residual[0]: lower sides, residual[1]: upper sides
            if row >= n:
                if not upper:  # (G's upper side is NO_UPPER: never binds)
                    found.append(self.constraint_owner[row - n])
                continue
            own, side = (self.bound_ub, self.ub) if upper else (self.bound_lb, self.lb)
            for k, t in enumerate(self.bound_owner):
                if own[k, row] == side[row]:
                    found.append((t, row + n * upper))
        out = []
        for t, row in found:
            term = terms[t]
            text = term.limit(ctx, row)  # type: ignore[attr-defined]  # constraint and bound terms are Limits
            if text is not None:
                out.append(Binding(term.name, text))
        return tuple(out)


# -- kernels (hisar.jit): the cost, the box and the residuals, each one call instead of a dozen --------


NON_FINITE_PROBLEM = 1  # Tableau.problem: NaN or inf in P, c, G or h, or NaN in the box
CROSSED_BOUNDS = 2  # ... the box is empty: lb > ub somewhere


@kernel
def _finish(rows: Vector, numbers: Vector, n: int, m_rows: int, k: int, nb: int, m: int) -> int:
    """P = EᵀE + Σ_j diag(w_j²), c = −(Eᵀf + Σ_j w_j² Δq_d,j) (Eq. 4 with the joint objectives'
    ʲJ = I), the box lb ≤ Δq ≤ ub as the intersection of the bound terms' (NaN kept), from the terms'
    rows; what is wrong with the problem (0: nothing, NON_FINITE_PROBLEM, CROSSED_BOUNDS)."""
    E = rows[: m_rows * n].reshape((m_rows, n))
    o = m_rows * n
    f = rows[o : o + m_rows]
    o += m_rows
    W = rows[o : o + k * n].reshape((k, n))
    o += k * n
    target = rows[o : o + k * n].reshape((k, n))
    o += k * n
    bound_lb = rows[o : o + nb * n].reshape((nb, n))
    o += nb * n
    bound_ub = rows[o : o + nb * n].reshape((nb, n))
    P = numbers[: n * n].reshape((n, n))
    c = numbers[n * n : n * n + n]
    o = n * n + n
    A = numbers[o : o + (n + m) * n].reshape((n + m, n))
    o += (n + m) * n
    lower = numbers[o : o + n + m]
    upper = numbers[o + n + m : o + 2 * (n + m)]
    finite, crossed = True, False
    for a in range(n):
        for b in range(a, n):
            total = 0.0
            for r in range(m_rows):
                total += E[r, a] * E[r, b]
            P[a, b] = total
            P[b, a] = total
        diagonal, linear = 0.0, 0.0
        for j in range(k):
            w2 = W[j, a] * W[j, a]
            diagonal += w2
            linear += w2 * target[j, a]
        P[a, a] += diagonal
        total = 0.0
        for r in range(m_rows):
            total += E[r, a] * f[r]
        c[a] = -(total + linear)
        lo, hi = -math.inf, math.inf
        for j in range(nb):
            x, y = bound_lb[j, a], bound_ub[j, a]
            if x > lo or x != x:  # np.maximum: a NaN wins
                lo = x if lo == lo else lo
            if y < hi or y != y:
                hi = y if hi == hi else hi
        lower[a], upper[a] = lo, hi
        crossed = crossed or lo > hi
        finite = finite and lo == lo and hi == hi
        for b in range(n):
            finite = finite and math.isfinite(P[a, b])
        finite = finite and math.isfinite(c[a])
    for i in range(n, n + m):
        finite = finite and math.isfinite(lower[i])
        for b in range(n):
            finite = finite and math.isfinite(A[i, b])
    return 0 if finite and not crossed else (NON_FINITE_PROBLEM if not finite else CROSSED_BOUNDS)


@kernel
def _residuals(numbers: Vector, dq: Vector, residual: Vector, binds_at: Vector, binds: Vector, n: int, m: int) -> float:
    """residual = (lower − A Δq, A Δq − upper), binds = residual ≥ binds_at; the largest residual (≥ 0,
    inf if any is NaN; NaN if Δq itself is not finite)."""
    for j in range(n):
        if not math.isfinite(dq[j]):
            return math.nan
    o = n * n + n
    A = numbers[o : o + (n + m) * n].reshape((n + m, n))
    o += (n + m) * n
    lower, upper = numbers[o : o + n + m], numbers[o + n + m : o + 2 * (n + m)]
    worst = 0.0
    for i in range(n + m):
        total = 0.0
        for j in range(n):
            total += A[i, j] * dq[j]
        below, above = lower[i] - total, total - upper[i]
        residual[0, i], residual[1, i] = below, above
        binds[0, i] = below >= binds_at[0, i]
        binds[1, i] = above >= binds_at[1, i]
        if below != below or above != above:
            worst = math.inf
        worst = max(worst, below, above)
    return worst


@kernel
def _any(flags: Vector) -> bool:
    for row in flags:
        for flag in row:
            if flag:
                return True
    return False
