"""The simulated HISAR: active joints that follow commands, and a passive wrist that complies with the port.

The wrist and the instrument form an inverted pendulum about the port of entry (Section 3.1): given
the active joints θ1..θ3, the passive angles θ4, θ5 take whatever values make the instrument axis
pass through the true port. Only this module knows where the port is; the controller must estimate
it (Section 3.2). The passive solution is closed-form, so it is exact to rounding and never
iterates; what can fail is reported, never hidden:

* ``no_passive_solution``: no wrist angles put the axis through the port (the port is out of reach
  of the holder's geometry, or the wrist is on the wrong side of it);
* ``passive_limit``: the solution exists but a passive angle would leave its limits;
* ``scope_out_of_port``: the port would no longer lie on the shaft (the lens would come out of the
  patient, or the clamp would go into the port).

A step that fails leaves the state untouched (the port, not the wrist, would give).
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hisar.jit import kernel
from hisar.port import CompliantPort, PortModel, PortOptions, WallState, make_port
from hisar.robot import Robot
from hisar.transforms import rot, trans

PLANT_OK = "ok"
NO_PASSIVE_SOLUTION = "no_passive_solution"
PASSIVE_LIMIT = "passive_limit"
BAD_COMMAND = "bad_command"
SCOPE_OUT_OF_PORT = "scope_out_of_port"


class PassiveWristError(ValueError):
    """The passive wrist cannot comply with the port in the requested configuration."""

    def __init__(self, status: str, detail: str) -> None:
        super().__init__(f"{status}: {detail}")
        self.status = status


class PassiveSolution(NamedTuple):
    status: str
    theta4: float = float("nan")
    theta5: float = float("nan")
    lambda_true: float = float("nan")  # m, from {r} to the port along the axis (Eq. 7's λ)
    detail: str = ""
    # m, the pivot's distance from the axis these angles give (Eq. 5's forward product): rounding, if ok
    port_distance: float = float("nan")


class PlantStep(NamedTuple):
    """What one plant step did."""

    status: str
    q: NDArray[np.float64]  # the state after the step (unchanged if status != ok)
    applied_dq: NDArray[np.float64]  # what the joints actually moved
    scaled: bool  # the command exceeded the velocity limits and was scaled down
    port_distance: float  # m
    lambda_true: float  # m
    detail: str = ""
    pivot: NDArray[np.float64] | None = None  # m, the true pivot after the step (the port, if ideal)
    wall_force: NDArray[np.float64] | None = None  # N, the instrument's lateral push on the wall
    port_model: str = "ideal"  # hisar.port.PORT_MODELS


class Plant:
    """The "real" robot: holds the true port and the joint state q = (θ1..θ7), or the 8-axis arm's.

    ``port`` is the port's rest position; ``port_options`` says whether it stays there (ideal, the
    paper's model) or is a pivot in a compliant wall (:mod:`hisar.port`).
    """

    def __init__(
        self,
        robot: Robot,
        dt: float,
        port: ArrayLike | None = None,
        q0: ArrayLike | None = None,
        port_options: PortOptions | None = None,
    ) -> None:
        if not dt > 0:
            raise ValueError(f"dt must be positive, got {dt}")
        self.robot = robot
        self.geometry = g = robot.geometry
        self.dt = float(dt)
        self.port = np.array(g.port if port is None else port, dtype=float)
        if self.port.shape != (3,) or not np.all(np.isfinite(self.port)):
            raise ValueError("port must be a finite 3-vector")
        self._port_options = port_options or PortOptions()  # the wall's constants, kept for a switch
        self.port_model: PortModel = make_port(self.port, self._port_options)
        holder = trans("y", g.d) @ trans("z", -g.e) @ rot("x", -g.alpha_prime) @ trans("y", g.f)
        self._o0 = holder[:3, 3]  # origin of {r} in the holder frame at θ4 = θ5 = 0
        self._u0 = holder[:3, 2]  # the instrument axis in the same frame
        arm = g.arm_spec
        # The linkage's joints in Eq. (5): θ1, θ2, θu (−1: none, the 7-axis arm), θ3; and the constants
        # the closed form reads (a, b, c; o0, u0; the scope's length; the passive limits).
        i1, i2, i3 = 0, 1, arm.passive_joints[0] - 1
        self._linkage = np.array([i1, i2, -1 if arm.upper_arm_roll is None else arm.upper_arm_roll, i3], dtype=np.int64)
        passive = list(arm.passive_joints)
        limits = np.column_stack([g.q_min[passive], g.q_max[passive]]).ravel()
        self._constants = np.concatenate([[g.a, g.b, g.c], self._o0, self._u0, [g.scope_length], limits])
        self._n = g.n_joints
        self._i4, self._i5 = i4, i5 = g.passive_joints  # θ4, θ5 (3, 4; 4, 5 on the 8-axis arm)
        passive = [i4, i5]
        self._passive_limits = tuple(zip(g.q_min[passive].tolist(), g.q_max[passive].tolist(), strict=True))
        self._active = 1.0 - g.arm_spec.passive_mask()  # 1 on the active joints
        self._step_limit = g.v_max * self.dt  # rad per step
        q = np.array(g.q_home if q0 is None else q0, dtype=float)
        solution = self.solve_passive(q, reference=(q[i4], q[i5]))
        if solution.status != PLANT_OK:
            raise PassiveWristError(solution.status, f"at the initial configuration: {solution.detail}")
        q[i4], q[i5] = solution.theta4, solution.theta5
        self._q = q
        self._lambda_true = solution.lambda_true

    @property
    def q(self) -> NDArray[np.float64]:
        return self._q.copy()

    @property
    def lambda_true(self) -> float:
        return self._lambda_true

    @property
    def pivot(self) -> NDArray[np.float64]:
        """The true pivot the instrument axis passes through now (the port itself, if ideal)."""
        return self.port_model.pivot

    def switch_port(self, model: str) -> None:
        """Change the port model between cycles, continuously: the new port starts at the current pivot, at rest.

        Nothing moves at the switch: the instrument axis already passes through the pivot, so θ and λ
        stay as they are. A compliant wall starts unloaded about that point (δ = 0, no force); an
        ideal port becomes the fixed point where the wall left the pivot, up to ``lateral_play``
        aside and ``thickness`` deep of where it rested (snapping back there would swing the wrist).
        ``port`` (the rest position) becomes that point. A ValueError names an unknown model.
        """
        options = dataclasses.replace(self._port_options, model=model)  # (checks the name)
        if model == self.port_model.options.model:
            return
        self.port = self.port_model.pivot.copy()
        self.port_model = make_port(self.port, options)

    def solve_passive(
        self, q: ArrayLike, reference: tuple[float, float], pivot: NDArray[np.float64] | None = None
    ) -> PassiveSolution:
        """θ4, θ5 that put the instrument axis through the pivot (default: the current one), nearest ``reference``.

        In the wrist frame (after T(y,c)) the port is p_w and the axis, at θ4 = θ5 = 0, is the line
        o0 + t u0. Rotations keep lengths, so the port's point on the axis is where ‖o0 + t u0‖ = ‖p_w‖
        (with t = -λ < 0: the port is below {r}); then Ry(θ5) fixes the x component and Rx(θ4) the rest.
        """
        q = np.asarray(q, dtype=float)
        pivot = self.port_model.pivot if pivot is None else pivot
        # The wrist depends on the linkage only (Eq. 5 up to T(y,c), in closed form): p_w, then θ4, θ5,
        # then the axis they give checked against the pivot: one kernel, no kinematics pass.
        code, theta4, theta5, t, distance = _comply(
            q, self._linkage, self._constants, pivot, reference[0], reference[1]
        )
        if code == _OK:
            return PassiveSolution(PLANT_OK, theta4, theta5, -t, port_distance=distance)
        if code == _OUT_OF_PORT:
            return PassiveSolution(SCOPE_OUT_OF_PORT, detail=f"λ = {-t * 1e3:.1f} mm: the lens would leave the patient")
        if code == _LIMIT:
            return PassiveSolution(
                PASSIVE_LIMIT,
                theta4,
                theta5,
                -t,
                detail=f"θ4={math.degrees(theta4):.1f}°, θ5={math.degrees(theta5):.1f}° outside the passive limits",
            )
        return PassiveSolution(NO_PASSIVE_SOLUTION, detail=_NO_SOLUTION[code])

    def step(self, dq: ArrayLike) -> PlantStep:
        """Apply the active part of a commanded Δq for one period and let the passive wrist comply.

        The command is scaled down uniformly (keeping its direction) if any active joint would exceed
        its velocity limit over ``dt``, and clipped to the active joint limits. The passive entries of
        ``dq`` are ignored: those joints are not actuated.
        """
        g = self.geometry
        dq = np.asarray(dq, dtype=float)
        if dq.shape != (self._n,):
            return self._refuse(BAD_COMMAND, f"Δq must be {self._n} finite numbers")
        # The active part, scaled down uniformly to the velocity limits, clipped to the joint limits;
        # θ4, θ5 (clipped too, harmlessly) are replaced by the passive solution. NaN: no step.
        q_new = np.empty(self._n)
        ratio = _advance(self._q, dq, self._active, self._step_limit, g.q_min, g.q_max, q_new)
        if not math.isfinite(ratio):
            return self._refuse(BAD_COMMAND, f"Δq must be {self._n} finite numbers")
        scaled = ratio > 1.0
        port = self.port_model
        wall = self._pushed_wall(q_new) if port.moves else None
        pivot = port.pivot_of(wall) if wall is not None else port.pivot  # type: ignore[union-attr]
        i4, i5 = self._i4, self._i5
        solution = self.solve_passive(q_new, reference=(self._q[i4], self._q[i5]), pivot=pivot)
        if solution.status != PLANT_OK:
            return self._refuse(solution.status, solution.detail)
        q_new[i4], q_new[i5] = solution.theta4, solution.theta5
        applied = q_new - self._q
        self._q = q_new
        self._lambda_true = solution.lambda_true
        if wall is not None:
            port.wall = wall  # type: ignore[union-attr]
        return PlantStep(
            PLANT_OK,
            q_new.copy(),
            applied,
            scaled,
            solution.port_distance,
            self._lambda_true,
            "",
            port.pivot,
            port.force,
            port.options.model,
        )

    def _pushed_wall(self, q_new: NDArray[np.float64]) -> WallState:
        """The compliant wall after the arm has carried the instrument, wrist locked by its friction.

        The instrument's point at the pivot (λ down the axis) moves with the active joints; the wall
        follows it sideways within its play (:meth:`hisar.port.CompliantPort.pushed_to`).
        """
        locked = q_new.copy()
        i4, i5 = self._i4, self._i5
        locked[i4], locked[i5] = self._q[i4], self._q[i5]
        pose = self.robot.pose(locked, "r")
        assert isinstance(self.port_model, CompliantPort)
        return self.port_model.pushed_to(pose[:3, 3] - self._lambda_true * pose[:3, 2], pose[:3, 2])

    def _refuse(self, status: str, detail: str) -> PlantStep:
        port = self.port_model
        return PlantStep(
            status,
            self.q,
            np.zeros(self._n),
            False,
            self.port_distance(),
            self._lambda_true,
            detail,
            port.pivot,
            port.force,
            port.options.model,
        )

    def port_distance(self, q: ArrayLike | None = None) -> float:
        """Distance (m) from the true pivot to the instrument axis at q (default: the current state)."""
        # The pivot in {r}: its distance from the instrument axis (z of {r}) is that from the z axis.
        x, y, _ = self.robot.in_frame(self._q if q is None else q, "r", self.port_model.pivot)
        return math.hypot(x, y)


# -- kernels (hisar.jit) ----------------------------------------------------------------------------

_OK, _OUT_OF_PORT, _LIMIT = 0, 1, 2  # _passive_angles' codes; the others index _NO_SOLUTION
_NO_SOLUTION = {
    3: "the port is closer to the wrist than the axis",
    4: "the port would be above the instrument clamp",
    5: "no wrist angle reaches the port across the x axis",
}


@kernel
def _advance(
    q: NDArray[np.float64],
    dq: NDArray[np.float64],
    active: NDArray[np.float64],
    step_limit: NDArray[np.float64],
    q_min: NDArray[np.float64],
    q_max: NDArray[np.float64],
    out: NDArray[np.float64],
) -> float:
    """out = clip(q + active ⊙ dq / max(1, ratio), q_min, q_max); returns ratio = max |step| / limit
    (NaN if dq is not finite: nothing written)."""
    ratio = 0.0
    for i in range(len(q)):
        x = dq[i] * active[i]
        if not math.isfinite(dq[i]):
            return math.nan
        ratio = max(ratio, abs(x / step_limit[i]))
    for i in range(len(q)):
        step = dq[i] * active[i]
        if ratio > 1.0:
            step /= ratio
        out[i] = min(max(q[i] + step, q_min[i]), q_max[i])
    return ratio


@kernel
def _wrap(angle: float, reference: float) -> float:
    return reference + (angle - reference + math.pi) % (2 * math.pi) - math.pi


@kernel
def _comply(
    q: NDArray[np.float64],
    linkage: NDArray[np.int64],
    constants: NDArray[np.float64],
    pivot: NDArray[np.float64],
    reference4: float,
    reference5: float,
) -> tuple[int, float, float, float, float]:
    """(code, θ4, θ5, t, distance): the passive angles nearest the reference that put the instrument
    axis through the pivot, and the pivot's distance from the axis they give (see Plant.solve_passive).

    The pivot in the wrist frame, p_w = (R(z,θ1) R(x,θ2) [R(z,θu)] T(z,-a) R(x,θ3) T(z,-b) T(y,c))⁻¹ p
    (Eq. 5 up to the wrist). There the axis, at θ4 = θ5 = 0, is the line o0 + t u0. Rotations keep
    lengths, so the port's point on the axis is where ‖o0 + t u0‖ = ‖p_w‖ (with t = -λ < 0: the port
    is below {r}); then Ry(θ5) fixes the x component and Rx(θ4) the rest.
    """
    a, b, c = constants[0], constants[1], constants[2]
    ox, oy, oz, ux, uy, uz = constants[3], constants[4], constants[5], constants[6], constants[7], constants[8]
    scope_length, lo4, hi4, lo5, hi5 = constants[9], constants[10], constants[11], constants[12], constants[13]
    # p_w: the inverse of the linkage's product, applied to the pivot factor by factor.
    t1, t2, t3 = q[linkage[0]], q[linkage[1]], q[linkage[3]]
    c1, s1 = math.cos(t1), math.sin(t1)
    x, y, z = c1 * pivot[0] + s1 * pivot[1], -s1 * pivot[0] + c1 * pivot[1], pivot[2]  # R(z,-θ1)
    c2, s2 = math.cos(t2), math.sin(t2)
    y, z = c2 * y + s2 * z, -s2 * y + c2 * z  # R(x,-θ2)
    if linkage[2] >= 0:
        cu, su = math.cos(q[linkage[2]]), math.sin(q[linkage[2]])
        x, y = cu * x + su * y, -su * x + cu * y  # R(z,-θu)
    z += a  # T(z,a)
    c3, s3 = math.cos(t3), math.sin(t3)
    y, z = c3 * y + s3 * z, -s3 * y + c3 * z  # R(x,-θ3)
    px, py, pz = x, y - c, z + b  # T(z,b), T(y,-c)
    rho2 = px * px + py * py + pz * pz
    ou = ox * ux + oy * uy + oz * uz  # o0 · u0
    disc = ou * ou - (ox * ox + oy * oy + oz * oz) + rho2
    if disc < 0:
        return 3, math.nan, math.nan, math.nan, math.nan
    t = -ou - math.sqrt(disc)
    if t > 0:
        return 4, math.nan, math.nan, math.nan, math.nan
    vx, vy, vz = ox + t * ux, oy + t * uy, oz + t * uz  # o0 + t u0
    r = math.hypot(vx, vz)
    if r < 1e-12 or abs(px) > r:
        return 5, math.nan, math.nan, math.nan, math.nan
    phi = math.atan2(vz, vx)
    spread = math.acos(min(max(px / r, -1.0), 1.0))
    best, theta4, theta5 = math.inf, math.nan, math.nan
    for candidate in (phi + spread, phi - spread):
        c5, s5 = math.cos(candidate), math.sin(candidate)
        w_y, w_z = vy, -vx * s5 + vz * c5
        t4 = _wrap(math.atan2(pz, py) - math.atan2(w_z, w_y), reference4)
        t5 = _wrap(candidate, reference5)
        distance = abs(t4 - reference4) + abs(t5 - reference5)
        if distance < best:  # (min over (distance, θ4, θ5): the first of equals, then the smaller angles)
            best, theta4, theta5 = distance, t4, t5
        elif distance == best and (t4 < theta4 or (t4 == theta4 and t5 < theta5)):
            theta4, theta5 = t4, t5
    # The axis these angles give, R(x,θ4) R(y,θ5) (o0 + s u0), and the pivot's distance from it.
    c4, s4, c5, s5 = math.cos(theta4), math.sin(theta4), math.cos(theta5), math.sin(theta5)
    ax, ay, az = c5 * ox + s5 * oz, oy, -s5 * ox + c5 * oz
    origin = (ax, c4 * ay - s4 * az, s4 * ay + c4 * az)
    ax, ay, az = c5 * ux + s5 * uz, uy, -s5 * ux + c5 * uz
    dx, dy, dz = ax, c4 * ay - s4 * az, s4 * ay + c4 * az
    wx, wy, wz = px - origin[0], py - origin[1], pz - origin[2]
    along = wx * dx + wy * dy + wz * dz
    ex, ey, ez = wx - along * dx, wy - along * dy, wz - along * dz
    port_distance = math.sqrt(ex * ex + ey * ey + ez * ez)
    if -t > scope_length:
        return _OUT_OF_PORT, theta4, theta5, t, port_distance
    if not (lo4 <= theta4 <= hi4 and lo5 <= theta5 <= hi5):
        return _LIMIT, theta4, theta5, t, port_distance
    return _OK, theta4, theta5, t, port_distance
