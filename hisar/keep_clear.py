"""What the scope keeps clear of: the anatomy's tissue at d_min, and the driver's no-go regions.

One per simulation: it turns them into the obstacles of its :class:`~hisar.control.clearance.Clearance`
(which slows every cycle's answer near them), applies the no-go commands (hisar.commands.AddNoGo, ClearNoGo)
and says what a session must record to replay them (:meth:`KeepClear.settings`).
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

import coal
import numpy as np
from numpy.typing import ArrayLike

from hisar import commands as cmd
from hisar.anatomy import Anatomy, load_anatomy
from hisar.control.clearance import Clearance, ClearanceReading
from hisar.control.tableau import Binding
from hisar.geometry import Geometry
from hisar.nogo import MAX_REGIONS, NoGoRegion
from hisar.proximity import MeshObstacle, Obstacle, mesh_bvh
from hisar.robot import Kinematics

# m: the lens and the shaft stay this far from tissue (hisar-demo --tissue-clearance-mm)
DEFAULT_TISSUE_CLEARANCE = 0.010
DEFAULT_ANATOMY = "default"  # assets/anatomy (hisar-demo --anatomy DIR for another)
NO_ANATOMY = "none"


def _tissue(anatomy: str, port: tuple[float, float, float]) -> tuple[tuple[str, coal.BVHModelOBBRSS, bool], ...]:
    """(label, hierarchy, shaft) of each tissue mesh of an anatomy placed at ``port``."""
    return _hierarchies(load_anatomy(None if anatomy == DEFAULT_ANATOMY else anatomy), port)


@functools.lru_cache(maxsize=8)
def _hierarchies(
    anatomy: Anatomy, port: tuple[float, float, float]
) -> tuple[tuple[str, coal.BVHModelOBBRSS, bool], ...]:
    """Built once per anatomy read and port (hisar.anatomy reads a folder again when its manifest changes)."""
    placed = anatomy.placed_at(port)
    return tuple((part.label, mesh_bvh(part.mesh), part.shaft) for part in placed.tissue)


class KeepClear:
    """The tissue clearance and the no-go regions of one simulation, kept by its ``clearance``."""

    def __init__(
        self,
        geometry: Geometry,
        port: ArrayLike,
        anatomy: str = DEFAULT_ANATOMY,
        tissue_clearance: float | None = DEFAULT_TISSUE_CLEARANCE,
    ) -> None:
        """For ``geometry``'s scope, in a patient whose trocar is at ``port`` (m, in {b}: the anatomy goes there)."""
        self.port: tuple[float, float, float] = tuple(float(v) for v in np.asarray(port, dtype=float))  # type: ignore[assignment]
        self.scope_radius = geometry.scope_radius  # m: a no-go region's clearance (the scope's surface stays out)
        x, y, z = geometry.r_T_c[:3, 3].tolist()  # the lens in {r}: R(z, θ7) turns the camera about its own origin
        self.clearance = Clearance(lens_in_r=(x, y, z))
        self.regions: tuple[NoGoRegion, ...] = ()
        self.configure(anatomy, tissue_clearance)

    def configure(self, anatomy: str, tissue_clearance: float | None) -> None:
        """Keep ``tissue_clearance`` (m; None: none) from the tissue of ``anatomy`` (a folder, DEFAULT_ANATOMY or
        NO_ANATOMY). Raises hisar.anatomy.AnatomyError for a folder that cannot be read."""
        if tissue_clearance is not None and not (np.isfinite(tissue_clearance) and 0 < tissue_clearance <= 0.1):
            raise ValueError(f"the tissue clearance must be in (0, 100] mm, got {tissue_clearance * 1e3:g} mm")
        if anatomy not in (DEFAULT_ANATOMY, NO_ANATOMY):
            anatomy = str(Path(anatomy).resolve())  # (as a session records it: wherever the replay runs)
        self.anatomy, self.tissue_clearance = anatomy, tissue_clearance
        tissue = () if anatomy == NO_ANATOMY or tissue_clearance is None else _tissue(anatomy, self.port)
        self._tissue: tuple[Obstacle, ...] = tuple(
            MeshObstacle(label, bvh, tissue_clearance, shaft)  # type: ignore[arg-type]
            for label, bvh, shaft in tissue
        )
        self._update()

    def _update(self) -> None:
        regions = tuple(r.obstacle(i, self.scope_radius) for i, r in enumerate(self.regions, start=1))
        self.clearance.set_obstacles((*self._tissue, *regions))

    # -- commands ---------------------------------------------------------------------------------

    def command(self, command: cmd.AddNoGo | cmd.ClearNoGo, kinematics: Kinematics, lambda_hat: float) -> str | None:
        """Apply a no-go command; why it was refused, or None. Malformed values raise ValueError."""
        if isinstance(command, cmd.ClearNoGo):
            if command.number is None:
                self.regions = ()
            elif isinstance(command.number, int) and 1 <= command.number <= len(self.regions):
                self.regions = self.regions[: command.number - 1] + self.regions[command.number :]
            else:
                return f"there is no no-go region {command.number} (there are {len(self.regions)})"
            self._update()
            return None
        region = NoGoRegion.of(command)
        if len(self.regions) >= MAX_REGIONS:
            return f"at most {MAX_REGIONS} no-go regions: clear one first"
        obstacle = region.obstacle(len(self.regions) + 1, self.scope_radius)
        top, lens = self.clearance.scope(kinematics, lambda_hat)
        if obstacle.nearest(top, lens).distance <= obstacle.clearance:
            return (
                f"the scope is in that {region.shape} (or within {self.scope_radius * 1e3:.0f} mm of it): "
                "move it away first, or make the region smaller"
            )
        self.regions = (*self.regions, region)
        self._update()
        return None

    # -- sessions -----------------------------------------------------------------------------------

    def settings(self) -> dict[str, Any]:
        """What a replay must start from (JSON-ready)."""
        return {
            "anatomy": self.anatomy,
            "tissue_clearance": self.tissue_clearance,
            "no_go": [r.to_json() for r in self.regions],
        }

    def apply_settings(self, settings: dict[str, Any] | None) -> None:
        """Start from recorded settings; None (a session recorded before the clearance) keeps nothing clear."""
        settings = settings or {"anatomy": NO_ANATOMY, "tissue_clearance": None, "no_go": []}
        self.regions = tuple(NoGoRegion.from_json(r) for r in settings["no_go"])
        clearance = settings["tissue_clearance"]
        self.configure(str(settings["anatomy"]), None if clearance is None else float(clearance))

    def reading(self, kinematics: Kinematics, lambda_hat: float, binding: tuple[Binding, ...] = ()) -> ClearanceReading:
        """The nearest tissue at this state and what the clearance did (``binding``: the cycle's QP answer's)."""
        reading = self.clearance.reading(kinematics, lambda_hat, binding)
        return reading._replace(regions=self.regions) if self.regions else reading
