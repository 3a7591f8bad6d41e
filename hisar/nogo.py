"""No-go regions: a sphere or an axis-aligned box in {b} that the scope must not enter.

A driver places one (hisar.commands.AddNoGo: a click on tissue, then a radius); the same constraint
term as the tissue clearance keeps the scope out (hisar.control.clearance), in every mode, going home
or to a stored view and in Follow. The scope's axis keeps its radius from the region, so its surface
never enters. Regions are plain data, recorded with a session (its settings and commands).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, Literal

from hisar import commands as cmd
from hisar.proximity import BoxObstacle, Obstacle, Point, SphereObstacle

SHAPES = ("sphere", "box")
MAX_SIZE = 0.25  # m: a radius or half extent larger than this is not a region inside an abdomen
MIN_SIZE = 1e-3  # m
REACH = 10.0  # m: a centre further than this from {b} is garbage
MAX_REGIONS = 8  # each is a query and maybe a row: a bounded cost per cycle


@dataclass(frozen=True)
class NoGoRegion:
    """A sphere (size: (radius,)) or an axis-aligned box (size: its half extents), in {b}, m."""

    shape: Literal["sphere", "box"]
    centre: Point
    size: tuple[float, ...]

    def __post_init__(self) -> None:
        if self.shape not in SHAPES:
            raise ValueError(f"a no-go region is a {' or a '.join(SHAPES)}, got {self.shape!r}")
        centre = tuple(float(c) for c in self.centre)
        if len(centre) != 3 or not all(math.isfinite(c) and abs(c) <= REACH for c in centre):
            raise ValueError(f"a no-go region's centre is three finite numbers within {REACH:.0f} m (m)")
        size = tuple(float(v) for v in self.size)
        if len(size) != (1 if self.shape == "sphere" else 3):
            what = "(radius,)" if self.shape == "sphere" else "its three half extents"
            raise ValueError(f"a no-go {self.shape}'s size is {what}, got {self.size!r}")
        if not all(MIN_SIZE <= v <= MAX_SIZE for v in size):  # (False for NaN)
            raise ValueError(f"a no-go region's size must be between {MIN_SIZE * 1e3:.0f} and {MAX_SIZE * 1e3:.0f} mm")
        object.__setattr__(self, "centre", centre)
        object.__setattr__(self, "size", size)

    @classmethod
    def of(cls, command: cmd.AddNoGo) -> NoGoRegion:
        return cls(command.shape, command.centre, command.size)

    def label(self, number: int) -> str:
        return f"no-go {self.shape} {number}"

    def obstacle(self, number: int, clearance: float) -> Obstacle:
        """The region as an obstacle whose surface the scope's axis keeps ``clearance`` (m) from."""
        if self.shape == "sphere":
            return SphereObstacle(self.label(number), self.centre, self.size[0], clearance)
        return BoxObstacle(self.label(number), self.centre, self.size, clearance)  # type: ignore[arg-type]

    def to_json(self) -> dict[str, Any]:
        return {"shape": self.shape, "centre": list(self.centre), "size": list(self.size)}

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> NoGoRegion:
        return cls(data["shape"], tuple(data["centre"]), tuple(data["size"]))
