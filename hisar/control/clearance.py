"""The scope keeps clear of tissue and of no-go regions: a velocity damper on its distance to them.

For each obstacle near the scope inside the body (the segment of its axis from the fulcrum to the
lens, hisar.proximity), Faverjon and Tournassoud's velocity damper bounds the rate of approach:

    ḋ ≥ −ξ (d − d_s) / (d_i − d_s)

d the distance, d_s = d_min + STOP_MARGIN where the approach stops, d_i = d_s + INFLUENCE, ξ =
APPROACH_SPEED the approach allowed at d_i (and proportionally more further out, up to d_s + ZONE,
beyond which nothing is looked at). Over a cycle ḋ dt ≈ nᵀ J_p Δq, n the unit normal from the
obstacle's witness point to the scope's, J_p the position Jacobian of the scope's witness (a point
fixed in {r}): nᵀ J_p Δq = m · (v + ω × p), (v, ω) = ʳJ Δq, m = ᵇR_rᵀ n, p the point in {r}.

How it is kept: by slowing the QP's answer along its own direction, Δq = σ Δq*, σ ∈ [0, 1] the largest
that meets every obstacle's bound (MoveIt Servo's "decelerate, then halt, for collision"). Every
other constraint (Eq. 6, the joint, speed and insertion limits, the singularity damper outside its
stop) is a convex set containing Δq = 0, so σ Δq* still meets them. As rows of G, h in the QP, the
bound deflected the motion instead of slowing it: a zoom-in held against the cavity floor slid the
lens 180 mm across it, through the task's L-weighted rows (Appendix I weighs the zoom's z 100 times
its x and y), where a surgeon expects the zoom to stop. Moving away from an obstacle, or along it, is
never slowed; away from tissue nothing changes, bit for bit.

What it costs. An exact query (hisar.proximity) takes 10-40 µs for a mesh, a QP solve's worth: too
dear for every obstacle every cycle. So each obstacle has a memory of its last query (a row of a
table, hisar.control.clearance_kernels, whose kernels do a cycle's arithmetic) and an odometer of
the scope's motion since (each cycle adds the larger of its two ends'
displacements, which bounds every point of the segment's). A distance is 1-Lipschitz, so the
distance now is at least d0 − (the motion since):

- an obstacle further than the zone by more than the motion since costs nothing;
- a near one is read on its witness plane, d ≈ nᵀ(x − o0) (exact at the query, first order after),
  and queried again before the motion (plus a lookahead of twice the last cycle's) could reach
  d0 − d_min: whatever the shape, convex or not, the scope is never within d_min of it at a cycle.

The memory depends only on the states visited since :meth:`Clearance.reset`, so a recorded session
replays bit for bit when the recording starts with a reset (Teleoperator.end_motion).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import ClassVar, NamedTuple

import numpy as np

from hisar.control import clearance_kernels as k
from hisar.control.context import ControlContext
from hisar.control.controller import QPResult
from hisar.control.tableau import Binding
from hisar.proximity import Obstacle, Point
from hisar.robot import Kinematics

STOP_MARGIN = 0.5e-3  # m: the approach stops this far outside d_min (the status rounds down to d_min)
INFLUENCE = 0.020  # m: d_i − d_s, where the approach allowed is APPROACH_SPEED
APPROACH_SPEED = 0.05  # m/s, ξ: zoom (0.03 m/s at full speed) slows within 12 mm of the stop, pan within 16
ZONE = 0.060  # m beyond d_s looked at: the approach allowed there (0.15 m/s) is more than any jog's
ACCURACY = 2e-3  # m: a near obstacle is queried again after this much motion, for the plane's accuracy
FAR_ACCURACY = 5e-3  # m: and a far one after this much, for the reading's
LOOKAHEAD_FLOOR = 0.1e-3  # m added to twice the last cycle's motion: a motion starting from rest
HOLD_BAND = 0.2e-3  # m: within this of the stop, the clearance "holds" rather than "slows"
HOLDING = "holding:"  # how the status begins when the scope is held at the stop


class ClearanceReading(NamedTuple):
    """The scope's nearest tissue this cycle, and what the clearance did about it, for people."""

    distance: float | None  # m from the scope's axis inside the body (lens or shaft) to the nearest tissue
    tissue: str | None  # its label, e.g. "liver"
    part: str | None  # "lens" or "shaft": which of the scope is nearest
    status: str | None = None  # "near tissue: slowing (14 mm to the liver)", "holding: ...", None
    clearance: float | None = None  # m, d_min (None: no tissue clearance)
    regions: tuple = ()  # the no-go regions in force (hisar.nogo.NoGoRegion), for the page to draw

    @property
    def holding(self) -> bool:
        return self.status is not None and self.status.startswith(HOLDING)


