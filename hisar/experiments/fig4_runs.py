"""One run of a Figure 4 task: the caption's increments, out and back, commanded against actual.

``run_task`` is what hisar.experiments.fig4 plots and checks, and what its low-weight sweep
(hisar.experiments.fig4_sweep) repeats at each L; the docstring of fig4 says how a run goes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np
from numpy.typing import ArrayLike, NDArray

from hisar.simulation import Simulation, fulcrum_point_motion
from hisar.tasks import GAZE_DISTANCE, L, Mode, ViewTask, build_task
from hisar.transforms import make_pose, pose_displacement, rotation_from_vector
from hisar.weights import PAPER_WEIGHTS

MM, RAD = 1e-3, 1.0
# The caption's Δx_d per step (SI), in each mode's frame (ModeSpec.frame: the camera's for zoom-gaze).
CAPTION_INCREMENTS: dict[Mode, NDArray[np.float64]] = {
    Mode.TRANSLATE_GAZE: np.array([MM, MM, 0, 0, 0, 0]),
    Mode.ZOOM_GAZE: np.array([0, 0, MM, 0, 0, 0]),
    Mode.ROTATE_VIEW: np.array([0, 0, 0, 0, 0, 0.01 * RAD]),
    Mode.PIVOT_GAZE: np.array([0, 0, 0, 0.01 * RAD, 0.01 * RAD, 0]),
}
DEFAULT_STEPS = 40
DEFAULT_DT = 0.05  # s per iteration: the joint velocity limits allow the caption's increments


@dataclass
class TaskRun:
    """One task's trajectory, row per step (row 0 is the start)."""

    mode: Mode
    des: list[NDArray[np.float64]] = field(default_factory=list)
    act: list[NDArray[np.float64]] = field(default_factory=list)
    cmd: list[NDArray[np.float64]] = field(default_factory=list)
    step: list[NDArray[np.float64]] = field(default_factory=list)
    fulcrum: list[NDArray[np.float64]] = field(default_factory=list)
    axis_turn: list[float] = field(default_factory=list)
    port_distance: list[float] = field(default_factory=list)
    lambda_est: list[float] = field(default_factory=list)
    lambda_true: list[float] = field(default_factory=list)
    qp_status: list[str] = field(default_factory=list)

    def arrays(self) -> dict[str, NDArray[np.float64]]:
        return {
            "des": np.array(self.des),
            "act": np.array(self.act),
            "fulcrum": np.array(self.fulcrum),
            "port_distance": np.array(self.port_distance),
        }


def view_task(mode: Mode, command: ArrayLike, low_weight: float = L, gaze_distance: float = GAZE_DISTANCE) -> ViewTask:
    """The Appendix I task for one step, with the weight L = ``low_weight`` wherever Appendix I has
    it (the task-frame rows and w_j = [L ... L]): the one thing Fig. 4's runs vary."""
    return build_task(mode, command, gaze_distance=gaze_distance, weights=replace(PAPER_WEIGHTS, L=low_weight))


def _axis_turn(before: NDArray[np.float64], after: NDArray[np.float64]) -> float:
    """The angle between two instrument axes (the z columns of {r}), rad."""
    return math.atan2(float(np.linalg.norm(np.cross(before, after))), float(before @ after))


def run_task(
    mode: Mode, steps: int, dt: float, lambda_error: float, open_loop: bool, solver: str, low_weight: float = L
) -> TaskRun:
    sim = Simulation(dt=dt, lambda_error=lambda_error, solver=solver)
    spec, gaze_distance = mode.spec, sim.geometry.gaze_distance
    increment = CAPTION_INCREMENTS[mode]
    # The commanded motion of the gaze frame (zoom's is the camera's, reversed: Appendix I).
    gaze_increment = spec.to_gaze(increment, gaze_distance)
    run = TaskRun(mode)
    kin = sim.kinematics()
    g0 = kin.poses["g"]
    T_des = g0.copy()
    fulcrum = np.zeros(3)

    def record(status: str, wanted_g: NDArray[np.float64], before: NDArray[np.float64], turn: float) -> None:
        pose = sim.kinematics().poses["g"]
        run.des.append(pose_displacement(g0, T_des))
        run.act.append(pose_displacement(g0, pose))
        run.cmd.append(wanted_g)
        run.step.append(pose_displacement(before, pose))
        run.fulcrum.append(fulcrum.copy())
        run.axis_turn.append(turn)
        run.port_distance.append(sim.plant.port_distance())
        run.lambda_est.append(sim.estimator.lambda_hat)
        run.lambda_true.append(sim.plant.lambda_true)
        run.qp_status.append(status)

    record("ok", np.zeros(6), g0, 0.0)
    for k in range(steps):
        sign = 1.0 if k < steps // 2 else -1.0
        step_g = sign * gaze_increment
        T_des = T_des @ make_pose(rotation_from_vector(step_g[3:]), step_g[:3])
        before = sim.kinematics()
        if open_loop:
            wanted_g = step_g
            task = view_task(mode, sign * increment, low_weight, gaze_distance)
        else:
            wanted_g = pose_displacement(before.poses["g"], T_des)
            task = view_task(mode, spec.from_gaze(wanted_g, gaze_distance), low_weight, gaze_distance)
        report = sim.step(task)
        fulcrum += fulcrum_point_motion(report)  # Fig. 4's dashed lines
        turn = _axis_turn(before.axis_direction, report.kinematics_after.axis_direction)
        status = report.qp.status if report.plant.status == "ok" else f"plant_{report.plant.status}"
        record(status, wanted_g, before.poses["g"], turn)
    return run
