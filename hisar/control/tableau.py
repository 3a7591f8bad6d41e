"""The shared tableau of Eq. (4): rows reserved once per task shape, each term fills its own.

    minimize ‖E Δq − f‖² + Σ_j ‖W_j (Δq − Δq_d)‖²   subject to   G Δq ≥ h,  lb ≤ Δq ≤ ub

As in sawConstraintController (the C++ descendant of this paper's controller), a task's terms are
laid out once: every term owns a fixed block of rows of one part of the tableau, and each cycle it
writes into views of those rows. Nothing is stacked or allocated per cycle; the arrays are the same
objects from one cycle to the next.

The four kinds of term and the rows they fill:

==================  =========================================================  ============================
kind                rows                                                       example
==================  =========================================================  ============================
``OBJECTIVE``       ``rows`` rows of (E, f), already weighted (Eq. 1)          a task frame {g}, {c}
``JOINT_OBJECTIVE`` one row of (W, Δq_d): ‖diag(w) (Δq − Δq_d)‖², ʲJ = I        minimum motion
``CONSTRAINT``      ``rows`` rows of (G, h), G Δq ≥ h (Eqs. 2, 3)               the fulcrum, Eq. (6)
``BOUND``           one row of (lb, ub), a constraint with ʲJ = I              joint and velocity limits
==================  =========================================================  ============================

A term's ``fill`` returns whether it is active this cycle. An inactive objective's rows are zero; an
inactive constraint's rows are ``0 Δq ≥ FREE_ROW`` (never binding; daqp answers bit for bit as if
the row were absent). Joint-space objectives add W² to the diagonal of P rather than rows to E, and
the bound terms are intersected into one box, which the solver takes as simple bounds.
"""

from __future__ import annotations

from enum import Enum
from typing import NamedTuple, Protocol

import numpy as np
from numpy.typing import NDArray

from hisar.control.context import ControlContext
from hisar.geometry import N_JOINTS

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

        OBJECTIVE: A = E rows (rows × 7), b = f. CONSTRAINT: A = G rows, b = h. JOINT_OBJECTIVE:
        A = w, b = Δq_d (7-vectors). BOUND: A = lb, b = ub (7-vectors).
        """
        ...


class Limit(Term, Protocol):
    """A constraint or bound term, which also says what its binding rows mean."""

    def limit(self, ctx: ControlContext, row: int) -> str | None:
        """What holds the motion when ``row`` binds (BOUND: joint i's lower side is row i, its upper
        side row 7 + i), or None if that is no limit to tell the operator about."""
        ...


class Binding(NamedTuple):
    """A term holding this cycle's answer on one of its rows."""

    term: str  # the term's name
    limit: str  # what binds, for the operator


