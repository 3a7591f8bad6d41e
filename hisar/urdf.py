"""The robot description: a URDF generated from :class:`Geometry`, one file for pinocchio and viser.

The kinematic joints reproduce Eq. (5) one factor group per joint; the visuals are primitives
(cylinders and boxes) so the file needs no mesh files. ``assets/hisar.urdf`` is this module's
output for the default geometry (``python -m hisar.urdf assets/hisar.urdf`` rewrites it; a test keeps
the two equal), ``assets/hisar8.urdf`` the 8-axis arm's (``python -m hisar.urdf assets/hisar8.urdf
hisar8``): the same links, with the upper arm split at its roll bearing (hisar.arm).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
from numpy.typing import ArrayLike

from hisar.geometry import Geometry
from hisar.transforms import Mat, rot, trans

# Link names; the pinocchio frames the library reads are these links.
LINKS = ("base", "torso_link", "upper_arm", "forearm", "wrist_gimbal", "holder", "scope", "camera")
FRAME_LINKS = {"wrist": "wrist", "r": "scope", "c": "camera", "g": "gaze"}
JOINT_AXES = {
    "torso": "0 0 1",
    "shoulder": "1 0 0",
    "upper_arm_roll": "0 0 1",  # along the upper arm (hisar8)
    "elbow": "1 0 0",
    "wrist_x": "1 0 0",
    "wrist_y": "0 1 0",
    "instrument_roll": "0 0 1",
    "camera_rotation": "0 0 1",
}

COLORS = {
    "frame": "0.55 0.58 0.62 1",
    "link": "0.93 0.94 0.96 1",
    "joint": "0.25 0.45 0.75 1",
    "passive": "0.95 0.62 0.18 1",
    "scope": "0.78 0.80 0.84 1",
    "eyepiece": "0.15 0.15 0.17 1",
}


def _num(x: float) -> str:
    return repr(float(x)) if abs(x) > 1e-15 else "0"


def _vec(v: ArrayLike) -> str:
    return " ".join(_num(x) for x in np.asarray(v, dtype=float))


def _rpy(R: Mat) -> np.ndarray:
    """URDF roll-pitch-yaw (R = Rz(yaw) Ry(pitch) Rx(roll))."""
    pitch = np.arctan2(-R[2, 0], np.hypot(R[0, 0], R[1, 0]))
    if abs(np.cos(pitch)) < 1e-12:  # gimbal lock: put everything in roll
        return np.array([np.arctan2(-R[1, 2], R[1, 1]), pitch, 0.0])
    return np.array([np.arctan2(R[2, 1], R[2, 2]), pitch, np.arctan2(R[1, 0], R[0, 0])])


def _origin(T: Mat) -> str:
    return f'<origin xyz="{_vec(T[:3, 3])}" rpy="{_vec(_rpy(T[:3, :3]))}"/>'


def _material(color: str) -> str:
    return f'<material name="{color}"/>'


def _cylinder(p0: ArrayLike, p1: ArrayLike, radius: float, color: str) -> str:
    p0, p1 = np.asarray(p0, dtype=float), np.asarray(p1, dtype=float)
    axis = p1 - p0
    length = float(np.linalg.norm(axis))
    z = axis / length
    # Any rotation taking +z to the axis will do for a cylinder.
    x = np.cross([0.0, 1.0, 0.0] if abs(z[1]) < 0.9 else [1.0, 0.0, 0.0], z)
    x /= np.linalg.norm(x)
    R = np.column_stack([x, np.cross(z, x), z])
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, (p0 + p1) / 2
    return (
        f"<visual>{_origin(T)}<geometry>"
        f'<cylinder radius="{_num(radius)}" length="{_num(length)}"/></geometry>{_material(color)}</visual>'
    )


def _box(center: ArrayLike, size: ArrayLike, color: str, R: Mat | None = None) -> str:
    T = np.eye(4)
    T[:3, 3] = center
    if R is not None:
        T[:3, :3] = R
    return f'<visual>{_origin(T)}<geometry><box size="{_vec(size)}"/></geometry>{_material(color)}</visual>'


def _link(name: str, *visuals: str) -> str:
    return f'  <link name="{name}">{"".join(visuals)}</link>'


def _joint(name: str, parent: str, child: str, T: Mat, moving: bool, g: Geometry) -> str:
    if not moving:
        return (
            f'  <joint name="{name}" type="fixed"><parent link="{parent}"/><child link="{child}"/>{_origin(T)}</joint>'
        )
    index = g.joint_names.index(name)
    return (
        f'  <joint name="{name}" type="revolute"><parent link="{parent}"/><child link="{child}"/>'
        f'{_origin(T)}<axis xyz="{JOINT_AXES[name]}"/>'
        f'<limit lower="{_num(g.q_min[index])}" upper="{_num(g.q_max[index])}" '
        f'effort="10" velocity="{_num(g.v_max[index])}"/></joint>'
    )


def build_urdf(g: Geometry | None = None) -> str:
    """URDF text for HISAR with this geometry (and its arm); joint order and frames as DESIGN.md defines."""
    g = g or Geometry()
    redundant = g.arm_spec.redundant
    L = g.scope_length
    holder_T = trans("y", g.d) @ trans("z", -g.e) @ rot("x", -g.alpha_prime) @ trans("y", g.f)
    clamp = (trans("y", g.d) @ trans("z", -g.e))[:3, 3]
    links = [
        _link(
            "base",
            _box([0, 0, 0.03], [0.30, 0.30, 0.04], "frame"),
            _cylinder([0, 0, 0.05], [0, 0, -0.02], 0.07, "frame"),
        ),
        _link("torso_link", _cylinder([0, 0, -0.02], [0, 0, -0.10], 0.06, "joint")),
        _link(
            "upper_arm",
            _cylinder([-0.06, 0, 0], [0.06, 0, 0], 0.05, "joint"),
            _cylinder([0, 0, 0], [0, 0, -g.a / 2 if redundant else -g.a], 0.035, "link"),
        ),
        *(
            # The distal half of the upper arm, behind the roll bearing halfway to the elbow.
            [
                _link(
                    "upper_arm_distal",
                    _cylinder([0, 0, 0.02], [0, 0, -0.02], 0.045, "joint"),
                    _cylinder([0, 0, 0], [0, 0, -g.a / 2], 0.035, "link"),
                )
            ]
            if redundant
            else []
        ),
        _link(
            "forearm",
            _cylinder([-0.05, 0, 0], [0.05, 0, 0], 0.045, "joint"),
            _cylinder([0, 0, 0], [0, 0, -g.b], 0.03, "link"),
            _cylinder([0, -0.02, -g.b], [0, g.c, -g.b], 0.03, "link"),
        ),
        _link("wrist"),
        _link("wrist_gimbal", _cylinder([-0.035, 0, 0], [0.035, 0, 0], 0.022, "passive")),
        _link(
            "holder",
            _cylinder([0, -0.03, 0], [0, 0.03, 0], 0.02, "passive"),
            _cylinder([0, 0, 0], clamp, 0.015, "link"),
            _cylinder(clamp, holder_T[:3, 3], 0.012, "link"),
        ),
        _link(
            "scope",
            _box([0, 0, 0], [0.035, 0.035, 0.04], "joint"),
            _cylinder([0, 0, 0.10], [0, 0, -L], g.scope_radius, "scope"),
            _cylinder([0, 0, 0.10], [0, 0, 0.16], 0.016, "eyepiece"),
            _cylinder([0, 0, 0.06], [0.035, 0, 0.06], 0.004, "scope"),
        ),
        _link("camera"),
        _link("gaze"),
    ]
    T_wrist = trans("z", -g.b) @ trans("y", g.c)
    if redundant:  # R(x,θ2) R(z,θu) T(z,-a) = R(x,θ2) T(z,-a/2) R(z,θu) T(z,-a/2)
        upper_arm = [
            _joint("upper_arm_roll", "upper_arm", "upper_arm_distal", trans("z", -g.a / 2), True, g),
            _joint("elbow", "upper_arm_distal", "forearm", trans("z", -g.a / 2), True, g),
        ]
    else:
        upper_arm = [_joint("elbow", "upper_arm", "forearm", trans("z", -g.a), True, g)]
    joints = [
        _joint("torso", "base", "torso_link", np.eye(4), True, g),
        _joint("shoulder", "torso_link", "upper_arm", np.eye(4), True, g),
        *upper_arm,
        _joint("wrist_center", "forearm", "wrist", T_wrist, False, g),
        _joint("wrist_x", "forearm", "wrist_gimbal", T_wrist, True, g),
        _joint("wrist_y", "wrist_gimbal", "holder", np.eye(4), True, g),
        _joint("instrument_roll", "holder", "scope", holder_T, True, g),
        _joint("camera_rotation", "scope", "camera", g.r_T_c, True, g),
        _joint("gaze_point", "camera", "gaze", g.c_T_g, False, g),
    ]
    materials = [f'  <material name="{k}"><color rgba="{v}"/></material>' for k, v in COLORS.items()]
    body = "\n".join(materials + links + joints)
    if not redundant:
        return (
            '<?xml version="1.0"?>\n'
            "<!-- Generated by hisar.urdf from the default hisar.Geometry; do not edit by hand. -->\n"
            f'<robot name="hisar">\n{body}\n</robot>\n'
        )
    return (
        '<?xml version="1.0"?>\n'
        f"<!-- Generated by hisar.urdf from hisar.Geometry.for_arm({g.arm!r}); do not edit by hand. -->\n"
        f'<robot name="{g.arm}">\n{body}\n</robot>\n'
    )


def main(argv: list[str] | None = None) -> None:
    """``python -m hisar.urdf [OUT.urdf [ARM]]``: the default geometry's URDF for an arm (default hisar7)."""
    import argparse

    from hisar.arm import ARMS

    parser = argparse.ArgumentParser(prog="python -m hisar.urdf", description=main.__doc__)
    parser.add_argument("out", nargs="?", help="the file to write (default: standard output)")
    parser.add_argument("arm", nargs="?", choices=tuple(ARMS), help="the arm (default hisar7)")
    args = parser.parse_args(argv)
    text = build_urdf(Geometry.for_arm(args.arm) if args.arm else None)
    if args.out:
        Path(args.out).write_text(text)
    else:
        sys.stdout.write(text)


if __name__ == "__main__":
    main()
