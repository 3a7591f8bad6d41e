"""One browser's view decorations: the scope's view cone, its optical axis and the gaze frame.

Each browser has its own (its surgeon's view hides them in that browser only); the publisher
thread moves them with the arm.
"""

from __future__ import annotations

import numpy as np
import viser

from app.scene.meshes import set_pose
from hisar.geometry import Geometry

GAZE_COLOR = (60, 140, 255)


class ViewDecorations:
    """One browser's view cone, optical axis and gaze frame (hidden in that browser's surgeon's view)."""

    def __init__(self, client: viser.ClientHandle, geometry: Geometry) -> None:
        scene = client.scene
        self.cone = scene.add_camera_frustum(
            "/view/cone",
            fov=geometry.angle_of_view,
            aspect=4 / 3,
            scale=geometry.gaze_distance * 0.9,
            color=GAZE_COLOR,
            thickness=0.0012,
        )
        self.axis = scene.add_line_segments(
            "/view/optical_axis", np.zeros((1, 2, 3)), colors=GAZE_COLOR, thickness=0.001
        )
        self.gaze = scene.add_frame(
            "/view/gaze", axes_length=0.018, axes_radius=0.0012, origin_radius=0.003, origin_color=GAZE_COLOR
        )
        self._visible = True

    @property
    def visible(self) -> bool:
        return self._visible

    @visible.setter
    def visible(self, value: bool) -> None:
        self._visible = value
        for handle in (self.cone, self.axis, self.gaze):
            handle.visible = value

    def update(self, c: np.ndarray, g: np.ndarray) -> None:
        if not self._visible:
            return
        set_pose(self.cone, c)
        set_pose(self.gaze, g)
        self.axis.points = np.array([[c[:3, 3], g[:3, 3]]])