class Clearance:
    """Slows each cycle's answer near the obstacles (the anatomy's tissue, the no-go regions).

    Mutable: the obstacles may change between cycles (:meth:`set_obstacles`). One per simulation: it
    remembers that simulation's last states.
    """

    name: ClassVar[str] = "tissue clearance"  # (QPResult.binding's term, as the constraints' names)

    def __init__(
        self,
        obstacles: Sequence[Obstacle] = (),
        lens_in_r: Point = (0.0, 0.0, -0.3),
        approach_speed: float = APPROACH_SPEED,
    ) -> None:
        """``lens_in_r``: the lens (the origin of {c}) in {r}, m: the end of the scope's segment."""
        self.lens_in_r = lens_in_r
        self._lens_in_r = np.array(lens_in_r, dtype=float)
        self.approach_speed = approach_speed
        self._obstacles: tuple[Obstacle, ...] = ()
        self._table = np.zeros((0, k.COLUMNS))
        self._out = np.zeros(5)  # damp's: σ, its row, its distance, the nearest tissue's distance and row
        self._state = np.zeros(k.STATE)
        self.set_obstacles(obstacles)
        self.reset()

    @property
    def obstacles(self) -> tuple[Obstacle, ...]:
        return self._obstacles

    def set_obstacles(self, obstacles: Sequence[Obstacle]) -> None:
        """What to keep clear of from now on (the memories of obstacles kept are kept)."""
        rows = {id(o): self._table[i] for i, o in enumerate(self._obstacles)}
        self._obstacles = tuple(obstacles)
        table = np.zeros((len(self._obstacles), k.COLUMNS))
        for i, obstacle in enumerate(self._obstacles):
            kept = rows.get(id(obstacle))
            table[i] = kept if kept is not None else _unasked(obstacle)
        self._table, self._due = table, np.zeros(len(table))
        self._state[k.DUE] = -math.inf  # the new ones are due at once
        self._seen_damp: Kinematics | None = None

    def reset(self) -> None:
        """Forget every query and the motion: the next cycle queries every obstacle afresh."""
        for i, obstacle in enumerate(self._obstacles):
            self._table[i] = _unasked(obstacle)
        self._state[:] = 0.0
        self._state[k.DUE] = -math.inf
        self._seen: Kinematics | None = None
        self._seen_damp = None

    # -- the scope and its memories, once per state ---------------------------------------------------

    def scope(self, kinematics: Kinematics, lambda_hat: float) -> tuple[Point, Point]:
        """The scope's segment inside the body, in {b}: its top (the fulcrum at λ̂) and the lens."""
        ends = np.empty(6)
        k.scope_ends(kinematics.poses["r"], lambda_hat, self._lens_in_r, ends)
        top, lens = ends.tolist()[:3], ends.tolist()[3:]
        return (top[0], top[1], top[2]), (lens[0], lens[1], lens[2])

    def update(self, kinematics: Kinematics, lambda_hat: float) -> None:
        """Advance the odometer to this state and ask the obstacles that are due."""
        if kinematics is self._seen:
            return
        self._seen = kinematics
        pose = kinematics.poses["r"]
        if k.advance(pose, lambda_hat, self._lens_in_r, self._state, self._table, LOOKAHEAD_FLOOR, self._due):
            top, lens = self.scope(kinematics, lambda_hat)
            frame = pose[:3].ravel().tolist()
            odometer = float(self._state[k.TRAVELLED])
            for i in np.flatnonzero(self._due).tolist():
                self._table[i] = _asked(self._obstacles[i], top, lens, frame, odometer, self.lens_in_r)
            k.settle(self._table, self._state)

    # -- the damper -----------------------------------------------------------------------------------

    def scale(self, ctx: ControlContext, qp: QPResult) -> QPResult:
        """The answer slowed along its own direction so that no obstacle is approached faster than its
        damper allows (σ Δq*, σ ∈ [0, 1]); ``qp`` itself when nothing needs slowing."""
        if not self._obstacles or not qp.ok:
            return qp
        kinematics = ctx.kinematics
        self.update(kinematics, ctx.lambda_hat)
        out, gain = self._out, self.approach_speed * ctx.dt / INFLUENCE
        k.damp(kinematics.poses["r"], ctx.jacobian("r"), qp.dq, self._table, self._state[k.TRAVELLED], gain, out)
        self._seen_damp = kinematics  # (out[3:] is this state's nearest tissue, for the reading)
        scale, row, at = out[:3].tolist()
        if row < 0:
            return qp
        text = _status(self._obstacles[int(row)], at, float(self._table[int(row), k.STOP]))
        # What held Δq* still says what shaped its direction; the clearance says what slowed it.
        return qp._replace(dq=qp.dq * scale, binding=(*qp.binding, Binding(self.name, text)))

    # -- for people -----------------------------------------------------------------------------------

    def reading(self, kinematics: Kinematics, lambda_hat: float, binding: Sequence[Binding] = ()) -> ClearanceReading:
        """The nearest tissue at this state, and this damper's text in ``binding`` (a cycle's answer's), if any."""
        status = None
        for b in binding:  # (usually none)
            if b.term == self.name:
                status = b.limit
                break
        if kinematics is not self._seen_damp:  # (a cycle that held still: no damp of this state)
            self.update(kinematics, lambda_hat)
            k.nearest_tissue(kinematics.poses["r"], self._table, self._out)
        distance, row = self._out[3:].tolist()
        if row < 0:
            return ClearanceReading(None, None, None, status)
        i = int(row)
        part = "lens" if self._table[i, k.AT_LENS] else "shaft"
        obstacle = self._obstacles[i]
        return ClearanceReading(distance, obstacle.label, part, status, obstacle.clearance)


