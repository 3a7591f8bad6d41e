"""The loop's per-cycle traces and timings (numpy rings, one writer), and the statistics made of them."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from hisar.simulation import STAGES

STATS_WINDOW = 2048  # cycles kept for the timing statistics
STAGE_WINDOW = 8192  # moving cycles, and idle ones, whose stages are kept (LoopRings.stages_moving, _idle)
# One cycle of the loop, stage by stage: its commands, the motion's step (the task), the simulation's
# stages (hisar.simulation.STAGES), the report, the loop's own bookkeeping (traces, invariant monitor).
# The rings keep each cycle's boundaries (perf_counter, s); the headless summary and the bench read them.
LOOP_STAGES = ("commands", "motion", *STAGES, "report", "bookkeeping")
HISTORY_SECONDS = 10.0  # of per-cycle traces kept for the plots


class RingBuffer:
    """Fixed-size numpy ring of rows; one writer (the loop), readers take copies."""

    def __init__(self, size: int, width: int = 1) -> None:
        self.data = np.full((size, width), np.nan)
        self.count = 0

    def push(self, values: float | NDArray[np.float64]) -> None:
        self.data[self.count % len(self.data)] = values
        self.count += 1

    def extend(self, rows: NDArray[np.float64]) -> None:
        for row in rows[-len(self.data) :]:
            self.push(row)

    def latest(self, n: int | None = None) -> NDArray[np.float64]:
        """The last n rows (all held, by default), oldest first."""
        size = len(self.data)
        n = min(self.count, size if n is None else n)
        end = self.count % size
        idx = (np.arange(end - n, end)) % size
        return self.data[idx].copy()


@dataclass(frozen=True)
class LoopRings:
    """The loop's per-cycle traces and timings: written by the loop, their new rows copied to the
    server with each answer of a control process (a new trace is one field here)."""

    periods: RingBuffer  # s from one period's start to the next
    cycle_times: RingBuffer  # s of the cycles run in a period
    qp_times: RingBuffer  # s of each solve (NaN for a cycle at rest, which solves nothing)
    tracking: RingBuffer  # the gaze tracking error (m, rad: 6), for the plots (and their H, M, L rows)
    stages_moving: RingBuffer  # the boundaries of LOOP_STAGES (s) in the cycles that solved a QP
    stages_idle: RingBuffer  # ... and in those at rest (no QP: a median over both says little)
    fulcrum: RingBuffer  # the fulcrum's motion per cycle (m: 3), for the plots

    @classmethod
    def for_rate(cls, rate_hz: float) -> LoopRings:
        history = int(HISTORY_SECONDS * rate_hz)
        timing = {name: RingBuffer(STATS_WINDOW) for name in ("periods", "cycle_times", "qp_times")}
        stages = {name: RingBuffer(STAGE_WINDOW, len(LOOP_STAGES) + 1) for name in ("stages_moving", "stages_idle")}
        return cls(**timing, tracking=RingBuffer(history, 6), **stages, fulcrum=RingBuffer(history, 3))

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in dataclasses.fields(cls))


@dataclass(frozen=True)
class LoopStats:
    """Timing figures over the last STATS_WINDOW cycles (seconds unless noted)."""

    cycles: int
    overruns: int
    rate_hz: float  # loop periods actually run per second (1 / mean period)
    period_median: float
    period_p99: float
    jitter_p99: float  # |period − nominal|
    cycle_median: float
    cycle_p99: float
    qp_median: float
    qp_p99: float


def stage_times(marks: RingBuffer) -> dict[str, NDArray[np.float64]]:
    """Each of LOOP_STAGES' durations (s) over the cycles a stages ring holds, and the whole "cycle"."""
    rows = marks.latest()
    durations = np.diff(rows, axis=1)
    return {
        **{name: durations[:, i] for i, name in enumerate(LOOP_STAGES)},
        "cycle": rows[:, -1] - rows[:, 0],
    }


def timing_stats(rings: LoopRings, cycles: int, overruns: int, nominal_period: float) -> LoopStats:
    """LoopStats from a loop's timing rings (a ControlLoop's, or the copies a ControlProcess keeps)."""
    periods = rings.periods.latest()[:, 0]
    cycle_times = rings.cycle_times.latest()[:, 0]
    qps = rings.qp_times.latest()[:, 0]

    def pct(x: NDArray[np.float64], p: float) -> float:
        x = x[np.isfinite(x)]
        return float(np.percentile(x, p)) if x.size else float("nan")

    median_period = pct(periods, 50)
    finite = periods[np.isfinite(periods)]
    mean_period = float(finite.mean()) if finite.size else float("nan")
    return LoopStats(
        cycles=cycles,
        overruns=overruns,
        # Periods actually run per second: the mean, not the median, so that lost cycles show.
        rate_hz=1.0 / mean_period if mean_period > 0 else float("nan"),
        period_median=median_period,
        period_p99=pct(periods, 99),
        jitter_p99=pct(np.abs(periods - nominal_period), 99),
        cycle_median=pct(cycle_times, 50),
        cycle_p99=pct(cycle_times, 99),
        qp_median=pct(qps, 50),
        qp_p99=pct(qps, 99),
    )
