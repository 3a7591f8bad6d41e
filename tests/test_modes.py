"""The mode registry: Appendix I's four modes as data, the one mode-frame-to-gaze-frame map, Mode as a value."""

from __future__ import annotations

import copy
import json
import pickle

import numpy as np
import pytest

from hisar.geometry import Geometry
from hisar.modes import BUILT_IN, Mode, ModeSpec, by_script_name, gaze_in_camera, mode_spec
from hisar.tasks import build_task
from hisar.transforms import make_pose, pose_displacement, rotation_from_vector


def test_the_four_modes_are_appendix_one():
    assert [m.value for m in BUILT_IN] == ["translate-gaze", "zoom-gaze", "rotate-view", "pivot-gaze"]
    pan, zoom, rotate, pivot = (mode_spec(m) for m in BUILT_IN)
    assert dict(pan.objectives) == {"g": "HHHLLH"}
    assert dict(zoom.objectives) == {"c": "LLHLLH", "g": "LLHLLH"} and zoom.frame == "c"
    assert dict(rotate.objectives) == dict(pivot.objectives) == {"g": "LLLHHH"}
    assert not rotate.horizon and pan.horizon and zoom.horizon and pivot.horizon
    # Every mode tracks its commanded DOF with H weight in its own frame.
    for spec in (pan, zoom, rotate, pivot):
        assert all(spec.objectives[spec.frame][d] == "H" for d in spec.dofs)
        assert by_script_name(spec.script_name) is spec.mode


def test_gaze_in_camera_is_the_geometry_c_T_g():
    g = Geometry()
    np.testing.assert_allclose(gaze_in_camera(g.gaze_distance), g.c_T_g, rtol=0, atol=1e-15)


def _moved(T: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """T displaced by xi (vx, vy, vz, ωx, ωy, ωz) expressed in T itself."""
    return T @ make_pose(rotation_from_vector(xi[3:]), xi[:3])


def test_a_camera_frame_command_moves_the_gaze_frame_as_to_gaze_says(robot, geometry, rng):
    """Finite differences on the real kinematics: move {c} by a small ξ_c, see what {g} did."""
    zoom = mode_spec(Mode.ZOOM_GAZE)
    kin = robot.kinematics(geometry.q_home)
    c, g = kin.poses["c"], kin.poses["g"]
    for _ in range(5):
        xi = rng.normal(size=6) * np.array([1e-4, 1e-4, 1e-4, 1e-3, 1e-3, 1e-3])
        c_after = _moved(c, xi)
        actual = pose_displacement(g, c_after @ geometry.c_T_g)
        predicted = zoom.to_gaze(xi, geometry.gaze_distance)
        assert np.linalg.norm(actual - predicted) < 1e-3 * np.linalg.norm(predicted)  # second order
        np.testing.assert_allclose(zoom.from_gaze(predicted, geometry.gaze_distance), xi, rtol=0, atol=1e-18)


def test_zoom_along_the_optical_axis_is_exactly_the_negative_in_the_gaze_frame():
    """Appendix I: 'the displacement of the gaze frame is the negative of the camera frame displacement'."""
    zoom = mode_spec(Mode.ZOOM_GAZE)
    for dz in (1e-3, -2.5e-5, 0.1 / 3):
        command = np.array([0, 0, dz, 0, 0, 0])
        assert np.array_equal(zoom.to_gaze(command, 0.07), -command)
        assert np.array_equal(zoom.from_gaze(-command, 0.07), command)


def test_a_gaze_frame_mode_passes_its_command_through():
    pan = mode_spec(Mode.TRANSLATE_GAZE)
    command = np.array([1e-3, -2e-3, 0, 0, 0, 0])
    assert np.array_equal(pan.to_gaze(command, 0.07), command)
    assert np.array_equal(pan.from_gaze(command, 0.07), command)


def test_mode_is_still_a_value():
    """Recorded as its name, compared like the enum it replaced, one object per name across pickling."""
    assert Mode("zoom-gaze") is Mode.ZOOM_GAZE and Mode(Mode.ZOOM_GAZE) is Mode.ZOOM_GAZE
    assert Mode.ZOOM_GAZE == "zoom-gaze" and Mode.ZOOM_GAZE.value == "zoom-gaze"
    assert {Mode.PIVOT_GAZE: 1}["pivot-gaze"] == 1
    assert json.dumps(Mode.ROTATE_VIEW.value) == '"rotate-view"'
    assert pickle.loads(pickle.dumps(Mode.ROTATE_VIEW)) is Mode.ROTATE_VIEW
    assert copy.deepcopy(Mode.PIVOT_GAZE) is Mode.PIVOT_GAZE
    assert list(Mode) == list(BUILT_IN)
    for garbage in ("pan", "", "Zoom-Gaze", None, 3):
        with pytest.raises(ValueError):
            Mode(garbage)


def _spec(**changes: object) -> ModeSpec:
    fields = {
        "name": "test-mode",
        "script_name": "test",
        "dofs": (0,),
        "objectives": {"g": "HHHLLH"},
        "max_speed": 0.01,
        "click_step": 0.001,
        "jog": {"left": (-1,), "right": (1,)},
    }
    return ModeSpec(**{**fields, **changes})  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "changes",
    [
        {"dofs": (0, 3)},  # one speed unit: translations or rotations
        {"dofs": (6,)},
        {"dofs": ()},
        {"jog": {"left": (-1, 0)}},  # one entry per DOF
        {"jog": {"nowhere": (0,)}},
        {"objectives": {"g": "HHHLL"}},
        {"objectives": {"g": "HHHLLX"}},
        {"objectives": {"f": "HHHLLH"}},  # {f} is not rigidly attached to the camera
        {"frame": "r"},
        {"max_speed": 0.0},
        {"script_name": "two words"},
    ],
)
def test_a_malformed_spec_is_refused_when_written(changes):
    with pytest.raises(ValueError, match="test-mode"):
        _spec(**changes)


def test_zoom_task_asks_camera_and_gaze_for_one_rigid_motion(robot, geometry, rng):
    """For any camera command (Fig. 4's closed loop sends all six DOF), the {g} objective asks for what
    {g} does when {c} moves as the {c} objective asks: the two frames are one rigid body."""
    kin = robot.kinematics(geometry.q_home)
    command = rng.normal(size=6) * np.array([1e-4, 1e-4, 1e-3, 1e-3, 1e-3, 1e-3])
    task = build_task(Mode.ZOOM_GAZE, command, gaze_distance=geometry.gaze_distance)
    c_term, g_term = task.objectives[:2]
    assert (c_term.frame, g_term.frame) == ("c", "g")
    np.testing.assert_array_equal(c_term.delta_x_d, command)
    gaze_did = pose_displacement(kin.poses["g"], _moved(kin.poses["c"], c_term.delta_x_d) @ geometry.c_T_g)
    assert np.linalg.norm(g_term.delta_x_d - gaze_did) < 1e-3 * np.linalg.norm(gaze_did)
