"""Section 1: where one control cycle's time goes, per view task.

:class:`TimedSimulation` reproduces :meth:`hisar.simulation.Simulation.step` line for line with a
clock read between the stages (``Controller.solve`` is ``fill`` + ``solve_tableau``, so the QP is
split the same way). :func:`check_reproduction` runs it beside the real ``Simulation`` and fails if
their trajectories differ, so a change to ``Simulation.step`` cannot silently make these figures
measure something else. The headline "whole cycle" comes from a separate, uninstrumented run of the
real classes.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from bench.common import Row, percentile, summary
from bench.scenario import CONTROL_DT, make_teleop
from hisar.control.context import ControlContext
from hisar.control.controller import QP_OK, QPResult
from hisar.simulation import CycleReport, Simulation
from hisar.tasks import Mode, ViewTask

SECTION = "cycle"
STAGES = (
    "kinematics + Jacobians",
    "QP build (terms -> E,f,G,h)",
    "QP glue (checks, P and c, bounds, residual)",
    "QP solve (the backend call: daqp.solve)",
    "plant (passive wrist)",
    "estimator",
    "sim.step (sum of the above + context)",
    "teleop.cycle (what the loop runs)",
)
WARMUP_CYCLES = 200
PERIOD_US = CONTROL_DT * 1e6


@dataclass
class StageClock:
    """Per-cycle stage durations (s), appended by :class:`TimedSimulation`."""

    times: dict[str, list[float]] = field(default_factory=lambda: {s: [] for s in STAGES})
    enabled: bool = True

    def add(self, stage: str, seconds: float) -> None:
        if self.enabled:
            self.times[stage].append(seconds)


class TimedSimulation(Simulation):
    """``Simulation`` whose ``step`` is the same code with the stages timed."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.clock = StageClock()

    def step(self, task: ViewTask | None) -> CycleReport:
        clock, add = time.perf_counter, self.clock.add
        t0 = clock()
        kinematics = self._kinematics
        ctx = ControlContext(
            kinematics, self.estimator.lambda_hat, self.dt, self.geometry, previous_dq=self._previous_dq
        )
        if task is None:  # holding still: no QP
            t1 = clock()
            qp = QPResult(np.zeros(len(kinematics.q)), QP_OK, 0.0, 0.0, "holding still")
        else:
            tableau = self.controller.fill(ctx, (*task.objectives, *task.constraints))
            t1 = clock()
            qp = self.controller.solve_tableau(tableau)
        t2 = clock()
        plant_step = self.plant.step(qp.dq)
        self._previous_dq = plant_step.applied_dq
        t3 = clock()
        self._kinematics = self.robot.kinematics(self.plant.q)
        t4 = clock()
        estimate = self.estimator.update(self._kinematics)
        t5 = clock()
        add(STAGES[0], t4 - t3)
        add(STAGES[1], t1 - t0)
        add(STAGES[2], (t2 - t1) - qp.solve_time)
        add(STAGES[3], qp.solve_time)
        add(STAGES[4], t3 - t2)
        add(STAGES[5], t5 - t4)
        add(STAGES[6], t5 - t0)
        return CycleReport(kinematics, ctx, qp, plant_step, estimate, self._kinematics)


@dataclass
class ModeTrace:
    """What one mode's timed run visited, for the pink comparison."""

    mode: Mode
    q: NDArray[np.float64]  # (n, 7) joint state at the start of each cycle
    camera_after: NDArray[np.float64]  # (n, 4, 4) camera pose the cycle reached
    stage_times: dict[str, NDArray[np.float64]]  # s
    plain_cycle: NDArray[np.float64]  # s, teleop.cycle of the uninstrumented run
    qp_not_ok: int
    max_fulcrum_xy: float  # m, plant-measured, per cycle
    max_port_distance: float  # m


def check_reproduction(cycles: int = 300) -> str | None:
    """None if TimedSimulation follows Simulation exactly in every mode, else what differed."""
    for mode in Mode:
        trajectories = []
        for sim in (Simulation(dt=CONTROL_DT), TimedSimulation(dt=CONTROL_DT)):
            teleop, driver = make_teleop(mode, sim=sim)
            qs = []
            for i in range(cycles):
                driver.before_cycle(i)
                qs.append(teleop.cycle().cycle_report.q)
            trajectories.append(np.array(qs))
        if not np.array_equal(trajectories[0], trajectories[1]):
            worst = float(np.max(np.abs(trajectories[0] - trajectories[1])))
            return f"{mode.value}: TimedSimulation differs from Simulation.step by {worst:.2e} rad"
    return None