def _mm(distance: float) -> str:
    return f"{math.floor(distance * 1e3 + 1e-9):.0f} mm"  # rounded down: "at least"


def _status(obstacle: Obstacle, d: float, stop: float) -> str:
    """What the clearance does, for people: "near tissue: slowing (14 mm to the liver)", "holding: ..."."""
    held = d - stop < HOLD_BAND
    if obstacle.tissue:
        what = f"{_mm(d)} to the {obstacle.label}"
        return f"{HOLDING} clearance reached ({what})" if held else f"near tissue: slowing ({what})"
    if held:
        return f"{HOLDING} {obstacle.label} reached ({_mm(d)})"
    return f"near {obstacle.label}: slowing ({_mm(d)})"


def _unasked(obstacle: Obstacle) -> list[float]:
    """The memory of an obstacle never asked: due at once."""
    row = [0.0] * k.COLUMNS
    row[k.DISTANCE], row[k.ODOMETER] = math.inf, -math.inf
    row[k.NORMAL + 2] = 1.0
    row[k.STOP] = obstacle.clearance + STOP_MARGIN  # d_s
    row[k.TISSUE], row[k.AT_LENS], row[k.CLEARANCE] = float(obstacle.tissue), 1.0, obstacle.clearance
    return row


def _asked(
    obstacle: Obstacle, top: Point, lens: Point, frame: list[float], odometer: float, lens_in_r: Point
) -> list[float]:
    """Ask the obstacle for the exact nearest points now; the memory of it, and when to ask again."""
    row = _unasked(obstacle)
    nearest = obstacle.nearest(top, lens)
    d = nearest.distance
    row[k.DISTANCE], row[k.ODOMETER] = d, odometer
    stop = row[k.STOP]
    near = d < stop + ZONE + LOOKAHEAD_FLOOR
    row[k.NEAR] = float(near)
    if d <= 0:  # touching or inside: no normal to keep; asked again as soon as the scope moves
        return row
    (sx, sy, sz), (qx, qy, qz) = nearest.on_scope, nearest.on_obstacle
    row[k.NORMAL : k.NORMAL + 3] = [(sx - qx) / d, (sy - qy) / d, (sz - qz) / d]
    row[k.ON_OBSTACLE : k.ON_OBSTACLE + 3] = [qx, qy, qz]
    r00, r01, r02, ox, r10, r11, r12, oy, r20, r21, r22, oz = frame
    x, y, z = sx - ox, sy - oy, sz - oz
    point = (r00 * x + r10 * y + r20 * z, r01 * x + r11 * y + r21 * z, r02 * x + r12 * y + r22 * z)
    row[k.POINT : k.POINT + 3] = point
    row[k.REACH] = math.sqrt(sum(a * a for a in point))
    row[k.AT_LENS] = float(sum((a - b) ** 2 for a, b in zip(point, lens_in_r, strict=True)) < 1e-12)
    # Near: asked again before the motion could bring it within d_min (or for the plane's accuracy);
    # far: before it could enter the zone (or for the reading's accuracy).
    row[k.BUDGET] = min(d - obstacle.clearance, ACCURACY) if near else min(d - stop - ZONE, FAR_ACCURACY)
    return row
