"""The clearance's per-cycle arithmetic as kernels (hisar.jit): the odometer, the damper, the nearest tissue.

Every obstacle's memory of its last exact query is one row of a table (columns below), so that a
cycle hands the kernels a handful of arrays instead of looping over Python objects: written as
objects, this arithmetic was 8-13 µs a cycle away from tissue and ~20 µs near it, a sixth of the
compiled cycle. hisar.control.clearance says what the numbers mean.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from hisar.jit import kernel

# The memory table's columns, one row per obstacle: d0 (m; inf: never asked), the odometer at the query
# (−inf: never), the motion allowed after it (m); three each: the unit normal (obstacle to scope, {b}),
# the obstacle's witness ({b}), the scope's ({r}); ‖the scope's witness‖, d_s, three flags (1.0 or
# 0.0), d_min.
DISTANCE, ODOMETER, BUDGET = 0, 1, 2
NORMAL, ON_OBSTACLE, POINT = 3, 6, 9
REACH, STOP, NEAR, TISSUE, AT_LENS, CLEARANCE = 12, 13, 14, 15, 16, 17
COLUMNS = 18
# The scope's state: its ends (top at the fulcrum, then the lens) at the last state seen, the odometer,
# the last cycle's step, whether the ends are set, and the odometer reading at which the next query is due.
ENDS, TRAVELLED, STEP, SET, DUE = 0, 6, 7, 8, 9
STATE = 10


@kernel
def scope_ends(
    pose: NDArray[np.float64], lambda_hat: float, lens_in_r: NDArray[np.float64], out: NDArray[np.float64]
) -> None:
    """The fulcrum at λ̂ ({f} = {r} T(z, −λ̂), Eq. 7) and the lens, in {b}: out[0:3], out[3:6]."""
    for a in range(3):
        out[a] = pose[a, 3] - lambda_hat * pose[a, 2]
        out[3 + a] = pose[a, 3] + pose[a, 0] * lens_in_r[0] + pose[a, 1] * lens_in_r[1] + pose[a, 2] * lens_in_r[2]


@kernel
def advance(
    pose: NDArray[np.float64],
    lambda_hat: float,
    lens_in_r: NDArray[np.float64],
    state: NDArray[np.float64],
    table: NDArray[np.float64],
    floor: float,
    due: NDArray[np.float64],
) -> int:
    """Move the odometer to this state; mark (due[k] = 1) the obstacles to ask again now, and count them.

    Each cycle adds the larger of the two ends' displacements, which bounds every point of the
    segment's. An obstacle is due when the motion since its query, plus a lookahead of twice the last
    cycle's and ``floor``, could exceed its budget (and it moved at all since).
    """
    top = tip = 0.0
    for a in range(3):
        t = pose[a, 3] - lambda_hat * pose[a, 2]
        e = pose[a, 3] + pose[a, 0] * lens_in_r[0] + pose[a, 1] * lens_in_r[1] + pose[a, 2] * lens_in_r[2]
        top += (t - state[a]) ** 2
        tip += (e - state[3 + a]) ** 2
        state[a], state[3 + a] = t, e
    if state[SET] > 0:
        step = math.sqrt(max(top, tip))
        state[TRAVELLED] += step
        state[STEP] = step
    state[SET] = 1.0
    odometer, lookahead = state[TRAVELLED], 2.0 * state[STEP] + floor
    count = 0
    if odometer + lookahead > state[DUE]:
        for k in range(table.shape[0]):
            moved = odometer - table[k, ODOMETER]
            due[k] = 1.0 if moved > 0 and moved + lookahead > table[k, BUDGET] else 0.0
            count += due[k] > 0
    return count


@kernel
def settle(table: NDArray[np.float64], state: NDArray[np.float64]) -> None:
    """The odometer reading at which the next obstacle falls due (after queries)."""
    due = math.inf
    for k in range(table.shape[0]):
        due = min(due, table[k, ODOMETER] + table[k, BUDGET])
    state[DUE] = due


@kernel
def plane_distance(pose: NDArray[np.float64], table: NDArray[np.float64], k: int) -> float:
    """nᵀ (x − o0): obstacle k's scope witness, where {r} now puts it, from its witness plane (0: touching)."""
    if not table[k, DISTANCE] > 0:
        return 0.0
    d = 0.0
    for a in range(3):
        x = (
            pose[a, 3]
            + pose[a, 0] * table[k, POINT]
            + pose[a, 1] * table[k, POINT + 1]
            + pose[a, 2] * table[k, POINT + 2]
        )
        d += table[k, NORMAL + a] * (x - table[k, ON_OBSTACLE + a])
    return d


