"""HISAR's geometry: the symbols of Eq. (5), the laparoscope, joint limits and the demo set-up.

The paper gives the structure of the arm but not its dimensions, so the defaults below are
chosen to be plausible for a frame-suspended arm above an operating table, and to satisfy what
DESIGN.md asks of the home pose (checked by ``tests/test_geometry.py``):

* the scope passes through the port with its tip 80-120 mm inside the abdomen (here ~100 mm);
* the wrist is at least 100 mm from the torso axis, where the Eq. (9) singularity lies (~446 mm);
* the passive wrist angles stay inside their limits over the demo workspace.

At home the upper arm reaches out 15° below the horizontal and the forearm hangs vertically, so the
wrist can travel some 150 mm further from the shoulder before the arm straightens; the elbow limit
θ3 ≤ -15° keeps the arm from its fully stretched (elbow-singular) pose at θ3 ≈ -8.5°.

Lengths are in metres, angles in radians. The joint vector is q = (θ1, ..., θ7).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from hisar.transforms import Mat, rot, trans

N_JOINTS = 7
JOINT_NAMES: tuple[str, ...] = (
    "torso",  # θ1, about z
    "shoulder",  # θ2, about x
    "elbow",  # θ3, about x
    "wrist_x",  # θ4, passive
    "wrist_y",  # θ5, passive
    "instrument_roll",  # θ6, the scope about its shaft
    "camera_rotation",  # θ7, the camera head on the eyepiece
)
PASSIVE_JOINTS: tuple[int, ...] = (3, 4)
ACTIVE_JOINTS: tuple[int, ...] = (0, 1, 2, 5, 6)
# 1.0 on θ4, θ5 and 0.0 elsewhere, read-only: a joint vector times it keeps only the passive entries.
PASSIVE_MASK = np.isin(np.arange(N_JOINTS), PASSIVE_JOINTS).astype(float)
PASSIVE_MASK.setflags(write=False)


def _deg(*values: float) -> NDArray[np.float64]:
    return np.deg2rad(np.array(values, dtype=float))


def scope_r_T_c(scope_length: float, view_angle: float) -> Mat:
    """The robot-to-camera transform ʳT_c of an angled laparoscope with an ideal calibration.

    The camera sits at the distal tip, ``scope_length`` below {r} along the shaft. Its frame follows
    the OpenCV convention (+z = viewing direction, +y = image down): R(x, π) turns +z into the shaft,
    pointing into the patient, and R(x, view_angle) tilts the view off the shaft in the image's
    vertical plane, as the bevel of a 30° scope does.
    """
    return trans("z", -scope_length) @ rot("x", np.pi) @ rot("x", view_angle)


@dataclass(frozen=True)
class Geometry:
    """Dimensions of Eq. (5) (Fig. 1) plus the scope, limits and the demo's port.

    Symbols follow the paper: ``a`` upper arm, ``b`` and ``c`` the forearm's drop and offset to the
    wrist, ``d, e, f`` the instrument holder's offsets, ``alpha`` the holder's angle (α' = α - 90°).
    """

    a: float = 0.40  # m, shoulder to elbow
    b: float = 0.40  # m, elbow to wrist, along -z
    c: float = 0.06  # m, elbow to wrist, along y
    d: float = 0.0  # m, wrist centre to holder, along y
    e: float = 0.10  # m, wrist centre to holder, along -z (the holder hangs below the gimbal)
    f: float = 0.05  # m, holder to the instrument axis, across it
    alpha: float = float(np.deg2rad(110.0))  # rad; α' = 20°: the scope leans 20° at θ4 = θ5 = 0
    scope_length: float = 0.30  # m, from {r} (the clamp) to the distal lens
    scope_radius: float = 0.005  # m, a 10 mm laparoscope
    view_angle: float = float(np.deg2rad(30.0))  # rad, 30° scope (0.0 for a straight scope)
    angle_of_view: float = float(np.deg2rad(70.0))  # rad, full cone angle of the optics (AOV)
    gaze_distance: float = 0.07  # m, from the lens to the gaze point along the optical axis
    min_insertion: float = 0.03  # m, the lens stays at least this far inside the port
    clamp_clearance: float = 0.05  # m, the clamp ({r}) stays at least this far above the port
    r_T_c: Mat = field(default=None)  # type: ignore[assignment]  # 4x4; None -> ideal calibration
    q_min: NDArray[np.float64] = field(default_factory=lambda: _deg(-170, -20, -150, -60, -60, -170, -170))
    q_max: NDArray[np.float64] = field(default_factory=lambda: _deg(170, 115, -15, 60, 60, 170, 170))
    # rad/s; the passive entries bound the motion the controller may predict for the free wrist.
    v_max: NDArray[np.float64] = field(default_factory=lambda: np.array([0.5, 0.5, 0.5, 1.5, 1.5, 1.0, 1.0]))
    # Home pose of the active joints; the passive θ4, θ5 entries are what the port imposes there.
    q_home: NDArray[np.float64] = field(default_factory=lambda: _deg(0, 75, -75, 0, 0, 0, 0))
    # The demo's trocar (the plant's true port, in {b}); the controller never reads it.
    port: NDArray[np.float64] = field(default_factory=lambda: np.array([0.0, 0.425, -0.81]))

    def __post_init__(self) -> None:
        if self.r_T_c is None:
            object.__setattr__(self, "r_T_c", scope_r_T_c(self.scope_length, self.view_angle))
        for name in ("q_min", "q_max", "v_max", "q_home", "port", "r_T_c"):
            value = np.array(getattr(self, name), dtype=float)
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        if self.q_min.shape != (N_JOINTS,) or self.q_max.shape != (N_JOINTS,):
            raise ValueError("q_min and q_max must have 7 entries")
        if np.any(self.q_min >= self.q_max):
            raise ValueError("every q_min must be below its q_max")
        if np.any(self.v_max <= 0):
            raise ValueError("velocity limits must be positive")
        if not 0 < self.clamp_clearance < self.scope_length - self.min_insertion:
            raise ValueError("clamp_clearance and min_insertion leave no room on the scope")
        if self.r_T_c.shape != (4, 4):
            raise ValueError("r_T_c must be a 4x4 homogeneous transform")

    @property
    def alpha_prime(self) -> float:
        """α' = α - 90° (Eq. 5)."""
        return self.alpha - np.pi / 2

    @property
    def lambda_range(self) -> tuple[float, float]:
        """Allowed λ (Eq. 7), m: the clamp clears the port and the lens stays inside the patient."""
        return self.clamp_clearance, self.scope_length - self.min_insertion

    @property
    def c_T_g(self) -> Mat:
        """Camera to gaze frame: on the optical axis, z colinear with and opposite to the camera's."""
        return trans("z", self.gaze_distance) @ rot("x", np.pi)

    def __hash__(self) -> int:  # arrays are not hashable; geometry is identified by value
        return hash(tuple(np.concatenate([[self.a, self.b, self.c, self.d, self.e, self.f, self.alpha]])))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Geometry):
            return NotImplemented
        return all(
            np.array_equal(np.asarray(getattr(self, k)), np.asarray(getattr(other, k)))
            for k in self.__dataclass_fields__
        )