class Tableau:
    """The arrays of Eq. (4) for one task shape (the kinds and row counts of its terms, in order)."""

    def __init__(self, terms: tuple[Term, ...]) -> None:
        counts = dict.fromkeys(Kind, 0)
        placement = []  # (kind, first row, rows) per term
        for term in terms:
            placement.append((term.kind, counts[term.kind], term.rows))
            counts[term.kind] += term.rows
        n = N_JOINTS
        self.E, self.f = np.zeros((counts[OBJECTIVE], n)), np.zeros(counts[OBJECTIVE])
        self.W, self.delta_q_d = np.zeros((counts[JOINT_OBJECTIVE], n)), np.zeros((counts[JOINT_OBJECTIVE], n))
        m = counts[CONSTRAINT]
        self.G = np.zeros((m, n))
        self.bound_lb, self.bound_ub = np.zeros((counts[BOUND], n)), np.zeros((counts[BOUND], n))
        # What the solver reads. lower ≤ [I; G] Δq ≤ upper, daqp's form: the box lb ≤ Δq ≤ ub (the
        # intersection of the bound terms'), then h ≤ G Δq ≤ NO_UPPER. lb, ub and h are views of it.
        self.lower, self.upper = np.full(n + m, -np.inf), np.full(n + m, np.inf)
        self.upper[n:] = NO_UPPER
        self.lb, self.ub, self.h = self.lower[:n], self.upper[:n], self.lower[n:]
        self.sense = np.zeros(n + m, dtype=np.intc)  # all plain inequalities
        self.residual = np.zeros(2 * n + m)  # lb − Δq, Δq − ub, h − G Δq of the last answer
        # The cost ½ Δqᵀ P Δq + cᵀ Δq, and its joint-space part.
        self.joint_diagonal, self.joint_target = np.zeros(n), np.zeros(n)  # Σ w², Σ w² Δq_d
        self.P, self.c = np.zeros((n, n)), np.zeros(n)
        self._P_diagonal = self.P.reshape(-1)[:: n + 1]  # a view: P's diagonal
        self._w2 = np.zeros(n)
        self._joint_rows = tuple(zip(self.W, self.delta_q_d, strict=True))  # views, one per joint objective
        self.active = [False] * len(terms)  # this cycle's active flags, term by term
        # The views each term fills, made once.
        parts = {
            OBJECTIVE: (self.E, self.f),
            JOINT_OBJECTIVE: (self.W, self.delta_q_d),
            CONSTRAINT: (self.G, self.h),
            BOUND: (self.bound_lb, self.bound_ub),
        }
        self.views: tuple[tuple[Vector, Vector], ...] = tuple(
            (parts[k][0][i : i + r], parts[k][1][i : i + r])
            if k in (OBJECTIVE, CONSTRAINT)
            else (parts[k][0][i], parts[k][1][i])
            for k, i, r in placement
        )
        # G row -> (term index, its own row), for "blocked by".
        self.constraint_owner = tuple(
            (t, r) for t, (k, _, rows) in enumerate(placement) if k is CONSTRAINT for r in range(rows)
        )
        self.bound_owner = tuple(t for t, (k, _, _) in enumerate(placement) if k is BOUND)
        self._n_bounds = counts[BOUND]
        self.filled_by: tuple[ControlContext, tuple[Term, ...]] | None = None  # the last fill's (ctx, terms)

    def fill(self, ctx: ControlContext, terms: tuple[Term, ...]) -> None:
        """Every term fills its rows; then the box and the cost are formed from them, in place."""
        self.filled_by = (ctx, terms)
        active = self.active
        for i, (term, (A, b)) in enumerate(zip(terms, self.views, strict=True)):
            on = active[i] = term.fill(ctx, A, b)
            if not on:
                A[...] = 0.0
                b[...] = FREE_ROW if term.kind is CONSTRAINT else 0.0
        if self._n_bounds:  # lb ≤ Δq ≤ ub: the intersection of the bound terms' boxes
            np.max(self.bound_lb, axis=0, out=self.lb)
            np.min(self.bound_ub, axis=0, out=self.ub)
        self._cost()

    def _cost(self) -> None:
        """P = EᵀE + Σ W_j² and c = −(Eᵀf + Σ W_j² Δq_d): the QP ½ Δqᵀ P Δq + cᵀ Δq."""
        diagonal, target, w2 = self.joint_diagonal, self.joint_target, self._w2
        diagonal[:] = 0.0
        target[:] = 0.0
        for w, delta_q_d in self._joint_rows:
            np.multiply(w, w, out=w2)
            diagonal += w2
            w2 *= delta_q_d
            target += w2
        E = self.E
        np.matmul(E.T, E, out=self.P)
        self._P_diagonal += diagonal
        np.matmul(E.T, self.f, out=self.c)
        self.c += target
        np.negative(self.c, out=self.c)

    def cost(self) -> tuple[Vector, Vector]:
        """(P, c) of the last fill: the QP ½ Δqᵀ P Δq + cᵀ Δq (read-only by convention)."""
        return self.P, self.c

    def copy(self) -> Tableau:
        """A snapshot of this cycle's problem (the arrays copied), e.g. to solve it again later; not fillable."""
        other = object.__new__(Tableau)
        for key, value in self.__dict__.items():
            other.__dict__[key] = value.copy() if isinstance(value, np.ndarray) else value
        n = N_JOINTS
        other.lb, other.ub, other.h = other.lower[:n], other.upper[:n], other.lower[n:]
        other._P_diagonal = other.P.reshape(-1)[:: n + 1]
        other.views = other._joint_rows = ()
        other.active = list(self.active)
        return other

    def violation(self, dq: Vector) -> float:
        """The largest constraint residual of dq (0 when all hold), in the QP's scaled units."""
        n, r = N_JOINTS, self.residual
        np.subtract(self.lb, dq, out=r[:n])
        np.subtract(dq, self.ub, out=r[n : 2 * n])
        np.matmul(self.G, dq, out=r[2 * n :])
        np.subtract(self.h, r[2 * n :], out=r[2 * n :])
        return max(0.0, *r.tolist())  # Python's max over a list: numpy's reductions cost ~1 µs each

    def binding(self, dq: Vector) -> tuple[Binding, ...]:
        """The terms whose rows hold ``dq`` (the answer :meth:`violation` was last given), with what binds.

        A row binds when its residual is within BINDING_TOLERANCE of zero. A side of the box binds for
        the bound terms whose own side it is (the box is their intersection).
        """
        n = N_JOINTS
        tight = np.flatnonzero(self.residual >= -BINDING_TOLERANCE).tolist()
        if not tight or self.filled_by is None:
            return ()
        ctx, terms = self.filled_by
        found = []
        for i in tight:
            if i >= 2 * n:
                found.append(self.constraint_owner[i - 2 * n])
                continue
            joint, upper = i % n, i >= n
            own, side = (self.bound_ub, self.ub) if upper else (self.bound_lb, self.lb)
            for k, t in enumerate(self.bound_owner):
                if own[k, joint] == side[joint]:
                    found.append((t, joint + n * upper))
        out = []
        for t, row in found:
            term = terms[t]
            text = term.limit(ctx, row)  # type: ignore[attr-defined]  # constraint and bound terms are Limits
            if text is not None:
                out.append(Binding(term.name, text))
        return tuple(out)
