"""The scope image (hisar.render), rendered on the server (app.monitor.render), and the feed that shares it.

The picture must be the camera the controller moves: a point at (x, y, z) in {c} (OpenCV axes) lands
at the pinhole's pixel for the scope's 70°, nearer things hide farther ones, and the home view shows
the scene's own organs where the kinematics put them.
"""

from __future__ import annotations

import base64
import io
import math
import threading
import time

import numpy as np
import pytest
import trimesh
from PIL import Image

from app.monitor.feed import ScopeFeed
from app.monitor.picture import HEIGHT, WIDTH
from hisar.follow import Instrument
from hisar.geometry import Geometry
from hisar.modes import Mode
from hisar.render import CavityRenderer, cavity
from hisar.simulation import Simulation
from hisar.teleop import Teleoperator
from hisar.transforms import make_pose, rot
from tests.waiting import SETTLE_S

pytestmark = pytest.mark.usefixtures("server_gl")

FOV = np.radians(70.0)
WHITE, BLUE = (250, 250, 250), (20, 40, 230)


def pixel_of(point_in_c: np.ndarray, width: int = WIDTH, height: int = HEIGHT, fov: float = FOV) -> np.ndarray:
    """Where the pinhole puts a point given in {c} (+x right, +y down, +z forward): (column, row)."""
    f = (height / 2) / np.tan(fov / 2)
    x, y, z = point_in_c
    return np.array([width / 2 + f * x / z, height / 2 + f * y / z])


def centroid(image: np.ndarray, mask: np.ndarray) -> np.ndarray:
    rows, columns = np.nonzero(mask)
    assert rows.size > 20, "the object is not in the picture"
    return np.array([columns.mean() + 0.5, rows.mean() + 0.5])  # pixel centres


def ball(center: np.ndarray, radius: float, color: tuple[int, int, int]) -> tuple[str, trimesh.Trimesh, tuple]:
    return ("ball", trimesh.creation.icosphere(subdivisions=3, radius=radius).apply_translation(center), color)


@pytest.fixture(scope="module")
def camera() -> np.ndarray:
    """A camera somewhere, turned some way: {b}_T_{c}."""
    return make_pose((rot("z", 0.7) @ rot("x", 2.4) @ rot("y", -0.3))[:3, :3], np.array([0.1, -0.2, 0.3]))


@pytest.mark.parametrize("in_c", [(0.0, 0.0, 0.08), (0.03, -0.015, 0.1), (-0.025, 0.02, 0.07)])
def test_a_point_lands_on_the_pinholes_pixel(camera: np.ndarray, in_c: tuple[float, float, float]) -> None:
    point = camera[:3, :3] @ np.asarray(in_c) + camera[:3, 3]
    renderer = CavityRenderer([ball(point, 0.003, WHITE)], WIDTH, HEIGHT)
    try:
        image = renderer.render(camera, FOV).astype(int)
    finally:
        renderer.release()
    seen = centroid(image, image.sum(axis=2) > 200)
    expected = pixel_of(np.asarray(in_c))
    assert np.linalg.norm(seen - expected) < 1.5, f"at {seen}, the pinhole says {expected}"


