"""The 3D scene: the operating room, the arm from the URDF, and the live markers of the controller.

Static nodes are added once; :meth:`SceneView.update` moves the dynamic ones from a teleoperation
report, inside one ``server.atomic()`` batch.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pinocchio as pin
import trimesh
import viser
from numpy.typing import NDArray

from app import meshes
from app.instrument_view import InstrumentView
from app.meshes import set_pose
from app.port_view import PortView
from hisar.follow import Instrument
from hisar.geometry import Geometry
from hisar.robot import Robot
from hisar.teleop import TeleopReport

# Where the patient lies (see hisar.geometry: the port is the apex of the abdomen).
ABDOMEN_RADII = (0.30, 0.18, 0.22)  # m, x (head-foot), y (left-right), z (up)
TABLE_TOP = -1.03  # m in {b}
FLOOR = -1.95  # m in {b}
CAVITY_FLOOR = -0.995  # m, the posterior abdominal wall inside the insufflated abdomen

PORT_COLOR = (40, 190, 90)
FULCRUM_COLOR = (250, 140, 20)
GAZE_COLOR = (60, 140, 255)
SINGULARITY_COLOR = (220, 50, 50)


def cavity(port: NDArray[np.float64]) -> list[tuple[str, trimesh.Trimesh, meshes.Color | None]]:
    """What the scope sees inside the abdomen below ``port``, in {b}: the textured floor (no colour)
    and the organs on it. The scene and the server's scope renderer (app.scope_render) both draw this."""
    floor_center = np.array([port[0], port[1], CAVITY_FLOOR])
    disc = meshes.textured_disc((ABDOMEN_RADII[0] * 0.85, ABDOMEN_RADII[1] * 0.85), meshes.tissue_texture())
    return [("cavity_floor", disc.apply_translation(floor_center), None), *meshes.organs(floor_center)]


