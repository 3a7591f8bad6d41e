"""Elementary homogeneous transforms, the vocabulary of Eq. (5), and small SE(3) helpers.

All functions return new 4x4 (or 3x3) float arrays; angles in rad, lengths in m.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hisar.jit import kernel

Mat = NDArray[np.float64]


def rot(axis: str, angle: float) -> Mat:
    """R(axis, angle): a pure rotation about the x, y or z axis, as a 4x4 transform."""
    c, s = np.cos(angle), np.sin(angle)
    T = np.eye(4)
    if axis == "x":
        T[1:3, 1:3] = [[c, -s], [s, c]]
    elif axis == "y":
        T[0, 0], T[0, 2], T[2, 0], T[2, 2] = c, s, -s, c
    elif axis == "z":
        T[0:2, 0:2] = [[c, -s], [s, c]]
    else:
        raise ValueError(f"axis must be 'x', 'y' or 'z', not {axis!r}")
    return T


def trans(axis: str, distance: float) -> Mat:
    """T(axis, distance): a pure translation along the x, y or z axis, as a 4x4 transform."""
    T = np.eye(4)
    T["xyz".index(axis), 3] = distance
    return T


def make_pose(rotation: ArrayLike, position: ArrayLike) -> Mat:
    T = np.eye(4)
    T[:3, :3] = rotation
    T[:3, 3] = position
    return T


def pose_along(axis: NDArray[np.float64], origin: NDArray[np.float64]) -> Mat:
    """A pose at ``origin`` whose z axis is ``axis`` (any roll): a cylinder drawn along an axis."""
    z = axis / np.linalg.norm(axis)
    x = np.cross([0.0, 1.0, 0.0] if abs(z[1]) < 0.9 else [1.0, 0.0, 0.0], z)
    x /= np.linalg.norm(x)
    return make_pose(np.column_stack([x, np.cross(z, x), z]), origin)


def inverse(T: Mat) -> Mat:
    R, p = T[:3, :3], T[:3, 3]
    return make_pose(R.T, -R.T @ p)


def skew(v: ArrayLike) -> Mat:
    x, y, z = np.asarray(v, dtype=float)
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def off_axis_distance(v: Sequence[float], axis: Sequence[float]) -> float:
    """|v − (v·u) u|: the length of v's part orthogonal to the unit axis u (3-vectors as floats).

    Scalar math: called every cycle on 3-vectors, where numpy's per-call overhead is most of the cost.
    """
    vx, vy, vz = v
    ux, uy, uz = axis
    along = vx * ux + vy * uy + vz * uz
    return math.hypot(vx - along * ux, vy - along * uy, vz - along * uz)


def rotation_vector(R: Mat) -> NDArray[np.float64]:
    """log(R) as a rotation vector (axis * angle), robust near 0 and pi."""
    return np.array(_rotation_vector(np.asarray(R, dtype=float).tolist()))


def _rotation_vector(R: list[list[float]]) -> list[float]:
    """:func:`rotation_vector` of a 3x3 rotation given as nested lists (scalar math, no arrays)."""
    (r00, r01, r02), (r10, r11, r12), (r20, r21, r22) = R
    cos_angle = min(max((r00 + r11 + r22 - 1.0) / 2.0, -1.0), 1.0)
    angle = math.acos(cos_angle)
    wx, wy, wz = r21 - r12, r02 - r20, r10 - r01
    if angle < 1e-6:
        return [0.5 * wx, 0.5 * wy, 0.5 * wz]
    if math.pi - angle < 1e-6:
        # Near pi the antisymmetric part vanishes; take the axis from the symmetric part.
        B = (np.array(R) + np.eye(3)) / 2.0
        axis = B[int(np.argmax(np.diag(B)))]
        axis = axis / np.linalg.norm(axis)
        return (angle * axis).tolist()
    k = angle / (2.0 * math.sin(angle))
    return [k * wx, k * wy, k * wz]


def rotation_from_vector(w: ArrayLike) -> Mat:
    """exp([w]x): Rodrigues' formula."""
    w = np.asarray(w, dtype=float)
    angle = float(np.linalg.norm(w))
    if angle < 1e-12:
        return np.eye(3) + skew(w)
    K = skew(w / angle)
    return np.eye(3) + np.sin(angle) * K + (1.0 - np.cos(angle)) * (K @ K)


