"""The scope monitor's geometry and overlay, without a browser (the page's side: test_browser_console).

The overlay must say true things about the image: the horizon mark lies along the world's level line
as the camera sees it, and each mode's arrows point the way its jog moves the view.
"""

from __future__ import annotations

import numpy as np
import pytest

from app.monitor.overlay import HORIZON, draw_overlay, horizon_direction, mode_glyphs
from app.monitor.picture import look_at_pose
from hisar.modes import Mode, mode_spec
from hisar.transforms import rot

GAZE_DISTANCE = 0.07


def camera_looking_down(tilt: float, roll: float) -> np.ndarray:
    """{b}_R_{c}: the optical axis tilted ``tilt`` below the horizontal, rolled ``roll`` about it.

    At roll 0 the image's x axis is level and its y axis points down-ish (the camera upright).
    """
    # Start looking along +x of {b}, image x = -y_b (right), image y = -z_b (down), then pitch down.
    upright = np.column_stack([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    pitch = rot("y", tilt)[:3, :3]  # about {b}'s y: tips the optical axis (+x) down
    return pitch @ upright @ rot("z", roll)[:3, :3]


@pytest.mark.parametrize("tilt", [0.2, 0.8, 1.3])
def test_an_upright_camera_sees_a_level_horizon_and_a_rolled_one_a_turned_horizon(tilt: float) -> None:
    level = horizon_direction(camera_looking_down(tilt, 0.0))
    assert level is not None
    assert abs(level[1]) < 1e-9  # along the image's x axis
    for roll in (0.3, -0.5, 1.0):
        d = horizon_direction(camera_looking_down(tilt, roll))
        assert d is not None
        # The camera turns by roll about its axis: the world's line turns the other way in the image.
        seen = np.arctan2(d[1], d[0])
        expected = -roll
        assert np.isclose(np.sin(2 * (seen - expected)), 0.0, atol=1e-9)  # a line: equal modulo π


def test_looking_straight_down_the_horizon_is_undefined() -> None:
    assert horizon_direction(camera_looking_down(np.pi / 2, 0.4)) is None


@pytest.mark.parametrize(
    ("mode", "expected"),
    [
        # The gaze frame's y is the image's up, pixels' y goes down.
        (Mode.TRANSLATE_GAZE, {("pan", (-1.0, 0.0)), ("pan", (1.0, 0.0)), ("pan", (0.0, -1.0)), ("pan", (0.0, 1.0))}),
        (Mode.ZOOM_GAZE, {("zoom", (1.0, 0.0)), ("zoom", (-1.0, 0.0))}),
        (Mode.ROTATE_VIEW, {("roll", (1.0, 0.0)), ("roll", (-1.0, 0.0))}),
        # Pivoting swings the camera about the gaze point: sideways, as far as the image shows it.
        (Mode.PIVOT_GAZE, {("pan", (-1.0, 0.0)), ("pan", (1.0, 0.0)), ("pan", (0.0, -1.0)), ("pan", (0.0, 1.0))}),
    ],
)
def test_each_mode_gets_one_arrow_per_jog_direction_the_way_the_view_moves(mode: Mode, expected: set) -> None:
    glyphs = mode_glyphs(mode_spec(mode), GAZE_DISTANCE)
    assert len(glyphs) == len(mode_spec(mode).jog)
    seen = {(g.kind, (round(g.direction[0], 9) + 0.0, round(g.direction[1], 9) + 0.0)) for g in glyphs}
    assert seen == expected


def test_pan_right_points_right_and_up_points_up_in_the_image() -> None:
    spec = mode_spec(Mode.TRANSLATE_GAZE)
    by_name = dict(zip(spec.jog, mode_glyphs(spec, GAZE_DISTANCE), strict=True))
    assert by_name["right"].direction == pytest.approx((1.0, 0.0))
    assert by_name["up"].direction == pytest.approx((0.0, -1.0))  # pixels' y grows downwards


def _yellow(image: np.ndarray) -> np.ndarray:
    return np.all(np.abs(image.astype(int) - np.array(HORIZON)) < 40, axis=-1)


def test_the_overlay_draws_the_crosshair_at_the_centre_and_the_horizon_where_it_is() -> None:
    h, w = 240, 320
    grey = np.full((h, w, 3), 90, dtype=np.uint8)
    upright = draw_overlay(grey, camera_looking_down(0.8, 0.0), mode_glyphs(mode_spec(Mode.ZOOM_GAZE), 0.07))
    assert upright.shape == grey.shape and upright.dtype == np.uint8
    assert not np.array_equal(upright[h // 2, w // 2 - 15 : w // 2 + 15], grey[h // 2, w // 2 - 15 : w // 2 + 15])
    rows, cols = np.nonzero(_yellow(upright))
    assert len(rows) > 50
    assert np.all(np.abs(rows - h / 2) <= 4)  # level: along the middle row, both sides of the crosshair
    assert cols.min() < w / 2 - 20 and cols.max() > w / 2 + 20
    rolled = draw_overlay(grey, camera_looking_down(0.8, 0.6), [])
    rows, _ = np.nonzero(_yellow(rolled))
    assert np.ptp(rows) > 20  # turned with the image
    straight_down = draw_overlay(grey, camera_looking_down(np.pi / 2, 0.0), [])
    assert not _yellow(straight_down).any()  # no horizon to show
    assert np.array_equal(draw_overlay(grey, None, []), grey)  # the overview: nothing drawn without a caption


def test_look_at_pose_looks_at_the_point_with_image_down_opposite_to_up() -> None:
    rng = np.random.default_rng(7)
    for _ in range(50):
        position, target = rng.normal(size=3), rng.normal(size=3)
        up = rng.normal(size=3)
        T = look_at_pose(position, target, up)
        R = T[:3, :3]
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-12) and np.isclose(np.linalg.det(R), 1.0)
        forward = (target - position) / np.linalg.norm(target - position)
        assert np.allclose(R[:, 2], forward)
        assert R[:, 1] @ up <= 1e-12  # +y is the image's down
        assert abs(R[:, 0] @ up) < 1e-9  # the image's x is square to up: the view is not rolled
        assert np.allclose(T[:3, 3], position)
    T = look_at_pose(np.zeros(3), np.array([0.0, 0.0, 1.0]), np.array([0.0, 0.0, 1.0]))  # up along the view
    assert np.allclose(T[:3, :3].T @ T[:3, :3], np.eye(3))
