"""Helpers for the clearance tests: the scope's exact distance to tissue, asked afresh at every state.

Independent of the clearance's memory (hisar.control.clearance): every obstacle's exact query
(hisar.proximity, checked against trimesh's closest points in tests/test_clearance.py) at the state
the plant is truly in, the segment from the true port on the axis to the lens. It skips only what
the 1-Lipschitz bound proves: an obstacle whose last exact distance, less the scope's motion since,
is still more than FAR beyond the clearance, or, nearer, since it moved less than STEP (so the
minimum it reports is within STEP of the true one).
"""

from __future__ import annotations

import math

from hisar.proximity import Obstacle, Point
from hisar.simulation import Simulation

FAR = 5e-3  # m
STEP = 5e-5  # m


def true_scope(sim: Simulation) -> tuple[Point, Point]:
    """The scope's segment inside the body as the plant truly is: the true port on its axis, the lens."""
    poses = sim.robot.forward(sim.plant.q)
    r, c, lam = poses["r"], poses["c"], sim.plant.lambda_true
    top = tuple((r[:3, 3] - lam * r[:3, 2]).tolist())
    return top, tuple(c[:3, 3].tolist())  # type: ignore[return-value]


class ExactWatch:
    """The nearest exact distance from the scope to each obstacle of a simulation, state after state."""

    def __init__(self, sim: Simulation, tissue_only: bool = True) -> None:
        self.sim = sim
        self.obstacles: list[Obstacle] = [o for o in sim.keep_clear.clearance.obstacles if o.tissue or not tissue_only]
        self._last = [math.inf] * len(self.obstacles)
        self._moved = [math.inf] * len(self.obstacles)
        self._ends: tuple[Point, Point] | None = None
        self.least: tuple[float, str] = (math.inf, "")  # (distance, label) nearest ever
        self.inside: list[str] = []  # what went inside an obstacle's clearance, and where

    def check(self, cycle: int = 0) -> float:
        """Look at the state the simulation is in now; the least margin (distance − clearance) over the obstacles."""
        top, lens = true_scope(self.sim)
        if self._ends is not None:
            a, b = self._ends
            step = max(math.dist(a, top), math.dist(b, lens))
            self._moved = [m + step for m in self._moved]
        self._ends = (top, lens)
        margin = math.inf
        for k, obstacle in enumerate(self.obstacles):
            bound = self._last[k] - self._moved[k] - obstacle.clearance
            if bound > FAR or (bound > 0 and self._moved[k] < STEP):
                margin = min(margin, bound)
                continue
            d = obstacle.nearest(top, lens).distance
            self._last[k], self._moved[k] = d, 0.0
            margin = min(margin, d - obstacle.clearance)
            if d < self.least[0]:
                self.least = (d, obstacle.label)
            if d < obstacle.clearance:
                self.inside.append(f"cycle {cycle}: {d * 1e3:.3f} mm from the {obstacle.label}")
        return margin
