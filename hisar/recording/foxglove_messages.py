"""One cycle of the arm as Foxglove messages: link transforms, joint states, poses, the arm's shapes.

Every link of the URDF is a frame of its own, a child of ``base`` (the robot's {b}), at its pose from
pinocchio; ``fulcrum`` is the controller's estimate {f} = {r} T(z, -λ̂) (Eq. 7) and ``port`` the true
port, which the controller never reads. The arm's shapes are the URDF's own visuals (cylinders and
boxes) as one scene entity per link, locked to the link's frame: written once, they move with the
transforms, so a 3D panel shows the arm with no URDF or mesh files.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
from foxglove.messages import (
    Color,
    CubePrimitive,
    CylinderPrimitive,
    FrameTransform,
    FrameTransforms,
    JointState,
    JointStates,
    Point3,
    Point3InFrame,
    Pose,
    PoseInFrame,
    Quaternion,
    SceneEntity,
    SceneUpdate,
    SpherePrimitive,
    Timestamp,
    Vector3,
)
from numpy.typing import NDArray

from hisar.robot import Robot
from hisar.transforms import Mat, make_pose, rotation_from_vector

ROOT_FRAME = "base"  # {b}
FULCRUM_FRAME = "fulcrum"  # the controller's estimate of the port
PORT_FRAME = "port"  # the true port
MARKER_RADIUS = 0.006  # m, the spheres at the port, the fulcrum estimate and the gaze point


def timestamp(ns: int) -> Timestamp:
    return Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000)


def _parts(T: pin.SE3) -> tuple[Vector3, Quaternion]:
    x, y, z, w = pin.Quaternion(T.rotation).coeffs().tolist()  # pinocchio's: ~2x quicker than numpy's here
    px, py, pz = T.translation.tolist()
    return Vector3(x=px, y=py, z=pz), Quaternion(x=x, y=y, z=z, w=w)


def pose_message(T: Mat | pin.SE3) -> Pose:
    position, orientation = _parts(T if isinstance(T, pin.SE3) else pin.SE3(T))
    return Pose(position=position, orientation=orientation)


def pose_in_frame(T: Mat | pin.SE3, ns: int) -> PoseInFrame:
    return PoseInFrame(timestamp=timestamp(ns), frame_id=ROOT_FRAME, pose=pose_message(T))


def point_in_frame(p: NDArray[np.float64], ns: int) -> Point3InFrame:
    x, y, z = p.tolist()
    return Point3InFrame(timestamp=timestamp(ns), frame_id=ROOT_FRAME, point=Point3(x=x, y=y, z=z))


def desired_gaze(gaze_before: Mat, delta_g_x_d: NDArray[np.float64]) -> Mat:
    """The gaze pose a cycle commanded: the pose it started from, displaced by Δx_d in its own frame."""
    R = gaze_before[:3, :3]
    return make_pose(R @ rotation_from_vector(delta_g_x_d[3:]), gaze_before[:3, 3] + R @ delta_g_x_d[:3])


class LinkFrames:
    """Every link's pose in {b} at q, from pinocchio (on data of its own: the loop's robot is untouched)."""

    def __init__(self, robot: Robot) -> None:
        self.model = robot.model
        self.data = self.model.createData()
        self.joint_names = robot.geometry.joint_names
        self.links = tuple(
            (frame.name, i)
            for i, frame in enumerate(self.model.frames)
            if frame.type == pin.FrameType.BODY and frame.name != ROOT_FRAME
        )

    def poses(self, q: NDArray[np.float64]) -> dict[str, pin.SE3]:
        pin.framesForwardKinematics(self.model, self.data, q)
        oMf = self.data.oMf
        return {name: pin.SE3(oMf[i]) for name, i in self.links}  # copies: the data is reused

    def transforms(self, poses: dict[str, pin.SE3], ns: int) -> FrameTransforms:
        stamp = timestamp(ns)
        transforms = []
        for name, T in poses.items():
            translation, rotation = _parts(T)
            transforms.append(
                FrameTransform(
                    timestamp=stamp,
                    parent_frame_id=ROOT_FRAME,
                    child_frame_id=name,
                    translation=translation,
                    rotation=rotation,
                )
            )
        return FrameTransforms(transforms=transforms)

    def joint_states(self, q: NDArray[np.float64], ns: int) -> JointStates:
        names = self.joint_names
        joints = [JointState(name=name, position=angle) for name, angle in zip(names, q.tolist(), strict=True)]
        return JointStates(timestamp=timestamp(ns), joints=joints)


def _color(rgba: str) -> Color:
    r, g, b, a = (float(v) for v in rgba.split())
    return Color(r=r, g=g, b=b, a=a)


def _visual_pose(visual: ET.Element) -> Pose:
    origin = visual.find("origin")
    xyz = [float(v) for v in origin.get("xyz", "0 0 0").split()] if origin is not None else [0.0, 0.0, 0.0]
    roll, pitch, yaw = [float(v) for v in origin.get("rpy", "0 0 0").split()] if origin is not None else [0.0] * 3
    # URDF: R = Rz(yaw) Ry(pitch) Rx(roll)
    R = rotation_from_vector([0, 0, yaw]) @ rotation_from_vector([0, pitch, 0]) @ rotation_from_vector([roll, 0, 0])
    return pose_message(make_pose(R, xyz))


def arm_scene(urdf: str, ns: int) -> SceneUpdate:
    """The URDF's visuals, one entity per link locked to its frame, and the markers of the port,
    the fulcrum estimate and the gaze point."""
    root = ET.fromstring(urdf)
    colors = {m.get("name"): _color(m.find("color").get("rgba")) for m in root.findall("material")}
    stamp = timestamp(ns)
    entities = []
    for link in root.findall("link"):
        cubes, cylinders = [], []
        for visual in link.findall("visual"):
            material = visual.find("material")
            color = colors.get(material.get("name") if material is not None else None, _color("0.8 0.8 0.8 1"))
            pose = _visual_pose(visual)
            shape = visual.find("geometry")[0]
            if shape.tag == "box":
                x, y, z = (float(v) for v in shape.get("size").split())
                cubes.append(CubePrimitive(pose=pose, size=Vector3(x=x, y=y, z=z), color=color))
            elif shape.tag == "cylinder":
                d, h = 2 * float(shape.get("radius")), float(shape.get("length"))
                cylinders.append(
                    CylinderPrimitive(
                        pose=pose, size=Vector3(x=d, y=d, z=h), bottom_scale=1.0, top_scale=1.0, color=color
                    )
                )
        if cubes or cylinders:
            entities.append(
                SceneEntity(
                    timestamp=stamp,
                    frame_id=link.get("name"),
                    id=f"link/{link.get('name')}",
                    frame_locked=True,
                    cubes=cubes,
                    cylinders=cylinders,
                )
            )
    markers = {PORT_FRAME: "0.1 0.8 0.2 1", FULCRUM_FRAME: "0.95 0.3 0.2 1", "gaze": "1 1 1 1"}
    for frame, rgba in markers.items():
        size = Vector3(x=2 * MARKER_RADIUS, y=2 * MARKER_RADIUS, z=2 * MARKER_RADIUS)
        sphere = SpherePrimitive(pose=pose_message(np.eye(4)), size=size, color=_color(rgba))
        entities.append(
            SceneEntity(timestamp=stamp, frame_id=frame, id=f"marker/{frame}", frame_locked=True, spheres=[sphere])
        )
    return SceneUpdate(entities=entities)