@kernel
def nearest_tissue(pose: NDArray[np.float64], table: NDArray[np.float64], out: NDArray[np.float64]) -> None:
    """out[3]: the least witness-plane distance over the tissue asked at least once; out[4]: its row (−1: none)."""
    out[3], out[4] = math.inf, -1.0
    for k in range(table.shape[0]):
        if table[k, TISSUE] > 0 and table[k, DISTANCE] < math.inf:
            d = plane_distance(pose, table, k)
            if d < out[3]:
                out[3], out[4] = d, k


@kernel
def damp(
    pose: NDArray[np.float64],
    J: NDArray[np.float64],
    dq: NDArray[np.float64],
    table: NDArray[np.float64],
    odometer: float,
    gain: float,
    out: NDArray[np.float64],
) -> None:
    """The largest σ ∈ [0, 1] by which Δq keeps every near obstacle's approach within its damper:
    out[0] = σ, out[1] = the row that sets it (−1: none), out[2] = its distance; and the nearest tissue.

    The approach of the witness p (in {r}) is −m · (v + ω × p), (v, ω) = ʳJ Δq, m = ᵇR_rᵀ n; allowed
    is gain · (d − d_s) with gain = ξ dt / (d_i − d_s). A witness that cannot move faster than what is
    allowed at the distance's lower bound (‖v‖ + ‖ω‖ ‖p‖ against d0 − the motion since) is skipped.
    """
    v0 = v1 = v2 = w0 = w1 = w2 = 0.0
    for j in range(dq.shape[0]):
        v0 += J[0, j] * dq[j]
        v1 += J[1, j] * dq[j]
        v2 += J[2, j] * dq[j]
        w0 += J[3, j] * dq[j]
        w1 += J[4, j] * dq[j]
        w2 += J[5, j] * dq[j]
    speed, spin = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2), math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    out[0], out[1], out[2] = 1.0, -1.0, 0.0
    for k in range(table.shape[0]):
        if table[k, NEAR] == 0 or not table[k, DISTANCE] > 0:
            continue
        stop = table[k, STOP]
        if speed + spin * table[k, REACH] <= gain * (table[k, DISTANCE] - (odometer - table[k, ODOMETER]) - stop):
            continue
        nx, ny, nz = table[k, NORMAL], table[k, NORMAL + 1], table[k, NORMAL + 2]
        m0 = pose[0, 0] * nx + pose[1, 0] * ny + pose[2, 0] * nz
        m1 = pose[0, 1] * nx + pose[1, 1] * ny + pose[2, 1] * nz
        m2 = pose[0, 2] * nx + pose[1, 2] * ny + pose[2, 2] * nz
        px, py, pz = table[k, POINT], table[k, POINT + 1], table[k, POINT + 2]
        approach = -(m0 * (v0 + w1 * pz - w2 * py) + m1 * (v1 + w2 * px - w0 * pz) + m2 * (v2 + w0 * py - w1 * px))
        if approach <= 0:
            continue  # moving away, or along
        d = plane_distance(pose, table, k)
        allowed = max(0.0, gain * (d - stop))
        if allowed < out[0] * approach:
            out[0], out[1], out[2] = allowed / approach, k, d
    nearest_tissue(pose, table, out)
