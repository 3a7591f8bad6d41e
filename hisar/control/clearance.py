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
dear for every obstacle every cycle. So each obstacle has a memory of its last query (:class:`_Memory`)
and an odometer of the scope's motion since (each cycle adds the larger of its two ends'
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


class _Memory:
    """What the last exact query of one obstacle found, and when to ask again."""

    __slots__ = (
        "at_lens",
        "budget",
        "distance",
        "normal",
        "obstacle",
        "odometer",
        "on_obstacle",
        "point",
        "reach",
        "stop",
    )

    def __init__(self, obstacle: Obstacle) -> None:
        self.obstacle = obstacle
        self.stop = obstacle.clearance + STOP_MARGIN  # d_s
        self.odometer = -math.inf  # never queried: due at once
        self.budget = 0.0  # m of motion after the query before the next
        self.distance = math.inf  # m, d0
        self.normal: Point = (0.0, 0.0, 1.0)  # unit, from the obstacle towards the scope, {b}
        self.on_obstacle: Point = (0.0, 0.0, 0.0)  # {b}
        self.point: Point = (0.0, 0.0, 0.0)  # the scope's witness, in {r}
        self.at_lens = True  # whether that is the lens (else a point of the shaft)
        self.reach = 0.0  # m, ‖point‖: how fast {r}'s turning moves it

    @property
    def near(self) -> bool:
        return self.distance < self.stop + ZONE + LOOKAHEAD_FLOOR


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
        self.approach_speed = approach_speed
        self._memories: list[_Memory] = []
        self.set_obstacles(obstacles)
        self.reset()

    @property
    def obstacles(self) -> tuple[Obstacle, ...]:
        return tuple(m.obstacle for m in self._memories)

    def set_obstacles(self, obstacles: Sequence[Obstacle]) -> None:
        """What to keep clear of from now on (the memories of obstacles kept are kept)."""
        kept = {id(m.obstacle): m for m in self._memories}
        self._memories = [kept.get(id(o)) or _Memory(o) for o in obstacles]
        self._tissue = [m for m in self._memories if m.obstacle.tissue]
        self._due = -math.inf  # the new ones are due at once
        self._by_bound: list[_Memory] = []  # the tissue, nearest first by the lower bound
        self._near: list[_Memory] = []  # within the zone at their last query (and not touching)

    def reset(self) -> None:
        """Forget every query and the motion: the next cycle queries every obstacle afresh."""
        obstacles = self.obstacles
        self._memories = []
        self.set_obstacles(obstacles)
        self._seen: Kinematics | None = None
        self._frame: list[float] = []  # the state seen's
        self._ends: tuple[float, ...] | None = None
        self._odometer = self._last_step = 0.0

    # -- the scope and its memories, once per state ---------------------------------------------------

    def scope(self, kinematics: Kinematics, lambda_hat: float) -> tuple[Point, Point]:
        """The scope's segment inside the body, in {b}: its top (the fulcrum at λ̂) and the lens."""
        return _ends(_frame(kinematics), lambda_hat, self.lens_in_r)

    def update(self, kinematics: Kinematics, lambda_hat: float) -> list[float]:
        """Advance the odometer to this state and query what is due; {r}'s top 3 rows, as 12 floats."""
        if kinematics is self._seen:
            return self._frame
        frame = self._frame = _frame(kinematics)
        self._seen = kinematics
        top, lens = _ends(frame, lambda_hat, self.lens_in_r)
        ends = (*top, *lens)
        if self._ends is not None:
            a, b = self._ends, ends
            step = max(
                math.sqrt((a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2 + (a[2] - b[2]) ** 2),
                math.sqrt((a[3] - b[3]) ** 2 + (a[4] - b[4]) ** 2 + (a[5] - b[5]) ** 2),
            )
            self._odometer += step
            self._last_step = step
        self._ends = ends
        odometer, lookahead = self._odometer, 2.0 * self._last_step + LOOKAHEAD_FLOOR
        if odometer + lookahead > self._due:
            due = math.inf
            for memory in self._memories:
                moved = odometer - memory.odometer
                if moved > 0 and moved + lookahead > memory.budget:
                    _query(memory, odometer, frame, top, lens, self.lens_in_r)
                due = min(due, memory.odometer + memory.budget)
            self._due = due
            # The tissue by the lower bound d0 − (odometer − its odometer): in the order of d0 + its
            # odometer, which only a query changes.
            self._by_bound = sorted(self._tissue, key=_bound)
            self._near = [m for m in self._memories if m.near and m.distance > 0]
        return frame

    # -- the damper -----------------------------------------------------------------------------------

    def scale(self, ctx: ControlContext, qp: QPResult) -> QPResult:
        """The answer slowed along its own direction so that no obstacle is approached faster than its
        damper allows (σ Δq*, σ ∈ [0, 1]); ``qp`` itself when nothing needs slowing."""
        if not self._memories or not qp.ok:
            return qp
        frame = self.update(ctx.kinematics, ctx.lambda_hat)
        near = self._near
        if not near:
            return qp
        v0, v1, v2, w0, w1, w2 = (ctx.jacobian("r") @ qp.dq).tolist()  # {r}'s twist, in {r}
        r00, r01, r02, _, r10, r11, r12, _, r20, r21, r22, _ = frame
        scale, limiting, at = 1.0, None, 0.0
        # A witness p moves by at most ‖v‖ + ‖ω‖ ‖p‖; where that is within what the damper allows at
        # the distance's lower bound (d0 − the motion since), it cannot be approached too fast.
        speed, spin = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2), math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
        gain, odometer = self.approach_speed * ctx.dt / INFLUENCE, self._odometer
        for memory in near:
            if speed + spin * memory.reach <= gain * (memory.distance - (odometer - memory.odometer) - memory.stop):
                continue
            nx, ny, nz = memory.normal
            m0, m1, m2 = r00 * nx + r10 * ny + r20 * nz, r01 * nx + r11 * ny + r21 * nz, r02 * nx + r12 * ny + r22 * nz
            px, py, pz = memory.point
            # −ḋ dt = −m · (v + ω × p): how much nearer the witness point p (in {r}) comes.
            approach = -(m0 * (v0 + w1 * pz - w2 * py) + m1 * (v1 + w2 * px - w0 * pz) + m2 * (v2 + w0 * py - w1 * px))
            if approach <= 0:
                continue  # moving away, or along
            d = _plane_distance(memory, frame)
            allowed = max(0.0, self.approach_speed * ctx.dt * (d - memory.stop) / INFLUENCE)
            if allowed < scale * approach:
                scale, limiting, at = allowed / approach, memory, d
        if limiting is None:
            return qp
        # What held Δq* still says what shaped its direction; the clearance says what slowed it.
        return qp._replace(dq=qp.dq * scale, binding=(*qp.binding, Binding(self.name, _status(limiting, at))))

    # -- for people -----------------------------------------------------------------------------------

    def reading(self, kinematics: Kinematics, lambda_hat: float, binding: Sequence[Binding] = ()) -> ClearanceReading:
        """The nearest tissue at this state, and this damper's text in ``binding`` (a cycle's answer's), if any."""
        status = None
        for b in binding:  # (usually none)
            if b.term == self.name:
                status = b.limit
                break
        frame = self.update(kinematics, lambda_hat)
        nearest, distance = None, math.inf
        for memory in self._by_bound:  # the estimate of each, until the next one's bound is beyond the least
            if memory.distance - (self._odometer - memory.odometer) >= distance:
                break
            estimate = _plane_distance(memory, frame)
            if estimate < distance:
                nearest, distance = memory, estimate
        if nearest is None:
            return ClearanceReading(None, None, None, status)
        part = "lens" if nearest.at_lens else "shaft"
        obstacle = nearest.obstacle
        return ClearanceReading(distance, obstacle.label, part, status, obstacle.clearance)


