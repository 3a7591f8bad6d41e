"""A device's deflection as a jog direction: a gamepad's stick as the mode's jog keys in proportion,
a 3D mouse's six axes as a twist of the gaze frame, each mode taking its own DOF of them.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from hisar.modes import ModeSpec, gaze_in_camera

DEAD_ZONE = 0.10  # |axis| below this is zero: a stick's rest drift, a 3D mouse's cross-talk

# The gamepad's stick, as (right, up) in [-1, 1]^2, for the jog directions a mode names (ModeSpec.jog).
STICK_DIRECTIONS: dict[str, tuple[float, float]] = {
    "right": (1.0, 0.0),
    "left": (-1.0, 0.0),
    "up": (0.0, 1.0),
    "down": (0.0, -1.0),
    "in": (0.0, 1.0),  # push forward: in
    "out": (0.0, -1.0),
}
# A 3D mouse's evdev axes (3Dconnexion's: x right, y towards the user, z down; rotations about them)
# into the gaze frame's (x right, y up, z towards the viewer): a proper rotation, for both halves.
DEVICE_TO_GAZE = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])
_G_TO_C = gaze_in_camera(1.0)[:3, :3]  # the rotation of {g} in {c}


def stick_command(spec: ModeSpec, right: float, up: float) -> NDArray[np.float64]:
    """The jog direction a stick deflection asks of ``spec``'s DOF, as its jog keys in proportion."""
    stick = np.array([right, up])
    out = np.zeros(len(spec.dofs))
    named = [
        (np.asarray(v, dtype=float), np.array(STICK_DIRECTIONS[n]))
        for n, v in spec.jog.items()
        if n in STICK_DIRECTIONS
    ]
    if not named:  # a mode with other direction names: the stick's axes in the order of its DOF
        out[: min(2, len(out))] = stick[: len(out)]
        return out
    for direction, physical in named:
        out += direction * max(0.0, float(physical @ stick))
    return out


def six_axis_command(spec: ModeSpec, twist_g: NDArray[np.float64]) -> NDArray[np.float64]:
    """The mode's part of a 3D mouse's (vx, vy, vz, ωx, ωy, ωz), given in the gaze frame's axes."""
    twist = np.asarray(twist_g, dtype=float)
    if spec.frame == "c":
        twist = np.concatenate([_G_TO_C @ twist[:3], _G_TO_C @ twist[3:]])
    return twist[list(spec.dofs)]


def with_dead_zone(direction: NDArray[np.float64]) -> NDArray[np.float64] | None:
    """Entries inside the dead zone are zero; None if all are. Above it the value is kept as it is,
    so that the speed is proportional to the deflection (the step at the edge is 10 % of the speed)."""
    out = np.where(np.abs(direction) < DEAD_ZONE, 0.0, np.clip(direction, -1.0, 1.0))
    if not np.any(out):
        return None
    length = float(np.linalg.norm(out))
    return out / length if length > 1.0 else out  # a square stick's corner is full speed, not 141 %
