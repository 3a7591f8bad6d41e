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

Lengths are in metres, angles in radians. The joint vector is q = (θ1, ..., θ7) on the paper's arm;
``Geometry.for_arm("hisar8")`` is the 8-axis variant of Section 5 (hisar.arm), whose vectors carry
the upper-arm roll θu after θ2, in chain order.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from hisar.arm import DEFAULT_ARM, HISAR7, Arm, arm_spec
from hisar.transforms import Mat, rot, trans

# The paper's 7-axis arm (the default); a Geometry's own arm is ``Geometry.arm_spec``.
N_JOINTS = HISAR7.n_joints
JOINT_NAMES: tuple[str, ...] = HISAR7.joint_names
PASSIVE_JOINTS: tuple[int, ...] = HISAR7.passive_joints
ACTIVE_JOINTS: tuple[int, ...] = HISAR7.active_joints
# 1.0 on θ4, θ5 and 0.0 elsewhere, read-only: a joint vector times it keeps only the passive entries.
PASSIVE_MASK = HISAR7.passive_mask()

# The upper-arm roll θu of the 8-axis arm: ±90° lets the forearm swing out of the linkage's plane
# to the horizontal either way; as fast as the other linkage joints. At home it is 0, which is the
# 7-axis arm's pose.
UPPER_ARM_ROLL_LIMIT = float(np.deg2rad(90.0))  # rad
UPPER_ARM_ROLL_SPEED = 0.5  # rad/s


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
    arm: str = DEFAULT_ARM  # hisar.arm.ARMS: the joint list the vectors above follow

    @classmethod
    def for_arm(cls, arm: str) -> Geometry:
        """The default geometry for an arm: the 8-axis one gets θu's entries inserted after θ2."""
        spec = arm_spec(arm)
        if spec.upper_arm_roll is None:
            return cls(arm=spec.name)
        base, i = cls(), spec.upper_arm_roll
        return cls(
            arm=spec.name,
            q_min=np.insert(base.q_min, i, -UPPER_ARM_ROLL_LIMIT),
            q_max=np.insert(base.q_max, i, UPPER_ARM_ROLL_LIMIT),
            v_max=np.insert(base.v_max, i, UPPER_ARM_ROLL_SPEED),
            q_home=np.insert(base.q_home, i, 0.0),
        )

    # Read every cycle, so computed once (a geometry is immutable; cached_property writes past frozen).
    @functools.cached_property
    def arm_spec(self) -> Arm:
        return arm_spec(self.arm)

    @functools.cached_property
    def redundant(self) -> bool:
        """The 8-axis arm of Section 5 (hisar.arm.Arm.redundant)."""
        return self.arm_spec.redundant

    @property
    def n_joints(self) -> int:
        return self.arm_spec.n_joints

    @property
    def joint_names(self) -> tuple[str, ...]:
        return self.arm_spec.joint_names

    @property
    def passive_joints(self) -> tuple[int, int]:
        return self.arm_spec.passive_joints

    def __post_init__(self) -> None:
        if self.r_T_c is None:
            object.__setattr__(self, "r_T_c", scope_r_T_c(self.scope_length, self.view_angle))
        for name in ("q_min", "q_max", "v_max", "q_home", "port", "r_T_c"):
            value = np.array(getattr(self, name), dtype=float)
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        n = self.n_joints  # (an unknown arm raises here)
        for name in ("q_min", "q_max", "v_max", "q_home"):
            if getattr(self, name).shape != (n,):
                raise ValueError(f"{name} must have {n} entries, one per joint of the {self.arm} arm")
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

    @functools.cached_property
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
