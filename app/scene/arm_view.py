"""The moving part of the scene (the arm, the trocar, the scope's lens, the fulcrum estimate, the port
model and the second instrument), drawn for all browsers or for one, at that view's own rate.

A page draws a frame of its 3D view for every scene update it receives (and keeps drawing for 250 ms
after it: viser's render settle). A page that renders WebGL in software takes 0.3-0.5 s a frame, so
while the arm moves it draws without a pause and shows the scope monitor's pictures only with its
own frames, 2-3 a second. Each browser therefore has its own :class:`ArmView` (``client.scene``),
and a browser may ask for a light overview: its arm moves once a second while the arm moves (at
rest, where it stopped), and its page has the time to show the monitor's pictures as they come.

:class:`ArmFrame` is what the nodes show for one state, computed once per state for every view.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
import trimesh
import viser
from numpy.typing import NDArray

from app.scene.instrument_view import InstrumentView
from app.scene.meshes import set_pose
from app.scene.port_view import PortView
from hisar.follow import Instrument
from hisar.geometry import Geometry
from hisar.simulation import CycleReport
from hisar.transforms import Mat, pose_along

FULCRUM_COLOR = (250, 140, 20)
LIGHT_OVERVIEW_HZ = 1.0  # a light overview's updates while the arm moves


@dataclass(frozen=True)
class ArmFrame:
    """The moving nodes' poses for one state of the arm (``state``: what identifies it)."""

    state: tuple[bytes, float, Instrument | None]
    links: dict[str, Mat]  # each link's pose in {b}
    fulcrum: NDArray[np.float64]
    label: str
    axis: NDArray[np.float64]  # the instrument axis line's two points
    trocar: Mat
    camera: Mat
    cycle: CycleReport  # (the port model's and the estimators' nodes read it)
    instrument: Instrument | None


class ArmView:
    """The moving nodes in one scene: the server's (every browser) or one client's (that browser)."""

    def __init__(
        self,
        target: viser.ViserServer | viser.ClientHandle,
        link_meshes: dict[str, trimesh.Trimesh],
        geometry: Geometry,
        port: NDArray[np.float64],
    ) -> None:
        self.target = target
        scene = target.scene
        self.links = {}
        for link, mesh in link_meshes.items():
            self.links[link] = scene.add_frame(f"/robot/{link}", show_axes=False)
            scene.add_mesh_trimesh(f"/robot/{link}/mesh", mesh)
        self.fulcrum = scene.add_icosphere("/markers/fulcrum", radius=0.0045, color=FULCRUM_COLOR)
        self.fulcrum_label = scene.add_label(
            "/markers/port_label", "", position=port + np.array([0.03, 0.0, 0.05]), font_screen_scale=0.8
        )
        self.port_view = PortView(target)  # the moving pivot, the wall's push, the estimators
        self.instrument_view = InstrumentView(target)  # the second instrument (Follow mode)
        self.axis_line = scene.add_line_segments(
            "/markers/instrument_axis", np.zeros((1, 2, 3)), colors=(250, 200, 60), thickness=0.0015
        )
        # The trocar: a cannula through the abdominal wall and its valve housing, along the scope.
        self.trocar = scene.add_frame("/trocar", show_axes=False)
        scene.add_cylinder(
            "/trocar/cannula", radius=0.0075, height=0.10, color=(170, 175, 185), position=(0, 0, 0.02), opacity=0.85
        )
        scene.add_cylinder("/trocar/housing", radius=0.016, height=0.035, color=(60, 65, 75), position=(0, 0, 0.085))
        # Camera at the 30° tip: the lens (the view cone is each browser's: app.scene.decorations). No light at the lens
        # in the overview: a point light is lit in every pixel of every frame, a quarter of a software
        # frame (215 -> 164 ms at 1280x720, idle 0.17 -> 0.12 core), for a faint glow the monitor shows.
        self.camera = scene.add_frame("/camera", show_axes=False)
        scene.add_cylinder("/camera/lens", radius=geometry.scope_radius * 0.8, height=0.0015, color=(30, 60, 120))
        self.period = 0.0  # s between two updates at least (0: every new state)
        self._shown: tuple[bytes, float, Instrument | None] | None = None
        self._shown_at = -1e9

    @property
    def light(self) -> bool:
        return self.period > 0.0

    @light.setter
    def light(self, value: bool) -> None:
        self.period = 1.0 / LIGHT_OVERVIEW_HZ if value else 0.0

    def show(self, frame: ArmFrame) -> bool:
        """Move the nodes to ``frame`` if it is new and this view's period has passed; whether it did."""
        now = time.monotonic()
        if frame.state == self._shown or now - self._shown_at < self.period:
            return False
        with self.target.atomic():
            for link, handle in self.links.items():
                set_pose(handle, frame.links[link])
            self.fulcrum.position = frame.fulcrum
            self.fulcrum_label.text = frame.label
            self.axis_line.points = frame.axis[None]
            set_pose(self.trocar, frame.trocar)
            self.port_view.update(frame.cycle)
            self.instrument_view.update(frame.instrument)
            set_pose(self.camera, frame.camera)
        self._shown, self._shown_at = frame.state, now
        return True


def arm_frame(
    cycle: CycleReport,
    instrument: Instrument | None,
    link_poses: dict[str, Mat],
    geometry: Geometry,
    port: NDArray[np.float64],
) -> ArmFrame:
    """The moving nodes' poses for a cycle (``link_poses``: its forward kinematics, per link)."""
    poses = cycle.kinematics_after.poses
    lambda_hat = cycle.estimator.lambda_hat
    r = poses["r"]
    axis = r[:3, 2]
    fulcrum = cycle.kinematics_after.fulcrum_pose(lambda_hat)[:3, 3]
    pivot = port if cycle.plant.pivot is None else cycle.plant.pivot  # the true port, moved or not
    distance = float(np.linalg.norm(fulcrum - pivot))
    tip = r[:3, 3] - (geometry.scope_length - 0.01) * axis  # stops short of the lens
    return ArmFrame(
        state=(cycle.q.tobytes(), lambda_hat, instrument),
        links=link_poses,
        fulcrum=fulcrum,
        label=f"port ● ↔ fulcrum estimate ● {distance * 1e3:.2f} mm",
        axis=np.array([r[:3, 3] + 0.12 * axis, tip]),
        trocar=pose_along(axis, pivot),
        camera=poses["c"],
        cycle=cycle,
        instrument=instrument,
    )
