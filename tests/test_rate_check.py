"""The truth at start: where the machine cannot hold the rate asked for, the log and the page say so."""

from __future__ import annotations

import logging
import time

import numpy as np
import pytest

from app.loop.rate import rate_row, start_verdict
from app.loop.rings import LoopRings, timing_stats
from app.server import DemoConfig, DemoServer
from hisar.calibration import CycleCalibration


def stats_of(periods: list[float], nominal: float):  # type: ignore[no-untyped-def]
    rings = LoopRings.for_rate(1.0 / nominal)
    for p in periods:
        rings.periods.push(np.array([p]))
        rings.cycle_times.push(np.array([nominal / 2]))
    return timing_stats(rings, len(periods), sum(p > 1.5 * nominal for p in periods), nominal)


def test_a_cycle_too_slow_for_the_rate_says_so_with_the_rate_it_can_hold() -> None:
    slow = CycleCalibration(480, median=0.8e-3, p99=1.5e-3)  # 1.5 ms p99: about 510 Hz, with the bookkeeping
    verdict = start_verdict(slow, 1000.0)
    assert verdict is not None and "cannot hold 1000 Hz" in verdict and f"about {slow.holds_hz:.0f} Hz" in verdict
    assert f"--rate {slow.holds_hz:.0f} or less" in verdict and 400 <= slow.holds_hz < 1000
    fast = CycleCalibration(480, median=0.1e-3, p99=0.2e-3)
    assert start_verdict(fast, 1000.0) is None and start_verdict(None, 1000.0) is None


def test_the_rate_row_warns_while_recent_periods_overrun() -> None:
    calm = stats_of([2e-3] * 995 + [4e-3] * 5, 2e-3)  # 0.5 %
    busy = stats_of([2e-3] * 950 + [4e-3] * 50, 2e-3)  # 5 %
    assert calm.recent_overruns == pytest.approx(0.005) and busy.recent_overruns == pytest.approx(0.05)
    assert "⚠" not in rate_row(calm, 500, "")
    assert "⚠" in rate_row(busy, 500, "") and "5.0 % of recent cycles overran" in rate_row(busy, 500, "")


def test_a_server_asked_for_more_than_its_cycle_allows_says_so_in_the_log_and_the_status(caplog) -> None:  # type: ignore[no-untyped-def]
    # As if this machine's moving cycle took 2 ms at p99 (the measure is the loop's, made as it was built).
    demo = DemoServer(DemoConfig(port=0, rate_hz=500.0, control_process=False))
    demo.loop.calibration = CycleCalibration(480, median=1e-3, p99=2e-3)
    with caplog.at_level(logging.WARNING, logger="hisar.demo"):
        demo.start()
        try:
            deadline = time.monotonic() + 30.0
            while not demo.status.rate.content:
                assert time.monotonic() < deadline, "the start-up check said nothing"
                time.sleep(0.05)
            assert "cannot hold 500 Hz" in demo.status.rate.content
        finally:
            demo.stop()
    assert any("cannot hold 500 Hz" in r.getMessage() for r in caplog.records)


def test_the_control_process_measures_its_cycle_before_its_loop_and_tells_the_server() -> None:
    demo = DemoServer(DemoConfig(port=0))  # the loop in a process of its own (the default)
    demo.start()
    try:
        calibration = demo.loop.calibration
        assert calibration is not None and calibration.cycles > 0
        assert 0 < calibration.median <= calibration.p99 and calibration.holds_hz > 0
    finally:
        demo.stop()
