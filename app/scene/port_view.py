"""The port and the fulcrum estimators in the scene (issue 13, items 1 and 2).

The true pivot (it moves, with a compliant wall), the instrument's push on the wall as an arrow, each
estimator's fulcrum point and the recent axes it is made of. Their rows of the status panel are
app/panel/status.py's, the driver's switch between the port models app/panel/port_switch.py.
"""

from __future__ import annotations

import numpy as np
import viser

from hisar.estimator import EstimatorUpdate
from hisar.simulation import CycleReport

PIVOT_COLOR = (40, 190, 90)  # the true port's green
FORCE_COLOR = (230, 40, 160)
ARROW_M_PER_N = 0.02  # the force arrow: 20 mm per newton
# Per estimator (hisar.estimator.ESTIMATORS): its point's and its axes' colours.
ESTIMATOR_COLORS = {"two-line": (250, 140, 20), "least-squares": (150, 60, 230), "wall-model": (20, 170, 220)}
AXIS_HALF_LENGTH = 0.06  # m of each recent axis drawn either side of the estimate


def estimates(cycle: CycleReport) -> list[EstimatorUpdate]:
    """The estimate the controller reads, then those of the estimators watched alongside."""
    return [cycle.estimator, *(update for _, update in cycle.watched)]


class PortView:
    """The scene nodes of the pivot, the wall force and the estimators (the publisher thread updates them)."""

    def __init__(self, target: viser.ViserServer | viser.ClientHandle) -> None:
        scene = target.scene  # every browser's, or one browser's (app.scene.arm_view)
        self.pivot = scene.add_icosphere("/port_model/pivot", radius=0.0035, color=PIVOT_COLOR, opacity=0.6)
        self.force = scene.add_line_segments(
            "/port_model/wall_force", np.zeros((3, 2, 3)), colors=FORCE_COLOR, thickness=0.003
        )
        self.points = {
            name: scene.add_icosphere(f"/estimators/{name}/point", radius=0.003, color=color)
            for name, color in ESTIMATOR_COLORS.items()
        }
        self.axes = {
            name: scene.add_line_segments(
                f"/estimators/{name}/axes", np.zeros((1, 2, 3)), colors=color, thickness=0.0008
            )
            for name, color in ESTIMATOR_COLORS.items()
        }
        for handle in (*self.points.values(), *self.axes.values()):
            handle.visible = False

        # What was last sent, per node: viser sends every assignment, changed or not.
        self._sent: dict[str, bytes] = {}

    def _changed(self, key: str, *values: np.ndarray) -> bool:
        state = b"".join(np.ascontiguousarray(v, dtype=float).tobytes() for v in values)
        if self._sent.get(key) == state:
            return False
        self._sent[key] = state
        return True

    def update(self, cycle: CycleReport) -> None:
        plant = cycle.plant
        if (
            plant.pivot is not None
            and plant.wall_force is not None
            and self._changed("wall", plant.pivot, plant.wall_force)
        ):
            self.pivot.position = plant.pivot
            self.force.points = _arrow(plant.pivot, ARROW_M_PER_N * plant.wall_force)
        for update in estimates(cycle):
            name, point = update.name, update.point
            if name not in self.points or point is None:
                continue
            if self._changed(f"{name}/point", point):
                self.points[name].position = point
                self.points[name].visible = True
            axes = update.axes
            # The axes change when a sample is taken; they are drawn about where the estimate was then.
            if axes and self._changed(f"{name}/axes", np.array([len(axes)]), axes[-1].point, axes[0].point):
                self.axes[name].points = np.array(
                    [
                        [a.point + (t - AXIS_HALF_LENGTH) * a.direction, a.point + (t + AXIS_HALF_LENGTH) * a.direction]
                        for a in axes
                        for t in [float((point - a.point) @ a.direction)]
                    ]
                )
                self.axes[name].visible = True


def _arrow(start: np.ndarray, vector: np.ndarray) -> np.ndarray:
    """Three segments: the shaft and two barbs (a zero vector draws nothing visible)."""
    end = start + vector
    length = float(np.linalg.norm(vector))
    if length < 1e-9:
        return np.repeat(np.repeat(start[None, None], 2, axis=1), 3, axis=0)
    u = vector / length
    side = np.cross(u, [0.0, 0.0, 1.0])
    side = side / np.linalg.norm(side) if np.linalg.norm(side) > 1e-9 else np.array([1.0, 0.0, 0.0])
    barb = 0.25 * length
    return np.array([[start, end], [end, end - barb * (u + 0.5 * side)], [end, end - barb * (u - 0.5 * side)]])
