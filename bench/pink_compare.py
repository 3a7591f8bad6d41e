"""Section 2: our whole cycle against pink's ``solve_ik`` on the same model, configurations and solver.

Pink gets what a pink user would write for the same job: a ``FrameTask`` on the camera frame whose
target is the camera pose our controller reached this cycle, a ``PostureTask`` towards home, its
default configuration and velocity limits, ``Configuration.update(q)`` for the kinematics, and the
same piqp settings as ours (``SOLVER_OPTIONS``). Ours and pink's run interleaved cycle by cycle, so a
busy machine slows both alike and the ratio stays meaningful.
"""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin
import qpsolvers

from bench.common import Row, percentile, summary
from bench.scenario import CONTROL_DT, make_teleop
from hisar.control.controller import DEFAULT_SOLVER, SOLVER_OPTIONS
from hisar.tasks import Mode
from hisar.urdf import FRAME_LINKS

SECTION = "pink"
RATIO_TARGET = 0.5
POSTURE_COST = 1e-3
WARMUP = 50  # cycles per mode, not timed


def run(cycles_per_mode: int) -> tuple[list[Row], dict[str, object]]:
    import pink  # the bench-only extra (pin-pink)
    from pink.tasks import FrameTask, PostureTask

    options = SOLVER_OPTIONS.get(DEFAULT_SOLVER, {})
    variants = {f"pink {DEFAULT_SOLVER} (same settings)": (DEFAULT_SOLVER, options)}
    if "daqp" in qpsolvers.available_solvers and DEFAULT_SOLVER != "daqp":
        variants["pink daqp (defaults)"] = ("daqp", {})
    ours: list[float] = []
    pink_times: dict[str, list[float]] = {name: [] for name in variants}
    failures = dict.fromkeys(variants, 0)
    for mode in Mode:
        teleop, driver = make_teleop(mode)
        sim = teleop.sim
        model = sim.robot.model
        configuration = pink.Configuration(model, model.createData(), sim.plant.q)
        camera = FrameTask(FRAME_LINKS["c"], position_cost=1.0, orientation_cost=1.0)
        posture = PostureTask(cost=POSTURE_COST)
        posture.set_target(sim.plant.q)
        for i in range(WARMUP + cycles_per_mode):
            driver.before_cycle(i)
            q = sim.plant.q
            start = time.perf_counter()
            report = teleop.cycle()
            elapsed = time.perf_counter() - start
            target = pin.SE3(report.cycle_report.kinematics_after.poses["c"])
            solver_times: dict[str, float] = {}
            for name, (solver, kwargs) in variants.items():
                start = time.perf_counter()
                configuration.update(q)
                camera.set_target(target)
                try:
                    pink.solve_ik(
                        configuration, [camera, posture], CONTROL_DT, solver=solver, safety_break=False, **kwargs
                    )
                except Exception:  # NoSolutionFound and friends: counted, not fatal
                    failures[name] += 1
                solver_times[name] = time.perf_counter() - start
            if i < WARMUP:
                continue
            ours.append(elapsed)
            for name, t in solver_times.items():
                pink_times[name].append(t)
    ours_us = np.asarray(ours) * 1e6
    rows: list[Row] = [
        Row(SECTION, "ours: teleop.cycle, median", float(np.median(ours_us)), "µs"),
        Row(SECTION, "ours: teleop.cycle, p99", percentile(ours_us, 99), "µs"),
    ]
    data: dict[str, object] = {"cycles": len(ours), "ours_us": summary(ours_us), "pink": {}}
    for name, times in pink_times.items():
        x = np.asarray(times) * 1e6
        ratio = float(np.median(ours_us) / np.median(x))
        main = name.startswith(f"pink {DEFAULT_SOLVER}")
        rows.append(Row(SECTION, f"{name}: solve_ik, median", float(np.median(x)), "µs"))
        rows.append(Row(SECTION, f"{name}: solve_ik, p99", percentile(x, 99), "µs"))
        rows.append(
            Row(
                SECTION,
                f"ratio ours/{name}, medians",
                ratio,
                "",
                RATIO_TARGET if main else None,
                "<=" if main else "",
                f"{failures[name]} pink failures" if failures[name] else "",
            )
        )
        data["pink"][name] = {"us": summary(x), "ratio_medians": ratio, "failures": failures[name]}  # type: ignore[index]
    return rows, data