class SceneView:
    """Owns the scene nodes; only the publisher thread calls :meth:`update`."""

    def __init__(self, server: viser.ViserServer, geometry: Geometry, port: NDArray[np.float64]) -> None:
        self.server = server
        # The publisher's own model: pinocchio data must not be shared with the control loop.
        self.robot = Robot(geometry)
        self.geometry = geometry
        self.port = np.asarray(port, dtype=float)
        self._link_frames: dict[str, tuple[int, viser.FrameHandle]] = {}
        self._last_state: tuple[bytes, float, Instrument | None] | None = None
        with server.atomic():
            self._add_room()
            self._add_patient()
            self._add_arm()
            self._add_markers()

    # -- static scene -----------------------------------------------------------------------

    def _add_room(self) -> None:
        scene = self.server.scene
        scene.set_up_direction("+z")
        # Shadows off by default: the key light's three shadow cascades draw the scene three more times
        # a frame, which in software WebGL (hospital PCs, VMs, remote desktops) is most of a core. Each
        # browser may turn them on (app.panel: "Shadows").
        scene.configure_default_lights(enabled=True, cast_shadow=False)
        # No environment map (image-based lighting): in software WebGL it was the dearest part of a
        # frame, 0.12 of 0.46 core-s at 1280x720 (bench/page_cost.py, ablated one by one). A sky-and-floor
        # light gives the same soft fill for a fraction of it.
        scene.configure_environment_map(None)
        scene.add_light_hemisphere("/room/sky", sky_color=(255, 255, 255), ground_color=(110, 100, 90), intensity=1.0)
        scene.add_grid("/room/floor", width=6, height=6, cell_size=0.25, position=(0, 0.4, FLOOR), shadow_opacity=0.2)
        frame_color = (150, 155, 165)
        scene.add_box("/room/gantry/beam", frame_color, (1.9, 0.12, 0.08), position=(0, 0, 0.09))
        for x in (-0.95, 0.95):
            height = 0.13 - FLOOR
            scene.add_box(
                f"/room/gantry/post{x:+.0f}", frame_color, (0.1, 0.1, height), position=(x, 0, FLOOR + height / 2)
            )
        # The table: top, column, base.
        y = self.port[1]
        scene.add_box("/room/table/top", (70, 78, 92), (2.1, 0.56, 0.08), position=(0.15, y, TABLE_TOP - 0.04))
        scene.add_box(
            "/room/table/column",
            (110, 115, 125),
            (0.3, 0.25, -FLOOR + TABLE_TOP - 0.1),
            position=(0.15, y, (FLOOR + TABLE_TOP - 0.08) / 2),
        )
        scene.add_box("/room/table/base", (90, 95, 105), (0.9, 0.5, 0.06), position=(0.15, y, FLOOR + 0.03))
        # The torso axis: where the wrist must not go (Eq. 9).
        z = np.linspace(0.05, TABLE_TOP, 40)
        dashes = np.stack(
            [
                np.column_stack([0 * z[:-1:2], 0 * z[:-1:2], z[:-1:2]]),
                np.column_stack([0 * z[1::2], 0 * z[1::2], z[1::2]]),
            ],
            axis=1,
        )
        scene.add_line_segments("/markers/torso_axis", dashes, colors=SINGULARITY_COLOR, thickness=0.004)
        scene.add_label(
            "/markers/torso_axis/label", "torso axis (Eq. 9 singularity)", position=(0, 0, -0.25), font_screen_scale=0.8
        )

    def _add_patient(self) -> None:
        scene = self.server.scene
        center = np.array([self.port[0], self.port[1], self.port[2] - ABDOMEN_RADII[2]])
        skin = meshes.ellipsoid(ABDOMEN_RADII, subdivisions=4)
        keep = skin.vertices[:, 2] > TABLE_TOP - center[2] - 0.02  # the part above the table
        skin.update_faces(np.all(keep[skin.faces], axis=1))
        skin.remove_unreferenced_vertices()
        # Front faces only: from inside, through the scope, the wall above is not drawn.
        scene.add_mesh_simple(
            "/patient/abdomen",
            skin.vertices,
            skin.faces,
            color=(236, 190, 160),
            opacity=0.38,
            side="front",
            position=center,
            cast_shadow=False,
        )
        scene.add_icosphere(
            "/patient/head", radius=0.11, color=(236, 190, 160), position=center + np.array([-0.52, 0, 0.0])
        )
        scene.add_box("/patient/drape", (60, 130, 140), (0.85, 0.5, 0.09), position=center + np.array([0.62, 0, 0.045]))
        scene.add_box(
            "/patient/drape_chest", (60, 130, 140), (0.22, 0.5, 0.2), position=center + np.array([-0.3, 0, 0.05])
        )
        self.cavity = cavity(self.port)  # (the server's scope renderer draws the same meshes)
        self._tissue = []
        for name, mesh, color in self.cavity:
            if color is None:  # the textured floor
                handle = scene.add_mesh_trimesh(f"/patient/{name}", mesh, receive_shadow=True)
            else:
                handle = scene.add_mesh_simple(
                    f"/patient/{name}", mesh.vertices, mesh.faces, color=color, flat_shading=False
                )
            self._tissue.append((handle, mesh))

    def on_tissue_click(self, callback: Callable[[int, tuple[float, float, float]], None]) -> None:
        """Call ``callback(client id, point in {b})`` where a click's ray first meets the tissue."""
        for handle, mesh in self._tissue:

            def clicked(event: viser.SceneNodePointerEvent, mesh: trimesh.Trimesh = mesh) -> None:
                point = meshes.ray_hit(mesh, event.ray_origin, event.ray_direction)
                if point is not None:
                    callback(event.client_id, (float(point[0]), float(point[1]), float(point[2])))

            handle.on_click(clicked)

    def tissue_hit(self, origin: NDArray[np.float64], direction: NDArray[np.float64]) -> NDArray[np.float64] | None:
        """Where a ray first meets the tissue (the cavity's floor and organs), or None."""
        hits = [hit for _, mesh in self._tissue if (hit := meshes.ray_hit(mesh, origin, direction)) is not None]
        return min(hits, key=lambda hit: float(np.linalg.norm(hit - origin)), default=None)

    def _add_arm(self) -> None:
        model = self.robot.model
        for link, mesh in meshes.link_meshes(model, self.robot.urdf).items():
            frame = self.server.scene.add_frame(f"/robot/{link}", show_axes=False)
            self.server.scene.add_mesh_trimesh(f"/robot/{link}/mesh", mesh)
            self._link_frames[link] = (model.getFrameId(link), frame)

    def _add_markers(self) -> None:
        scene = self.server.scene
        g = self.geometry
        scene.add_icosphere("/markers/port", radius=0.006, color=PORT_COLOR, position=self.port)
        self.fulcrum = scene.add_icosphere("/markers/fulcrum", radius=0.0045, color=FULCRUM_COLOR)
        self.fulcrum_label = scene.add_label(
            "/markers/port_label", "", position=self.port + np.array([0.03, 0.0, 0.05]), font_screen_scale=0.8
        )
        self.port_view = PortView(self.server)  # the moving pivot, the wall's push, the estimators
        self.instrument_view = InstrumentView(self.server)  # the second instrument (Follow mode)
        self.axis_line = scene.add_line_segments(
            "/markers/instrument_axis", np.zeros((1, 2, 3)), colors=(250, 200, 60), thickness=0.0015
        )
        # The trocar: a cannula through the abdominal wall and its valve housing, along the scope.
        self.trocar = scene.add_frame("/trocar", show_axes=False)
        scene.add_cylinder(
            "/trocar/cannula", radius=0.0075, height=0.10, color=(170, 175, 185), position=(0, 0, 0.02), opacity=0.85
        )
        scene.add_cylinder("/trocar/housing", radius=0.016, height=0.035, color=(60, 65, 75), position=(0, 0, 0.085))
        # Camera at the 30° tip: the lens, the view cone, the light, the gaze point and frame.
        self.camera = scene.add_frame("/camera", show_axes=False)
        scene.add_cylinder("/camera/lens", radius=g.scope_radius * 0.8, height=0.0015, color=(30, 60, 120))
        scene.add_light_point("/camera/light", color=(255, 245, 230), intensity=0.25, distance=0.4, decay=1.5)
        # The view cone, optical axis and gaze frame are per browser (app.panel.ViewDecorations),
        # so that a browser looking through the scope can hide them.

    # -- live update ------------------------------------------------------------------------

    def update(self, report: TeleopReport) -> None:
        cycle = report.cycle_report
        q = cycle.q
        state = (q.tobytes(), cycle.estimator.lambda_hat, report.instrument)  # (the instrument moves alone)
        if state == self._last_state:
            return  # at rest: nothing to send (and no GIL time taken from the control loop)
        self._last_state = state
        model, data = self.robot.model, self.robot.data
        pin.framesForwardKinematics(model, data, q)
        poses = cycle.kinematics_after.poses
        lambda_hat = cycle.estimator.lambda_hat
        r = poses["r"]
        axis = r[:3, 2]
        fulcrum = cycle.kinematics_after.fulcrum_pose(lambda_hat)[:3, 3]
        pivot = self.port if cycle.plant.pivot is None else cycle.plant.pivot  # the true port, moved or not
        distance = float(np.linalg.norm(fulcrum - pivot))
        with self.server.atomic():
            for frame_id, handle in self._link_frames.values():
                set_pose(handle, data.oMf[frame_id].homogeneous)
            self.fulcrum.position = fulcrum
            self.fulcrum_label.text = f"port ● ↔ fulcrum estimate ● {distance * 1e3:.2f} mm"
            tip = r[:3, 3] - (self.geometry.scope_length - 0.01) * axis  # stops short of the lens
            self.axis_line.points = np.array([[r[:3, 3] + 0.12 * axis, tip]])
            set_pose(self.trocar, meshes.pose_along(axis, pivot))
            self.port_view.update(cycle)
            self.instrument_view.update(report.instrument)
            set_pose(self.camera, poses["c"])
