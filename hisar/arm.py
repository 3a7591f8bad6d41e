"""Which arm: the paper's 7-axis HISAR, or the 8-axis variant that Section 5 proposes.

Section 5 finds "the only significant kinematic deficiency of HISAR": the extra-corporeal linkage
(θ1, θ2, θ3) "exhibits a kinematic singularity when the wrist lies along (or close to) the axis of
the 'torso' joint", Eq. (9), where "wrist motions in the directions perpendicular to the plane of
the linkage are not possible", and proposes "a modification of the 'upper' arm of the linkage to
include a torsional degree of freedom along the axis of the link, yielding a redundant 4 DOF
extra-corporeal positioning mechanism, which could then be controlled so as to avoid singular
configurations".

The 8-axis arm is that modification: an upper-arm roll θu about the upper arm's own axis (z of the
frame after R(x, θ2), which the upper arm runs along to the elbow), so Eq. (5) becomes

    ᵇT_e = R(z,θ1) R(x,θ2) R(z,θu) T(z,-a) R(x,θ3) T(z,-b) T(y,c) R(x,θ4) R(y,θ5) ... R(z,θ7).

θu swings the forearm out of the linkage's plane about the shoulder-elbow line, exactly the
direction the 3-axis linkage loses on the torso axis; and because a roll about the upper arm turns
the forearm (and with it the passive gimbal) while the elbow stays put, it also lets the wrist be
placed around the instrument axis for one instrument pose: the redundancy the controller uses to
take the wrist around the torso axis instead of across it. (R(z,θu) commutes with T(z,-a), so where
along the upper arm the roll bearing sits does not change the kinematics; the URDF puts it halfway.)

An arm is plain data (its name crosses process boundaries and is written in session headers); the
joint vector is in the kinematic chain's order, which is pinocchio's.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class Arm:
    """An arm's joints: names and symbols in chain order, which are passive, and the upper-arm roll."""

    name: str
    joint_names: tuple[str, ...]
    symbols: tuple[str, ...]  # the paper's θ_i, for labels
    passive_joints: tuple[int, int]  # θ4, θ5: the passive wrist (x, then y)
    upper_arm_roll: int | None = None  # index of θu, None on the 7-axis arm

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def active_joints(self) -> tuple[int, ...]:
        return tuple(i for i in range(self.n_joints) if i not in self.passive_joints)

    @property
    def redundant(self) -> bool:
        """Has the 4-DOF positioning linkage of Section 5."""
        return self.upper_arm_roll is not None

    def index(self, joint_name: str) -> int:
        return self.joint_names.index(joint_name)

    def passive_mask(self) -> NDArray[np.float64]:
        """1.0 on θ4, θ5 and 0.0 elsewhere, read-only."""
        mask = np.isin(np.arange(self.n_joints), self.passive_joints).astype(float)
        mask.setflags(write=False)
        return mask


HISAR7 = Arm(
    name="hisar7",
    joint_names=(
        "torso",  # θ1, about z
        "shoulder",  # θ2, about x
        "elbow",  # θ3, about x
        "wrist_x",  # θ4, passive
        "wrist_y",  # θ5, passive
        "instrument_roll",  # θ6, the scope about its shaft
        "camera_rotation",  # θ7, the camera head on the eyepiece
    ),
    symbols=("θ1", "θ2", "θ3", "θ4", "θ5", "θ6", "θ7"),
    passive_joints=(3, 4),
)
HISAR8 = Arm(
    name="hisar8",
    joint_names=(
        "torso",
        "shoulder",
        "upper_arm_roll",  # θu, about the upper arm's axis (Section 5)
        "elbow",
        "wrist_x",
        "wrist_y",
        "instrument_roll",
        "camera_rotation",
    ),
    symbols=("θ1", "θ2", "θu", "θ3", "θ4", "θ5", "θ6", "θ7"),
    passive_joints=(4, 5),
    upper_arm_roll=2,
)
ARMS: dict[str, Arm] = {arm.name: arm for arm in (HISAR7, HISAR8)}
DEFAULT_ARM = HISAR7.name


def arm_spec(name: str) -> Arm:
    try:
        return ARMS[name]
    except KeyError:
        raise ValueError(f"unknown arm {name!r}; known: {', '.join(ARMS)}") from None
