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
from collections.abc import Callable
from enum import Enum
from functools import partial
from typing import NamedTuple, Protocol

import numpy as np
from numpy.typing import NDArray

from hisar.control.context import ControlContext
from hisar.geometry import N_JOINTS  # the default arm's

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
        m, k, rows = counts[CONSTRAINT], counts[JOINT_OBJECTIVE], counts[OBJECTIVE]
        # The cost's rows, stacked: the task-frame objectives' (E, f), then one n x n block per joint
        # objective, diag(w) with w ⊙ Δq_d in f (ʲJ = I, Section 2), so that P = E'ᵀE' and c = −E'ᵀf'
        # are two products (summing EᵀE and the W² terms apart took nine numpy calls).
        self._E_all, self._f_all = np.zeros((rows + k * n, n)), np.zeros(rows + k * n)
        self.E, self.f = self._E_all[:rows], self._f_all[:rows]
        # W[j] is the diagonal of joint objective j's block (a strided view: the terms write into it).
        self.W = np.lib.stride_tricks.as_strided(
            self._E_all[rows:], shape=(k, n), strides=(n * n * self._E_all.itemsize, (n + 1) * self._E_all.itemsize)
        )
        self.delta_q_d = np.zeros((k, n))
        self._weighted_targets = self._f_all[rows:].reshape(k, n)  # w ⊙ Δq_d, per joint objective
        self.bound_lb, self.bound_ub = np.zeros((counts[BOUND], n)), np.zeros((counts[BOUND], n))
        # What the solver reads: the cost ½ Δqᵀ P Δq + cᵀ Δq and lower ≤ A Δq ≤ upper, A = [I; G]
        # (daqp's form: the box lb ≤ Δq ≤ ub, the intersection of the bound terms', then
        # h ≤ G Δq ≤ NO_UPPER). P, c, A and lower share one buffer, so that one sum tells whether
        # all of them are finite; G, lb, ub and h are views.
        numbers = np.zeros(n * n + n + (n + m) * n + n + m)
        self._numbers = numbers
        self.P = numbers[: n * n].reshape(n, n)
        self.c = numbers[n * n : n * n + n]
        self.A = numbers[n * n + n : n * n + n + (n + m) * n].reshape(n + m, n)
        self.A[:n] = np.eye(n)
        self.G = self.A[n:]
        self.lower, self.upper = numbers[n * n + n + (n + m) * n :], np.full(n + m, NO_UPPER)
        self.lower[:n], self.upper[:n] = -np.inf, np.inf
        self.lb, self.ub, self.h = self.lower[:n], self.upper[:n], self.lower[n:]
        self.sense = np.zeros(n + m, dtype=np.intc)  # all plain inequalities
        self.residual = np.zeros((2, n + m))  # lower − A Δq, A Δq − upper of the last answer
        self._A_dq = np.zeros(n + m)
        # A residual at or above this binds; +inf where nothing is to be reported: G's upper side
        # (NO_UPPER) and the rows of terms that do not report their limits.
        self._binds_at = np.full((2, n + m), -BINDING_TOLERANCE)
        self._binds_at[1, n:] = np.inf
        self._binds = np.zeros((2, n + m), dtype=bool)  # the last answer's binding rows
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
        # The fold of the bound terms' boxes, one ufunc call per row.
        self._box_steps = _fold(np.maximum, self.bound_lb, self.lb) + _fold(np.minimum, self.bound_ub, self.ub)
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
        for step in self._box_steps:  # lb ≤ Δq ≤ ub: the intersection of the bound terms' boxes
            step()
        self._cost()

    def _cost(self) -> None:
        """P = EᵀE + Σ W_j² and c = −(Eᵀf + Σ W_j² Δq_d): the QP ½ Δqᵀ P Δq + cᵀ Δq, as P = E'ᵀE' and
        c = −E'ᵀf' over the stacked rows (the joint objectives' blocks diag(w), w ⊙ Δq_d)."""
        E_all, c = self._E_all, self.c
        np.multiply(self.W, self.delta_q_d, out=self._weighted_targets)
        np.matmul(E_all.T, E_all, out=self.P)
        np.matmul(E_all.T, self._f_all, out=c)
        np.negative(c, out=c)

    def finite(self) -> bool:
        """Whether P, c, G and h are free of NaN and inf (and so E, f and every term's rows)."""
        # Their sum is finite only if every entry is (a NaN or an inf survives any sum); only a sum
        # that is not (overflow, or lb = −inf when no term bounds Δq) is looked at entry by entry.
        if math.isfinite(self._numbers.sum()):
            return True
        return all(np.isfinite(a).all() for a in (self.P, self.c, self.G, self.h))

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
        n = self.n
        other._numbers = numbers = self._numbers.copy()
        other.P = numbers[: n * n].reshape(n, n)
        other.c = numbers[n * n : n * n + n]
        other.A = numbers[n * n + n : n * n + n + self.A.size].reshape(self.A.shape)
        other.G = other.A[n:]
        other.lower, other.upper = numbers[n * n + n + self.A.size :], self.upper.copy()
        other.lb, other.ub, other.h = other.lower[:n], other.upper[:n], other.lower[n:]
        for key in ("W", "delta_q_d", "bound_lb", "bound_ub", "residual", "_A_dq", "_binds", "_E_all", "_f_all"):
            setattr(other, key, getattr(self, key).copy())
        rows = len(self.E)
        other.E, other.f = other._E_all[:rows], other._f_all[:rows]
        other.views = other._box_steps = ()
        other.active = list(self.active)
        return other

    def violation(self, dq: Vector) -> float:
        """The largest constraint residual of dq (0 when all hold), in the QP's scaled units."""
        A_dq, r = self._A_dq, self.residual
        np.matmul(self.A, dq, out=A_dq)
        np.subtract(self.lower, A_dq, out=r[0])
        np.subtract(A_dq, self.upper, out=r[1])
        np.greater_equal(r, self._binds_at, out=self._binds)
        return max(0.0, *r.ravel().tolist())  # Python's max over a list: numpy's reductions cost ~1 µs each

    def binding(self, dq: Vector) -> tuple[Binding, ...]:
        """The terms whose rows hold ``dq`` (the answer :meth:`violation` was last given), with what binds.

        A row binds when its residual is within BINDING_TOLERANCE of zero. A side of the box binds for
        the bound terms whose own side it is (the box is their intersection).
        """
        n = self.n
        tight = np.flatnonzero(self._binds).tolist()
        if not tight or self.filled_by is None:
            return ()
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


def _fold(ufunc: np.ufunc, rows: Vector, out: Vector) -> tuple[Callable[[], object], ...]:
    """Steps that make out = ufunc(...ufunc(rows[0], rows[1])..., rows[-1]), in this order, in place.

    One ufunc call per row: a numpy reduction costs several times more on a few short rows. No rows,
    no steps (out keeps its initial value).
    """
    if len(rows) == 0:
        return ()
    if len(rows) == 1:
        return (partial(np.copyto, out, rows[0]),)
    return (partial(ufunc, rows[0], rows[1], out=out), *(partial(ufunc, out, row, out=out) for row in rows[2:]))
