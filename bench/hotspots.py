"""Extra section: the cost of each call one control cycle makes, measured one by one (timeit).

Where :mod:`bench.cycle` says which stage is slow, this says which call inside it, and how that
compares with the raw pinocchio, backend and numpy floor underneath. Every call is timed on the
state reached after a few hundred jog cycles of pan, so the figures are those of a moving arm.
"""

from __future__ import annotations

import operator
import timeit
from collections.abc import Callable

import numpy as np
import pinocchio as pin
import qpsolvers

from bench.common import Row
from bench.scenario import make_teleop
from hisar.control.context import ControlContext
from hisar.control.controller import DEFAULT_SOLVER, SOLVER_OPTIONS
from hisar.simulation import fulcrum_point_motion
from hisar.singularity import eq9_measure
from hisar.tasks import TELEOP_SMOOTHING, Mode, build_task
from hisar.transforms import pose_displacement

SECTION = "hotspots"
SETTLE_CYCLES = 400


def _time(fn: Callable[[], object], number: int) -> float:
    """µs per call: the best of five medians-ish (min over repeats, which rejects interruptions)."""
    return min(timeit.repeat(fn, number=number, repeat=5)) / number * 1e6


def run(number: int = 2000) -> tuple[list[Row], str, dict[str, object]]:
    teleop, driver = make_teleop(Mode.TRANSLATE_GAZE)
    for i in range(SETTLE_CYCLES):
        driver.before_cycle(i)
        report = teleop.cycle()
    sim = teleop.sim
    robot, plant, controller = sim.robot, sim.plant, sim.controller
    cycle = report.cycle_report
    kin = sim.kinematics()
    q = plant.q
    increment = report.delta_g_x_d
    task = build_task(Mode.TRANSLATE_GAZE, increment, smoothing=TELEOP_SMOOTHING)
    ctx = ControlContext(kin, sim.estimator.lambda_hat, sim.dt, sim.geometry, previous_dq=cycle.plant.applied_dq)
    terms = (*task.objectives, *task.constraints)
    problem = controller.fill(ctx, terms)
    dq = controller.solve_tableau(problem).dq
    P, c = problem.cost()
    G, h = problem.active_rows()
    qp = qpsolvers.Problem(P, c, -G, -h, lb=problem.lb, ub=problem.ub)
    options = SOLVER_OPTIONS.get(DEFAULT_SOLVER, {})
    model, pin_data = robot.model, robot.data
    a2, b2 = np.ones((2, 7)), np.ones((2, 7))

    def finiteness() -> bool:  # what Controller.solve_tableau checks before solving (the finite case)
        return problem.finite() and all(map(operator.le, problem.lb.tolist(), problem.ub.tolist()))

    cycles = [SETTLE_CYCLES]

    def moving_cycle() -> None:  # the jog kept alive, so that this is a cycle with a QP
        driver.before_cycle(cycles[0])
        cycles[0] += 1
        teleop.cycle()

    def raw_kinematics() -> None:
        pin.computeJointJacobians(model, pin_data, q)
        pin.updateFramePlacements(model, pin_data)

    calls: list[tuple[str, Callable[[], object]]] = [
        ("kinematics: Robot.kinematics", lambda: robot.kinematics(q)),
        ("  pinocchio joint Jacobians + frame placements (floor)", raw_kinematics),
        ("QP build: ControlContext(...)", lambda: ControlContext(kin, 0.1, sim.dt, sim.geometry)),
        ("QP build: Controller.fill(ctx, terms) (the tableau, P and c)", lambda: controller.fill(ctx, terms)),
        ("  Kinematics.fulcrum_jacobian (once per cycle, cached on ctx)", lambda: kin.fulcrum_jacobian(0.1)),
    ]
    for term, (A, b) in zip(terms, problem.views, strict=True):
        calls.append((f"  {type(term).__name__}.fill", lambda t=term, A=A, b=b: t.fill(ctx, A, b)))
    calls += [
        ("QP: Controller.solve_tableau", lambda: controller.solve_tableau(problem)),
        ("  finiteness and bound checks", finiteness),
        (f"  Controller backend call ({DEFAULT_SOLVER})", lambda: controller._backend(problem)),
        (
            f"  for comparison: qpsolvers.solve_problem ({DEFAULT_SOLVER})",
            lambda: qpsolvers.solve_problem(qp, DEFAULT_SOLVER, **options),
        ),
        ("  Tableau.violation", lambda: problem.violation(dq)),
        ("  Tableau.binding", lambda: problem.binding(dq)),
        ("plant: Plant.step (Δq = 0)", lambda: plant.step(np.zeros(7))),
        ("  Plant.solve_passive", lambda: plant.solve_passive(q, (q[3], q[4]))),
        ("    Robot.in_frame(q, 'wrist', port) (an FK pass)", lambda: robot.in_frame(q, "wrist", plant.port)),
        ("  Plant.port_distance", lambda: plant.port_distance()),
        ("    Robot.pose(q, 'r') (another pass)", lambda: robot.pose(q, "r")),
        ("estimator: FulcrumEstimator.update", lambda: sim.estimator.update(kin)),
        ("teleop: build_task (new term objects each cycle)", lambda: build_task(Mode.TRANSLATE_GAZE, increment)),
        ("teleop: pose_displacement", lambda: pose_displacement(cycle.kinematics.poses["g"], kin.poses["g"])),
        ("teleop: fulcrum_point_motion", lambda: fulcrum_point_motion(cycle)),
        ("teleop: eq9_measure", lambda: eq9_measure(q, sim.geometry)),
        ("numpy floor: np.vstack of two 2x7", lambda: np.vstack([a2, b2])),
        ("numpy floor: np.clip of a scalar", lambda: np.clip(0.5, 0.0, 1.0)),
        ("teleop.cycle (for reference; last, as it moves the arm)", moving_cycle),
    ]
    lines, data = [f"{'call (best of 5 repeats)':58s} {'µs':>8s}"], {}
    for name, fn in calls:
        us = _time(fn, number if not name.startswith("teleop.cycle") else max(1, number // 10))
        lines.append(f"{name:58s} {us:8.2f}")
        data[name.strip()] = us
    total = data["teleop.cycle (for reference; last, as it moves the arm)"]
    rows = [Row(SECTION, "teleop.cycle, best case (timeit)", total, "µs", note="per-call table below")]
    return rows, "\n".join(lines), data
