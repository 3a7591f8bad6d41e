"""The port and the fulcrum estimators in the scene and the status panel (issue 13, items 1 and 2).

The true pivot (it moves, with a compliant wall), the instrument's push on the wall as an arrow, each
estimator's fulcrum point and the recent axes it is made of; their rows of the status panel; and the
driver's switch between the port models.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import viser

from hisar import commands as cmd
from hisar.estimator import EstimatorUpdate
from hisar.port import PORT_MODELS
from hisar.simulation import CycleReport

PIVOT_COLOR = (40, 190, 90)  # the true port's green
FORCE_COLOR = (230, 40, 160)
ARROW_M_PER_N = 0.02  # the force arrow: 20 mm per newton
# Per estimator (hisar.estimator.ESTIMATORS): its point's and its axes' colours.
ESTIMATOR_COLORS = {"two-line": (250, 140, 20), "least-squares": (150, 60, 230), "wall-model": (20, 170, 220)}
AXIS_HALF_LENGTH = 0.06  # m of each recent axis drawn either side of the estimate


def _estimates(cycle: CycleReport) -> list[EstimatorUpdate]:
    """The estimate the controller reads, then those of the estimators watched alongside."""
    return [cycle.estimator, *(update for _, update in cycle.watched)]


class PortView:
    """The scene nodes of the pivot, the wall force and the estimators (the publisher thread updates them)."""

    def __init__(self, target: viser.ViserServer | viser.ClientHandle) -> None:
        scene = target.scene  # every browser's, or one browser's (app.arm_view)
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
        for update in _estimates(cycle):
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


def status_rows(cycle: CycleReport) -> list[str]:
    """The status panel's rows: the port model and its push, each estimator's error against the true λ."""
    plant = cycle.plant
    force = float(np.linalg.norm(plant.wall_force)) if plant.wall_force is not None else 0.0
    port = "a fixed point" if plant.port_model == "ideal" else f"pushed with {force:.2f} N"
    lam = plant.lambda_true
    errors = " · ".join(f"{u.name} {abs(u.lambda_hat - lam) * 1e3:.2f} mm" for u in _estimates(cycle))
    return [f"| port ({plant.port_model}) | {port} |", f"| λ̂ errors | {errors} |"]


PORT_HINT = (
    "The simulated patient's port, which the controller never reads: ideal, a fixed point (the paper's "
    "model); compliant, an abdominal wall the instrument drags. The new port starts where the pivot is, at rest."
)


class PortSwitch:
    """One browser's "Port: ideal | compliant" dropdown: the driver's, sent as a :class:`SetPortModel`.

    ``submit`` hands a command to the input seam and says whether it passed (only the driver's do).
    The dropdown follows the model in force, as the cycle reports give it (another browser may switch).
    """

    def __init__(self, gui: viser.GuiApi, submit: Callable[[cmd.Command], bool], model: str) -> None:
        self._submit = submit
        self._in_force = model  # as last reported
        self.dropdown = gui.add_dropdown("Port", PORT_MODELS, initial_value=model, hint=PORT_HINT)
        self.dropdown.on_update(self._chosen)

    def _chosen(self, event: viser.GuiEvent) -> None:
        if event.client is None:
            return  # our own update (following the model in force)
        model = self.dropdown.value
        if model == self._in_force or self._submit(cmd.SetPortModel(model)):
            return
        self.dropdown.value = self._in_force  # refused: show what is in force

    def enable(self, driving: bool) -> None:
        self.dropdown.disabled = not driving

    def show(self, cycle: CycleReport) -> None:
        """Follow a change of the model in force (only a change: a choice on its way is not undone)."""
        model = cycle.plant.port_model
        if model != self._in_force:
            self._in_force = model
            self.dropdown.value = model