def _mm(distance: float) -> str:
    return f"{math.floor(distance * 1e3 + 1e-9):.0f} mm"  # rounded down: "at least"


def _status(memory: _Memory, d: float) -> str:
    """What the clearance does, for people: "near tissue: slowing (14 mm to the liver)", "holding: ..."."""
    obstacle = memory.obstacle
    held = d - memory.stop < HOLD_BAND
    if obstacle.tissue:
        what = f"{_mm(d)} to the {obstacle.label}"
        return f"{HOLDING} clearance reached ({what})" if held else f"near tissue: slowing ({what})"
    if held:
        return f"{HOLDING} {obstacle.label} reached ({_mm(d)})"
    return f"near {obstacle.label}: slowing ({_mm(d)})"


def _bound(memory: _Memory) -> float:
    return memory.distance + memory.odometer


def _frame(kinematics: Kinematics) -> list[float]:
    """ᵇT_r's top three rows, as 12 floats (scalar arithmetic on them is cheaper than numpy's on 3-vectors)."""
    return kinematics.poses["r"][:3].ravel().tolist()  # (the rows of a 4x4: a view, then one list)


def _ends(frame: list[float], lambda_hat: float, lens_in_r: Point) -> tuple[Point, Point]:
    """The fulcrum at λ̂ ({f} = {r} T(z, −λ̂), Eq. 7) and the lens, in {b}."""
    r00, r01, r02, ox, r10, r11, r12, oy, r20, r21, r22, oz = frame
    lx, ly, lz = lens_in_r
    top = (ox - lambda_hat * r02, oy - lambda_hat * r12, oz - lambda_hat * r22)
    lens = (
        ox + r00 * lx + r01 * ly + r02 * lz,
        oy + r10 * lx + r11 * ly + r12 * lz,
        oz + r20 * lx + r21 * ly + r22 * lz,
    )
    return top, lens


