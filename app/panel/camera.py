"""One browser's Camera folder and its surgeon's view (the main view through the scope, pinned to it).

The folder's switches change only this browser's view, so the gate opens them to watchers too. The
surgeon's view keeps the overview camera to come back to, and pins the browser's camera to the scope
(app/scene/camera_pin.py: viser's own camera keys and drags are undone); outside it, a held jog key
pins the camera where it is, because viser's camera keys overlap ours.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import viser

from app.monitor.picture import View, look_at_pose
from app.panel.resolution import RESOLUTION_LINKS, auto_resolution_html
from app.scene.camera_pin import CameraPin
from hisar.geometry import Geometry
from hisar.teleop import TeleopReport
from hisar.transforms import quat_wxyz

KEY_CAMERA_SETTLE_S = 5.0  # after a jog key's release, the camera stays held until the page reports it back, or this
NEAR_M = 0.002  # the surgeon's view's near plane: the default would clip tissue close to the lens


class CameraFolder:
    """The "Camera" folder: the surgeon's view, the scope monitor, shadows, a light overview."""

    def __init__(
        self,
        client: viser.ClientHandle,
        on_surgeon: Callable[[bool], None],
        on_monitor: Callable[[bool], None],
        on_light: Callable[[bool], None],
    ) -> None:
        gui = client.gui
        with gui.add_folder("Camera", order=2):
            self.surgeon = gui.add_checkbox("Surgeon's view (through the scope)", initial_value=False)
            self.surgeon.on_update(self._surgeon_toggled)
            self._on_surgeon = on_surgeon
            self.monitor_on = gui.add_checkbox(
                "Scope monitor", initial_value=True, hint="The image through the scope, in a panel of its own"
            )
            self.shadows = gui.add_checkbox(
                "Shadows", initial_value=False, hint="A depth cue; costly where the browser renders WebGL in software"
            )
            self.shadows.on_update(
                lambda _: client.scene.configure_default_lights(enabled=True, cast_shadow=bool(self.shadows.value))
            )
            self.light_overview = gui.add_checkbox(
                "Light overview",
                initial_value=False,
                hint="The arm moves once a second in the overview (at rest, where it stopped): a browser without "
                "a GPU then has the time to show the scope monitor's pictures as they come",
            )
            self.light_overview.on_update(lambda _: on_light(bool(self.light_overview.value)))
            gui.add_markdown(RESOLUTION_LINKS)
            self.monitor_on.on_update(lambda _: on_monitor(bool(self.monitor_on.value)))
        gui.add_html(auto_resolution_html())  # outside the folder: it acts folded or not

    def _surgeon_toggled(self, event: viser.GuiEvent) -> None:
        if event.client is not None:  # (a change made by the server, as the monitor's swap, is not one)
            self._on_surgeon(bool(self.surgeon.value))

    @property
    def handles(self) -> tuple[viser.GuiCheckboxHandle, ...]:
        return (self.surgeon, self.monitor_on, self.shadows, self.light_overview)


@dataclass
class SavedCamera:
    position: np.ndarray
    look_at: np.ndarray
    up: np.ndarray
    fov: float


class SurgeonView:
    """One browser's main camera: the overview it chose, or the scope's, pinned (``on``)."""

    def __init__(self, client: viser.ClientHandle, geometry: Geometry) -> None:
        self.client = client
        self.geometry = geometry
        self.on = False
        self.saved: SavedCamera | None = None  # the overview camera, to come back to
        self.pin = CameraPin(client)  # the surgeon's view: viser's own camera moves are undone

    def enter(self, report: TeleopReport | None) -> None:
        """The main view onto the scope: the overview kept, the camera pinned at rest too."""
        camera = self.client.camera
        self.saved = SavedCamera(
            np.array(camera.position), np.array(camera.look_at), np.array(camera.up_direction), camera.fov
        )
        self.on = True
        camera.near = NEAR_M
        camera.fov = self.geometry.angle_of_view
        if report is not None:  # pinned at rest too, from this moment (the publisher keeps it on c)
            self.follow(report.cycle_report.kinematics_after.poses["c"])

    def leave(self) -> None:
        """Back to the overview camera as it was."""
        self.on = False
        self.pin.release()
        saved = self.saved
        if saved is not None:
            camera = self.client.camera
            with self.client.atomic():
                camera.position = saved.position
                camera.look_at = saved.look_at  # after position: the position setter moves look_at
                camera.up_direction = saved.up
                camera.fov = saved.fov

    def follow(self, c: np.ndarray) -> None:
        """The camera on the scope's pose c (both OpenCV: +z forward, +y down)."""
        self.pin.hold(c[:3, 3], quat_wxyz(c[:3, :3]))

    def key_held(self, held: bool) -> None:
        """A jog key went down or up: viser's camera keys overlap ours, so the camera stays put meanwhile."""
        if self.on:
            return  # pinned to the scope already
        if held:
            self.pin.hold_here()
        else:
            self.pin.release(settle_s=KEY_CAMERA_SETTLE_S)

    def monitor_view(self, c: np.ndarray) -> View:
        """What the scope monitor shows: the scope's view; swapped (the surgeon's view in the main view),
        the overview camera."""
        saved = self.saved
        if self.on and saved is not None:
            return View(look_at_pose(saved.position, saved.look_at, saved.up), saved.fov, scope=False)
        return View(c, self.geometry.angle_of_view, scope=True)