def test_the_nearer_of_two_things_on_the_line_of_sight_hides_the_farther(camera: np.ndarray) -> None:
    axis, lens = camera[:3, 2], camera[:3, 3]
    for near, far in ((WHITE, BLUE), (BLUE, WHITE)):  # either order of drawing
        scene = [ball(lens + 0.06 * axis, 0.008, near), ball(lens + 0.10 * axis, 0.02, far)]
        renderer = CavityRenderer(scene, WIDTH, HEIGHT)
        try:
            r, g, b = renderer.render(camera, FOV)[HEIGHT // 2, WIDTH // 2].astype(int)
        finally:
            renderer.release()
        is_blue = b > r + 60
        assert is_blue == (near == BLUE), f"the centre shows ({r}, {g}, {b})"


def test_the_scope_at_home_sees_the_scenes_organs_where_the_kinematics_put_them() -> None:
    sim = Simulation(dt=0.002)
    c = Teleoperator(sim).cycle().cycle_report.kinematics_after.poses["c"]
    tissue = cavity(np.asarray(sim.plant.port))
    renderer = CavityRenderer(tissue, WIDTH, HEIGHT)
    try:
        image = renderer.render(c, sim.geometry.angle_of_view).astype(int)
    finally:
        renderer.release()
    r, g, b = image[..., 0], image[..., 1], image[..., 2]
    assert np.mean((r > g + 30) & (r > b + 30)) > 0.5, "the picture is mostly tissue"
    gallbladder = next(mesh for name, mesh, _ in tissue if name == "gallbladder")
    top = gallbladder.vertices[gallbladder.vertices[:, 2] > gallbladder.vertices[:, 2].max() - 0.004]
    in_c = (c[:3, :3].T @ (top.mean(axis=0) - c[:3, 3])).ravel()
    expected = pixel_of(in_c, fov=sim.geometry.angle_of_view)
    seen = centroid(image, (g > r + 15) & (g > b + 30))
    assert np.linalg.norm(seen - expected) < 12, f"the gallbladder at {seen}, its top projects to {expected}"


def test_the_second_instrument_is_drawn_to_its_tip(camera: np.ndarray) -> None:
    axis, lens = camera[:3, 2], camera[:3, 3]
    tip = lens + 0.07 * axis
    port = tip + 0.15 * camera[:3, 0] - 0.1 * axis  # in from the right, ahead of the lens
    renderer = CavityRenderer([], WIDTH, HEIGHT)
    try:
        empty = renderer.render(camera, FOV)
        image = renderer.render(camera, FOV, Instrument(tuple(port), tuple(tip))).astype(int)
    finally:
        renderer.release()
    assert not np.any(empty.astype(int).sum(axis=2) > 150), "nothing but the background without it"
    r, g, b = image[..., 0], image[..., 1], image[..., 2]
    tip_seen = centroid(image, (r > 150) & (g < 90) & (b < 90))
    assert np.linalg.norm(tip_seen - pixel_of(np.array([0.0, 0.0, 0.07]))) < 4, "its red tip at the centre"
    shaft = (r > 120) & (np.abs(r - b) < 40)  # grey, lit
    assert shaft[:, WIDTH // 2 + 10 :].sum() > 10 * shaft[:, : WIDTH // 2 - 10].sum(), "its shaft comes from the right"


class Shown:
    """What a browser's monitor is offered by the feed (the feed's side of the monitor, no viser)."""

    def __init__(self, wants: bool = True) -> None:
        self.wants = wants
        self.keys: list[tuple] = []
        self.offered = threading.Event()

    def wants_scope(self) -> bool:
        return self.wants

    def offer(self, key: tuple, jpeg: str, state_read: float = math.inf) -> None:
        image = np.asarray(Image.open(io.BytesIO(base64.b64decode(jpeg))))  # the picture as the page gets it
        assert image.shape == (HEIGHT, WIDTH, 3)
        if not self.keys or self.keys[-1] != key:
            self.keys.append(key)
        self.offered.set()


def wait_offered(shown: Shown, count: int, timeout: float = SETTLE_S) -> None:
    deadline = time.monotonic() + timeout
    while len(shown.keys) < count:
        assert time.monotonic() < deadline, f"{len(shown.keys)} images offered, {count} expected"
        time.sleep(0.01)


def test_the_feed_renders_once_per_new_state_for_every_monitor_and_nothing_at_rest(camera: np.ndarray) -> None:
    feed = ScopeFeed([], Geometry(), lambda mode: mode.value, max_hz=50.0)
    watching, hidden = Shown(), Shown(wants=False)
    try:
        feed.attach(watching)  # type: ignore[arg-type]
        feed.attach(hidden)  # type: ignore[arg-type]
        q = np.zeros(7)
        feed.show(camera, Mode.TRANSLATE_GAZE, q.tobytes(), None)
        wait_offered(watching, 1)
        for _ in range(5):  # the arm at rest: the same state, published again and again
            feed.show(camera, Mode.TRANSLATE_GAZE, q.tobytes(), None)
        time.sleep(0.3)
        assert feed.renders == 1 and len(watching.keys) == 1
        moved = camera.copy()
        moved[:3, 3] += 0.001
        feed.show(moved, Mode.TRANSLATE_GAZE, (q + 0.01).tobytes(), None)
        wait_offered(watching, 2)
        assert feed.renders == 2
        assert hidden.keys == [], "a monitor that shows no scope is offered nothing"
    finally:
        feed.close()
    assert not feed.failed, "the server has OpenGL (EGL): the feed rendered"


class Broken(Shown):
    """A monitor whose page went wrong: its offer raises (a client that left, a failed send)."""

    def offer(self, key: tuple, jpeg: str, state_read: float = math.inf) -> None:
        self.keys.append(key)
        raise RuntimeError("this page is gone")


def test_a_monitor_whose_offer_raises_does_not_stop_the_feed_for_the_others(camera: np.ndarray) -> None:
    feed = ScopeFeed([], Geometry(), lambda mode: mode.value, max_hz=50.0)
    broken, watching = Broken(), Shown()
    try:
        feed.attach(broken)  # type: ignore[arg-type]  # first: offered before the other, every time
        feed.attach(watching)  # type: ignore[arg-type]
        q = np.zeros(7)
        for k in range(3):  # three new states: the feed's thread must live through three failures
            feed.show(camera, Mode.TRANSLATE_GAZE, (q + 0.01 * k).tobytes(), None)
            wait_offered(watching, k + 1)
        assert len(broken.keys) == 3 and feed._thread.is_alive() and not feed.failed
    finally:
        feed.close()


def test_the_render_process_draws_what_the_renderer_draws_here(camera: np.ndarray) -> None:
    """The server renders in a process of its own (GL holds the GIL): the same pixels, and a clean close."""
    from app.monitor.render import RenderProcess

    scene = [ball(camera[:3, 3] + 0.08 * camera[:3, 2], 0.01, WHITE)]
    here = CavityRenderer(scene, WIDTH, HEIGHT)
    there = RenderProcess(scene, WIDTH, HEIGHT)
    try:
        for k in range(3):
            moved = camera.copy()
            moved[:3, 3] += 0.004 * k * camera[:3, 0]
            np.testing.assert_array_equal(there.render(moved, FOV), here.render(moved, FOV))
    finally:
        here.release()
        there.close()
    assert not there._process.is_alive()