def run_mode(mode: Mode, cycles: int) -> ModeTrace:
    # Uninstrumented: the real classes, timing only teleop.cycle().
    teleop, driver = make_teleop(mode)
    plain = np.empty(cycles)
    for i in range(WARMUP_CYCLES + cycles):
        driver.before_cycle(i)
        start = time.perf_counter()
        teleop.cycle()
        if i >= WARMUP_CYCLES:
            plain[i - WARMUP_CYCLES] = time.perf_counter() - start

    sim = TimedSimulation(dt=CONTROL_DT)
    teleop, driver = make_teleop(mode, sim=sim)
    q = np.empty((cycles, 7))
    camera = np.empty((cycles, 4, 4))
    outer = np.empty(cycles)
    not_ok, fulcrum_xy, port = 0, 0.0, 0.0
    sim.clock.enabled = False
    for i in range(WARMUP_CYCLES + cycles):
        driver.before_cycle(i)
        k = i - WARMUP_CYCLES
        if k == 0:
            sim.clock.enabled = True
        q_start = sim.plant.q
        start = time.perf_counter()
        report = teleop.cycle()
        elapsed = time.perf_counter() - start
        if k < 0:
            continue
        outer[k] = elapsed
        q[k] = q_start
        camera[k] = report.cycle_report.kinematics_after.poses["c"]
        not_ok += not report.cycle_report.qp.ok
        fulcrum_xy = max(fulcrum_xy, float(np.linalg.norm(report.fulcrum_motion[:2])))
        port = max(port, report.cycle_report.plant.port_distance)
    stage_times = {s: np.asarray(v) for s, v in sim.clock.times.items() if v}
    stage_times[STAGES[7]] = outer
    return ModeTrace(mode, q, camera, stage_times, plain, not_ok, fulcrum_xy, port)


def stage_matrix(traces: Sequence[ModeTrace]) -> str:
    """Stage x mode table of 'median / p99' in µs."""
    names = [t.mode.value for t in traces] + ["all modes"]
    lines = [f"{'stage (µs, median / p99)':44s}" + "".join(f"{n:>20s}" for n in names)]
    for stage in STAGES:
        cells = []
        for t in traces:
            x = t.stage_times[stage] * 1e6
            cells.append(f"{np.median(x):8.1f} / {percentile(x, 99):7.1f}")
        x = np.concatenate([t.stage_times[stage] for t in traces]) * 1e6
        cells.append(f"{np.median(x):8.1f} / {percentile(x, 99):7.1f}")
        lines.append(f"{stage:44s}" + "".join(f"{c:>20s}" for c in cells))
    cells = [f"{np.median(t.plain_cycle) * 1e6:8.1f} / {percentile(t.plain_cycle, 99) * 1e6:7.1f}" for t in traces]
    x = np.concatenate([t.plain_cycle for t in traces]) * 1e6
    cells.append(f"{np.median(x):8.1f} / {percentile(x, 99):7.1f}")
    lines.append(f"{'whole cycle, uninstrumented teleop.cycle':44s}" + "".join(f"{c:>20s}" for c in cells))
    return "\n".join(lines)


def run(cycles: int) -> tuple[list[Row], str, dict[str, object], list[ModeTrace]]:
    problem = check_reproduction()
    traces = [run_mode(mode, cycles) for mode in Mode]
    rows: list[Row] = []
    if problem:
        rows.append(Row(SECTION, "reproduction of Simulation.step", float("nan"), "", note=problem))
    everything = {s: np.concatenate([t.stage_times[s] for t in traces]) for s in STAGES}
    for stage in STAGES[:6]:
        x = everything[stage] * 1e6
        rows.append(Row(SECTION, f"{stage}, median", float(np.median(x)), "µs"))
        rows.append(Row(SECTION, f"{stage}, p99", percentile(x, 99), "µs"))
    note = "target: the 1 kHz period (none stated)"
    for t in traces:
        x = t.plain_cycle * 1e6
        rows.append(Row(SECTION, f"whole cycle {t.mode.value}, median", float(np.median(x)), "µs"))
        rows.append(Row(SECTION, f"whole cycle {t.mode.value}, p99", percentile(x, 99), "µs", PERIOD_US, "<=", note))
    x = np.concatenate([t.plain_cycle for t in traces]) * 1e6
    rows.append(Row(SECTION, "whole cycle all modes, median", float(np.median(x)), "µs"))
    rows.append(Row(SECTION, "whole cycle all modes, p99", percentile(x, 99), "µs", PERIOD_US, "<=", note))
    rows.append(Row(SECTION, "QP not ok (cycles)", float(sum(t.qp_not_ok for t in traces)), "", 0, "<="))
    data: dict[str, object] = {
        "cycles_per_mode": cycles,
        "dt": CONTROL_DT,
        "reproduction": problem or "ok",
        "modes": {
            t.mode.value: {
                "stages_us": {s: summary(v, 1e6) for s, v in t.stage_times.items()},
                "whole_cycle_us": summary(t.plain_cycle, 1e6),
                "qp_not_ok": t.qp_not_ok,
                "max_fulcrum_xy_m": t.max_fulcrum_xy,
                "max_port_distance_m": t.max_port_distance,
            }
            for t in traces
        },
    }
    return rows, stage_matrix(traces), data, traces