def pose_displacement(T_from: Mat, T_to: Mat) -> NDArray[np.float64]:
    """The 6-vector (dx, dy, dz, rx, ry, rz) of T_to relative to T_from, in T_from's axes.

    Position is the origin's displacement; rotation is log(R_from^T R_to). This is how a
    displacement "expressed in the task frame" is measured throughout (Fig. 4's axes).
    """
    out = np.empty(6)
    pose_displacement_into(np.asarray(T_from, dtype=float), np.asarray(T_to, dtype=float), out)
    return out


@kernel
def pose_displacement_into(T_from: Mat, T_to: Mat, out: NDArray[np.float64]) -> None:
    """:func:`pose_displacement` written into ``out`` (float arrays; the control cycle's once-a-cycle call)."""
    # R_fromᵀ R_to and R_fromᵀ (p_to − p_from), then log of the rotation (as _rotation_vector).
    R = np.empty((3, 3))
    for a in range(3):
        out[a] = (
            T_from[0, a] * (T_to[0, 3] - T_from[0, 3])
            + T_from[1, a] * (T_to[1, 3] - T_from[1, 3])
            + T_from[2, a] * (T_to[2, 3] - T_from[2, 3])
        )
        for b in range(3):
            R[a, b] = T_from[0, a] * T_to[0, b] + T_from[1, a] * T_to[1, b] + T_from[2, a] * T_to[2, b]
    cos_angle = min(max((R[0, 0] + R[1, 1] + R[2, 2] - 1.0) / 2.0, -1.0), 1.0)
    angle = math.acos(cos_angle)
    wx, wy, wz = R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]
    if angle < 1e-6:
        out[3], out[4], out[5] = 0.5 * wx, 0.5 * wy, 0.5 * wz
    elif math.pi - angle < 1e-6:
        # Near pi the antisymmetric part vanishes; take the axis from the symmetric part, (R + I) / 2.
        k = 0
        for i in range(1, 3):
            if R[i, i] > R[k, k]:
                k = i
        bx, by, bz = (R[k, 0] + (k == 0)) / 2.0, (R[k, 1] + (k == 1)) / 2.0, (R[k, 2] + (k == 2)) / 2.0
        norm = math.sqrt(bx * bx + by * by + bz * bz)
        out[3], out[4], out[5] = angle * bx / norm, angle * by / norm, angle * bz / norm
    else:
        k = angle / (2.0 * math.sin(angle))
        out[3], out[4], out[5] = k * wx, k * wy, k * wz


def quat_wxyz(R: Mat) -> NDArray[np.float64]:
    """Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method)."""
    m = R
    t = np.trace(m)
    if t > 0:
        s = 2.0 * np.sqrt(t + 1.0)
        q = [0.25 * s, (m[2, 1] - m[1, 2]) / s, (m[0, 2] - m[2, 0]) / s, (m[1, 0] - m[0, 1]) / s]
    elif m[0, 0] > m[1, 1] and m[0, 0] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2])
        q = [(m[2, 1] - m[1, 2]) / s, 0.25 * s, (m[0, 1] + m[1, 0]) / s, (m[0, 2] + m[2, 0]) / s]
    elif m[1, 1] > m[2, 2]:
        s = 2.0 * np.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2])
        q = [(m[0, 2] - m[2, 0]) / s, (m[0, 1] + m[1, 0]) / s, 0.25 * s, (m[1, 2] + m[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1])
        q = [(m[1, 0] - m[0, 1]) / s, (m[0, 2] + m[2, 0]) / s, (m[1, 2] + m[2, 1]) / s, 0.25 * s]
    q = np.asarray(q)
    return q if q[0] >= 0 else -q


def rotation_from_quat_wxyz(q: ArrayLike) -> Mat:
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
