"""The monitor's picture: what it shows (a camera :class:`View`), the ray through one of its pixels,
its JPEG, its overlay, and the image map a click on it is sent through (app/monitor/scope_monitor.py).
"""

from __future__ import annotations

import base64
import io
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from PIL import Image

from app.edge.latency import echo_image
from app.monitor.overlay import draw_overlay, mode_glyphs
from hisar.geometry import Geometry
from hisar.modes import Mode
from hisar.transforms import Mat

WIDTH, HEIGHT = 320, 240  # px: the 4:3 of the view cone; small enough for software rendering
JPEG_QUALITY = 80
CLICK_PATH = "/monitor-click/"  # + the monitor's token, ?x,y: a click on its picture (app.edge.gate routes it)
CLICK_FRAME = "hisar-monitor-clicks"  # the hidden frame the image map's clicks load in (answered 204)


@dataclass(frozen=True)
class View:
    """What the monitor shows: a camera pose in {b} (4x4, OpenCV axes), its vertical field of view,
    and whether it is the scope's (with the overlay) or the overview."""

    pose: Mat
    fov: float
    scope: bool


def image_ray(view: View, x: float, y: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The ray through pixel (x, y) of a WIDTH x HEIGHT picture of ``view``: its origin and unit direction
    in {b}. A pinhole with the view's vertical angle, OpenCV axes (+x right, +y down), as rendered."""
    f = (HEIGHT / 2) / math.tan(view.fov / 2)
    d = view.pose[:3, :3] @ np.array([(x + 0.5 - WIDTH / 2) / f, (y + 0.5 - HEIGHT / 2) / f, 1.0])
    return view.pose[:3, 3].copy(), d / np.linalg.norm(d)


def jpeg_base64(image: NDArray[np.uint8]) -> str:
    """A WIDTH x HEIGHT picture as base64 JPEG (made once a picture, whatever the number of monitors)."""
    jpeg = io.BytesIO()
    Image.fromarray(image).save(jpeg, format="JPEG", quality=JPEG_QUALITY)
    return base64.b64encode(jpeg.getvalue()).decode("ascii")


def picture_html(jpeg: str, token: str, stamp: str | None = None) -> str:
    """The monitor's picture as an image map: a click on it loads CLICK_PATH + token + ?x,y, hidden.
    With a latency ``stamp``, a 1-pixel image the page fetches as it shows the picture (app.edge.latency)."""
    return (echo_image(token, stamp) if stamp else "") + (
        f'<a href="{CLICK_PATH}{token}" target="{CLICK_FRAME}" draggable="false" style="cursor:crosshair">'
        f'<img ismap src="data:image/jpeg;base64,{jpeg}" width="{WIDTH}" height="{HEIGHT}" draggable="false"'
        ' alt="the image through the scope; click on tissue to centre it"'
        f' style="display:block;width:{WIDTH}px;height:{HEIGHT}px;margin:0 auto"></a>'
    )


def look_at_pose(position: NDArray[np.float64], look_at: NDArray[np.float64], up: NDArray[np.float64]) -> Mat:
    """The OpenCV-convention camera pose (+z forward, +y down) at ``position`` looking at ``look_at``."""
    z = look_at - position
    z = z / np.linalg.norm(z)
    down = -(up - (up @ z) * z)
    norm = np.linalg.norm(down)
    if norm < 1e-9:  # up along the line of sight: any square axis will do
        down = np.cross(z, [1.0, 0.0, 0.0] if abs(z[0]) < 0.9 else [0.0, 1.0, 0.0])
        norm = np.linalg.norm(down)
    y = down / norm
    T = np.eye(4)
    T[:3, :3] = np.column_stack([np.cross(y, z), y, z])
    T[:3, 3] = position
    return T


def overlaid(
    image: NDArray[np.uint8],
    view: View,
    mode: Mode,
    geometry: Geometry,
    mode_label: Callable[[Mode], str],
    note: str = "",
) -> NDArray[np.uint8]:
    """The monitor's picture: the scope's image with its crosshair, horizon and the mode's directions,
    and its caption: the mode and the ``note`` (the distance to tissue, "10.4 mm to the bowel")."""
    if view.scope:
        glyphs = mode_glyphs(mode.spec, geometry.gaze_distance)
        caption = f"{mode_label(mode)} mode" + (f" · {note}" if note else "")
        return draw_overlay(image, view.pose[:3, :3], glyphs, caption=caption)
    return draw_overlay(image, None, [], caption="overview")
