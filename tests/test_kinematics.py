"""The pinocchio model built from the URDF is Eq. (5), literally."""

from __future__ import annotations

import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin
import pytest

from hisar.assets import asset
from hisar.eq5 import eq5_frames
from hisar.geometry import JOINT_NAMES, Geometry
from hisar.robot import Robot
from hisar.transforms import rot, trans
from hisar.urdf import FRAME_LINKS, build_urdf


def test_poses_equal_the_literal_eq5_product(robot, geometry, rng):
    for _ in range(200):
        q = rng.uniform(-np.pi, np.pi, 7)
        poses = robot.forward(q)
        literal = eq5_frames(q, geometry)
        for name in ("wrist", "r", "c", "g"):
            np.testing.assert_allclose(poses[name], literal[name], atol=1e-12, rtol=0)


def test_eq5_product_is_the_papers_factor_order(geometry):
    """Spot-check eq5_frames against a hand-written product, so a reordering in both would be caught."""
    g = geometry
    q = np.array([0.3, -0.2, 0.5, 0.1, -0.15, 0.7, -0.4])
    alpha_p = g.alpha - np.pi / 2
    by_hand = (
        rot("z", q[0])
        @ rot("x", q[1])
        @ trans("z", -g.a)
        @ rot("x", q[2])
        @ trans("z", -g.b)
        @ trans("y", g.c)
        @ rot("x", q[3])
        @ rot("y", q[4])
        @ trans("y", g.d)
        @ trans("z", -g.e)
        @ rot("x", -alpha_p)
        @ trans("y", g.f)
        @ rot("z", q[5])
        @ g.r_T_c
        @ rot("z", q[6])
    )
    np.testing.assert_allclose(eq5_frames(q, g)["c"], by_hand, atol=1e-15)


def test_non_default_geometry_is_honoured(rng):
    g = Geometry(a=0.5, b=0.3, c=0.08, d=0.02, e=0.12, f=0.03, alpha=np.deg2rad(100), view_angle=0.0)
    robot = Robot(g)
    for _ in range(20):
        q = rng.uniform(-np.pi, np.pi, 7)
        np.testing.assert_allclose(robot.forward(q)["g"], eq5_frames(q, g)["g"], atol=1e-12)


def _numbers(text: str) -> np.ndarray | None:
    try:
        return np.array(text.split(), dtype=float)
    except ValueError:
        return None


def _assert_same_urdf(shipped: ET.Element, generated: ET.Element, path: str = "robot") -> None:
    """The same elements and attributes; numbers equal to 1e-12, ``rpy`` as the rotation it encodes.

    Floats written as text differ in the last digit across CPUs (numpy's SIMD paths), and an rpy of
    (π, 0, π) may come out as (−π, 0, π): equal rotations, different strings.
    """
    stale = "assets/hisar.urdf is stale: run python -m hisar.urdf assets/hisar.urdf"
    assert shipped.tag == generated.tag, f"{path}: {shipped.tag} != {generated.tag} ({stale})"
    assert shipped.keys() == generated.keys(), f"{path}: attributes differ ({stale})"
    for key, text in shipped.items():
        a, b = _numbers(text), _numbers(generated.get(key))
        if a is None or b is None or a.shape != b.shape:
            assert text == generated.get(key), f"{path}@{key}: {text!r} != {generated.get(key)!r} ({stale})"
        elif key == "rpy":
            R = [pin.rpy.rpyToMatrix(*v) for v in (a, b)]
            np.testing.assert_allclose(R[0], R[1], atol=1e-12, err_msg=f"{path}@rpy ({stale})")
        else:
            np.testing.assert_allclose(a, b, atol=1e-12, rtol=0, err_msg=f"{path}@{key} ({stale})")
    assert len(shipped) == len(generated), f"{path}: children differ ({stale})"
    for i, (s, g) in enumerate(zip(shipped, generated, strict=True)):
        _assert_same_urdf(s, g, f"{path}/{s.tag}[{i}]")


def test_urdf_comparison_tolerates_last_digit_differences_only():
    text = build_urdf(Geometry())
    # Another CPU's last digit, and the other branch of atan2 for a half-turn roll.
    other_cpu = text.replace("-1.2217304763960306", "-1.2217304763960308", 1)
    other_cpu = other_cpu.replace(
        'rpy="3.141592653589793 0 3.141592653589793"', 'rpy="-3.141592653589793 0 3.141592653589793"', 1
    )
    assert other_cpu != text
    _assert_same_urdf(ET.fromstring(other_cpu), ET.fromstring(text))
    moved = text.replace('xyz="0 0 -0.3"', 'xyz="0 0 -0.3001"', 1)
    assert moved != text
    with pytest.raises(AssertionError):
        _assert_same_urdf(ET.fromstring(moved), ET.fromstring(text))


def test_shipped_urdf_is_the_generated_one_and_loads_in_pinocchio(rng, geometry):
    _assert_same_urdf(ET.parse(asset("hisar.urdf")).getroot(), ET.fromstring(build_urdf(Geometry())))
    model = pin.buildModelFromUrdf(str(asset("hisar.urdf")))
    data = model.createData()
    assert tuple(model.names[1:]) == JOINT_NAMES
    np.testing.assert_allclose(model.lowerPositionLimit, geometry.q_min)
    np.testing.assert_allclose(model.upperPositionLimit, geometry.q_max)
    np.testing.assert_allclose(model.velocityLimit, geometry.v_max)
    q = rng.uniform(-1, 1, 7)
    pin.framesForwardKinematics(model, data, q)
    camera = data.oMf[model.getFrameId(FRAME_LINKS["c"])].homogeneous
    np.testing.assert_allclose(camera, eq5_frames(q, geometry)["c"], atol=1e-12)


def test_gaze_frame_faces_the_camera(robot, geometry, rng):
    q = rng.uniform(-1, 1, 7)
    poses = robot.forward(q)
    c, g = poses["c"], poses["g"]
    np.testing.assert_allclose(g[:3, 2], -c[:3, 2], atol=1e-12)  # z colinear and opposite
    np.testing.assert_allclose(g[:3, 3], c[:3, 3] + geometry.gaze_distance * c[:3, 2], atol=1e-12)


def test_camera_looks_30_degrees_off_the_shaft(robot, geometry, rng):
    poses = robot.forward(rng.uniform(-1, 1, 7))
    into_patient = -poses["r"][:3, 2]
    angle = np.arccos(poses["c"][:3, 2] @ into_patient)
    assert np.isclose(angle, np.deg2rad(30.0), atol=1e-12)
    assert np.isclose(geometry.view_angle, np.deg2rad(30.0))
    # The camera sits on the instrument axis, scope_length below {r}.
    tip = poses["r"][:3, 3] - geometry.scope_length * poses["r"][:3, 2]
    np.testing.assert_allclose(poses["c"][:3, 3], tip, atol=1e-12)
