"""The 3D scene: the operating room, the arm from the URDF, and the live markers of the controller.

Static nodes are added once, for every browser. The moving ones (app.scene.arm_view) are in each browser's
own scene, at its own rate (:meth:`SceneView.arm_view`, :meth:`SceneView.frame`), or shared by all.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import pinocchio as pin
import viser
from numpy.typing import NDArray

from app.scene import meshes
from app.scene.arm_view import ArmFrame, ArmView, arm_frame
from app.scene.nogo_view import NoGoView, regions_of
from hisar.anatomy import Anatomy, load_anatomy
from hisar.geometry import Geometry
from hisar.keep_clear import DEFAULT_ANATOMY, NO_ANATOMY
from hisar.render import cavity
from hisar.robot import Robot
from hisar.teleop import TeleopReport

# Where the patient lies (see hisar.geometry: the port is the apex of the abdomen, whose meshes are
# hisar.anatomy's; these place the head and the drapes around it).
ABDOMEN_RADII = (0.30, 0.18, 0.22)  # m, x (head-foot), y (left-right), z (up)
TABLE_TOP = -1.03  # m in {b}
FLOOR = -1.95  # m in {b}

PORT_COLOR = (40, 190, 90)
SINGULARITY_COLOR = (220, 50, 50)


def drawn_anatomy(settings: dict[str, Any]) -> Anatomy | None:
    """The patient a loop keeps clear of (its settings' anatomy folder), to draw; None: the default one
    (also drawn for a loop without a patient, or a session recorded before the anatomy was data)."""
    folder = (settings.get("clearance") or {}).get("anatomy")
    return None if folder in (None, DEFAULT_ANATOMY, NO_ANATOMY) else load_anatomy(folder)


Point = tuple[float, float, float]  # in {b}, m: what a click centres (hisar.commands.CentreOn)


class SceneView:
    """Owns the scene nodes; only the publisher thread calls :meth:`update`."""

    def __init__(
        self,
        server: viser.ViserServer,
        geometry: Geometry,
        port: NDArray[np.float64],
        shared_arm: bool = True,
        anatomy: Anatomy | None = None,
    ) -> None:
        """The room and the patient (``anatomy``, the default one if None, placed at ``port``) in ``server``."""
        self.server = server
        self.anatomy = (anatomy or load_anatomy()).placed_at(port)
        # The publisher's own model: pinocchio data must not be shared with the control loop.
        self.robot = Robot(geometry)
        self.geometry = geometry
        self.port = np.asarray(port, dtype=float)
        self.link_meshes = meshes.link_meshes(self.robot.model, self.robot.urdf)
        self._link_ids = {link: self.robot.model.getFrameId(link) for link in self.link_meshes}
        self._frame: ArmFrame | None = None
        with server.atomic():
            self._add_room()
            self._add_patient()
            self._add_markers()
        self.no_go = NoGoView(server)  # the driver's no-go regions, translucent (issue 22)
        # The arm for every browser at once; or none, and each browser has its own (app.panel.controls).
        self.arm = self.arm_view(server) if shared_arm else None

    # -- static scene -----------------------------------------------------------------------

    def _add_room(self) -> None:
        scene = self.server.scene
        scene.set_up_direction("+z")
        # Shadows off by default: the key light's three shadow cascades draw the scene three more times
        # a frame, which in software WebGL (hospital PCs, VMs, remote desktops) is most of a core. Each
        # browser may turn them on (app.panel.camera: "Shadows").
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
        scene.add_icosphere(
            "/patient/head", radius=0.11, color=(236, 190, 160), position=center + np.array([-0.52, 0, 0.0])
        )
        scene.add_box("/patient/drape", (60, 130, 140), (0.85, 0.5, 0.09), position=center + np.array([0.62, 0, 0.045]))
        scene.add_box(
            "/patient/drape_chest", (60, 130, 140), (0.22, 0.5, 0.2), position=center + np.array([-0.3, 0, 0.05])
        )
        self.cavity = cavity(self.port, self.anatomy)  # (the server's scope renderer draws the same meshes)
        self._tissue = []
        for part in self.anatomy.parts:
            name, mesh = f"/patient/{part.name}", part.mesh
            if part.opacity < 1.0:  # the abdominal wall: seen through, and from inside not at all
                color = part.color or (200, 200, 200)  # (a translucent mesh is drawn in one colour)
                scene.add_mesh_simple(
                    name, mesh.vertices, mesh.faces, color=color, opacity=part.opacity, side="front", cast_shadow=False
                )
                continue
            if part.textured:  # the cavity floor
                handle = scene.add_mesh_trimesh(name, mesh, receive_shadow=True)
            else:
                handle = scene.add_mesh_simple(name, mesh.vertices, mesh.faces, color=part.color, flat_shading=False)
            self._tissue.append((handle, mesh))

    def on_tissue_click(self, callback: Callable[[int, Point], None]) -> None:
        """Call ``callback(client id, point in {b})`` where a click's ray first meets the tissue."""

        def clicked(event: viser.SceneNodePointerEvent) -> None:
            point = self.tissue_hit(np.asarray(event.ray_origin), np.asarray(event.ray_direction))
            if point is not None:
                callback(event.client_id, point)

        for handle, _ in self._tissue:
            handle.on_click(clicked)

    def tissue_hit(self, origin: NDArray[np.float64], direction: NDArray[np.float64]) -> Point | None:
        """Where a ray first meets the tissue (the cavity's floor and organs), or None."""
        hits = [hit for _, mesh in self._tissue if (hit := meshes.ray_hit(mesh, origin, direction)) is not None]
        if not hits:
            return None
        x, y, z = min(hits, key=lambda hit: float(np.linalg.norm(hit - origin)))
        return float(x), float(y), float(z)

    def _add_markers(self) -> None:
        self.server.scene.add_icosphere("/markers/port", radius=0.006, color=PORT_COLOR, position=self.port)

    # -- the moving part --------------------------------------------------------------------

    def arm_view(self, target: viser.ViserServer | viser.ClientHandle) -> ArmView:
        """The arm and the live markers in ``target``'s scene (one browser's, or every browser's)."""
        return ArmView(target, self.link_meshes, self.geometry, self.port)

    def frame(self, report: TeleopReport) -> ArmFrame:
        """What the moving nodes show for this report (computed once per state, for every view)."""
        cycle = report.cycle_report
        state = (cycle.q.tobytes(), cycle.estimator.lambda_hat, report.instrument)  # (the instrument moves alone)
        if self._frame is None or self._frame.state != state:
            model, data = self.robot.model, self.robot.data
            pin.framesForwardKinematics(model, data, cycle.q)
            links = {link: data.oMf[frame_id].homogeneous.copy() for link, frame_id in self._link_ids.items()}
            self._frame = arm_frame(cycle, report.instrument, links, self.geometry, self.port)
        return self._frame

    def update(self, report: TeleopReport) -> None:
        """Move the shared arm (a scene without browsers of their own: the exporter's)."""
        if self.arm is not None:
            self.arm.show(self.frame(report))
        self.no_go.show(regions_of(report))
