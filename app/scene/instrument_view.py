"""The second instrument in the scene (issue 13, item 4): its shaft through its own port to its tip.

A thin cylinder of fixed length that ends at the tip, along the line from the instrument's port
(hisar.follow.Instrument), a trocar ring at the port and a marker on the tip; hidden while the run has
no second instrument. The publisher thread updates it from the loop's report.
"""

from __future__ import annotations

import numpy as np
import viser

from app.scene.meshes import set_pose
from hisar.follow import Instrument
from hisar.render import SHAFT_COLOR, SHAFT_LENGTH, SHAFT_RADIUS, TIP_COLOR
from hisar.transforms import pose_along


class InstrumentView:
    """The scene nodes of the second instrument."""

    def __init__(self, target: viser.ViserServer | viser.ClientHandle) -> None:
        scene = target.scene  # every browser's, or one browser's (app.scene.arm_view)
        # The frame sits at the tip, its z axis back along the shaft towards (and past) the port.
        self.frame = scene.add_frame("/instrument2", show_axes=False, visible=False)
        scene.add_cylinder(
            "/instrument2/shaft",
            radius=SHAFT_RADIUS,
            height=SHAFT_LENGTH,
            color=SHAFT_COLOR,
            position=(0.0, 0.0, SHAFT_LENGTH / 2),
        )
        scene.add_icosphere("/instrument2/tip", radius=0.004, color=TIP_COLOR)
        self.port = scene.add_cylinder(
            "/instrument2_port", radius=0.007, height=0.03, color=(60, 65, 75), opacity=0.85, visible=False
        )
        self._sent: Instrument | None = None

    def update(self, instrument: Instrument | None) -> None:
        if instrument == self._sent:
            return
        self.frame.visible = self.port.visible = instrument is not None
        if instrument is not None:
            back = -instrument.direction
            set_pose(self.frame, pose_along(back, np.array(instrument.tip)))
            set_pose(self.port, pose_along(back, np.array(instrument.port)))
        self._sent = instrument  # last: what was sent is on the nodes
