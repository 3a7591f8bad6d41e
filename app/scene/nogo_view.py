"""The no-go regions drawn in the overview: translucent, in every browser's scene (issue 22).

The regions come with each reading of the loop (hisar.control.clearance.ClearanceReading.regions);
the nodes change only when the regions do. The scene is the one the pages render, so a monitor a page
renders itself shows them too; the server's scope renderer draws them itself (hisar.render).
"""

from __future__ import annotations

import numpy as np
import viser

from hisar.nogo import NoGoRegion
from hisar.render import NOGO_COLOR, NOGO_OPACITY
from hisar.teleop import TeleopReport

ROOT = "/nogo"


class NoGoView:
    """The regions' nodes in a scene (the server's: every browser's); :meth:`show` from one thread."""

    def __init__(self, server: viser.ViserServer) -> None:
        self.scene = server.scene
        self.shown: tuple[NoGoRegion, ...] = ()
        self._handles: list[viser.SceneNodeHandle] = []

    def show(self, regions: tuple[NoGoRegion, ...]) -> None:
        """Draw these regions (numbered as the status names them) instead of those drawn."""
        if regions == self.shown:
            return
        for handle in self._handles:
            handle.remove()
        self._handles = []
        for number, region in enumerate(regions, start=1):
            name = f"{ROOT}/{region.shape}_{number}"
            if region.shape == "sphere":
                handle = self.scene.add_icosphere(
                    name, region.size[0], NOGO_COLOR, opacity=NOGO_OPACITY, cast_shadow=False, position=region.centre
                )
            else:
                handle = self.scene.add_box(
                    name,
                    NOGO_COLOR,
                    tuple(2 * np.asarray(region.size)),
                    opacity=NOGO_OPACITY,
                    cast_shadow=False,
                    position=region.centre,
                )
            label = self.scene.add_label(
                f"{ROOT}/label_{number}", region.label(number), font_screen_scale=0.7, position=region.centre
            )
            self._handles += [handle, label]
        self.shown = regions


def regions_of(report: TeleopReport) -> tuple[NoGoRegion, ...]:
    """The no-go regions in force at ``report`` (its clearance reading's)."""
    return report.tissue.regions if report.tissue is not None else ()