def _plane_distance(memory: _Memory, frame: list[float]) -> float:
    """nᵀ (x − o0): the scope's witness point, where {r} now puts it, from the obstacle's witness plane."""
    if memory.distance <= 0:
        return 0.0
    r00, r01, r02, ox, r10, r11, r12, oy, r20, r21, r22, oz = frame
    px, py, pz = memory.point
    (nx, ny, nz), (qx, qy, qz) = memory.normal, memory.on_obstacle
    x = ox + r00 * px + r01 * py + r02 * pz - qx
    y = oy + r10 * px + r11 * py + r12 * pz - qy
    z = oz + r20 * px + r21 * py + r22 * pz - qz
    return nx * x + ny * y + nz * z


def _query(memory: _Memory, odometer: float, frame: list[float], top: Point, lens: Point, lens_in_r: Point) -> None:
    """Ask the obstacle for the exact nearest points now, and decide when to ask again."""
    obstacle = memory.obstacle
    nearest = obstacle.nearest(top, lens)
    d = nearest.distance
    memory.odometer, memory.distance = odometer, d
    if d <= 0:  # touching or inside: no normal to keep; asked again as soon as the scope moves
        memory.budget = 0.0
        return
    (sx, sy, sz), (qx, qy, qz) = nearest.on_scope, nearest.on_obstacle
    memory.normal = ((sx - qx) / d, (sy - qy) / d, (sz - qz) / d)
    memory.on_obstacle = nearest.on_obstacle
    r00, r01, r02, ox, r10, r11, r12, oy, r20, r21, r22, oz = frame
    x, y, z = sx - ox, sy - oy, sz - oz
    memory.point = (r00 * x + r10 * y + r20 * z, r01 * x + r11 * y + r21 * z, r02 * x + r12 * y + r22 * z)
    memory.at_lens = sum((a - b) ** 2 for a, b in zip(memory.point, lens_in_r, strict=True)) < 1e-12
    memory.reach = math.sqrt(sum(a * a for a in memory.point))
    # Near: asked again before the motion could bring it within d_min (or for the plane's accuracy);
    # far: before it could enter the zone.
    memory.budget = min(d - obstacle.clearance, ACCURACY) if memory.near else min(d - memory.stop - ZONE, FAR_ACCURACY)
