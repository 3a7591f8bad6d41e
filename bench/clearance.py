"""What the tissue clearance (issue 22) adds to a control cycle, against a baseline in the same process.

    python -m bench.clearance [--cycles N]

Three scenarios, each run twice with the same commands, cycle by cycle in turn: with the clearance
(the default patient, 10 mm) and without it (the baseline). Printed per scenario: the whole
``teleop.cycle`` (median, p99) of both, the clearance's own time per cycle (its ``scale`` and
``reading``, timed inside the run with it), how many exact queries it made, and, as the alternative
it avoids, what asking every obstacle exactly every cycle would cost at the same states.

- modes from home: bench.scenario's jogs of each mode, far from tissue (where the demo spends its time);
- approach: a full-speed zoom-in from home until the clearance holds it (slowing, then holding);
- at the tissue: from there, pans and zooms at full speed along and against the tissue.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np

from bench.common import percentile
from bench.scenario import CONTROL_DT, JogDriver
from hisar import commands as cmd
from hisar.control.clearance import Clearance
from hisar.simulation import Simulation
from hisar.tasks import Mode
from hisar.teleop import Teleoperator

Driver = Callable[[int, Teleoperator], None]


class Timed:
    """Wraps a clearance's per-cycle calls with a clock; counts its exact queries."""

    def __init__(self, clearance: Clearance) -> None:
        self.seconds: list[float] = []
        self.queries = 0
        self.counting = True
        self._pending = 0.0
        for name in ("scale", "reading"):
            setattr(clearance, name, self._timed(getattr(clearance, name)))
        for obstacle in clearance.obstacles:
            obstacle.nearest = self._counted(obstacle.nearest)  # type: ignore[method-assign]

    def _timed(self, call: Callable[..., Any]) -> Callable[..., Any]:
        def timed(*args: Any) -> Any:
            start = time.perf_counter()
            result = call(*args)
            self._pending += time.perf_counter() - start
            return result

        return timed

    def _counted(self, call: Callable[..., Any]) -> Callable[..., Any]:
        def counted(*args: Any) -> Any:
            self.queries += self.counting
            return call(*args)

        return counted

    def cycle_done(self) -> None:
        self.seconds.append(self._pending)
        self._pending = 0.0


def pair() -> tuple[Teleoperator, Teleoperator]:
    """(with the clearance, without it) at home, 1 kHz."""
    return Teleoperator(Simulation(dt=CONTROL_DT)), Teleoperator(Simulation(dt=CONTROL_DT, tissue_clearance=None))


def jog(teleop: Teleoperator, mode: Mode, direction: tuple[float, ...], i: int) -> None:
    if teleop.mode is not mode:
        teleop.submit(cmd.SetMode(mode))
    if i % 100 == 0:
        teleop.submit(cmd.Jog(direction))


def approach(i: int, teleop: Teleoperator) -> None:
    jog(teleop, Mode.ZOOM_GAZE, (1.0,), i)


def along_the_tissue(i: int, teleop: Teleoperator) -> None:
    """Each 0.5 s: pan right, left, up, down, zoom in, out, at full speed."""
    moves = [(Mode.TRANSLATE_GAZE, d) for d in ((1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0))]
    mode, direction = (*moves, (Mode.ZOOM_GAZE, (1.0,)), (Mode.ZOOM_GAZE, (-1.0,)))[(i // 500) % 6]
    jog(teleop, mode, direction, i)


def at_the_tissue() -> tuple[Teleoperator, Teleoperator]:
    """Both teleoperators zoomed in from home at full speed until the clearance holds (4 s)."""
    teleops = pair()
    for teleop in teleops:
        teleop.submit(cmd.SetSpeed(1.0))
        for i in range(4000):
            approach(i, teleop)
            teleop.cycle()
    return teleops


def scenarios(cycles: int) -> Iterator[tuple[str, tuple[Teleoperator, Teleoperator], Driver, int]]:
    for mode in Mode:
        teleops = pair()
        drivers = [JogDriver(t, mode, CONTROL_DT) for t in teleops]
        yield (
            f"{mode.value} from home",
            teleops,
            lambda i, t, d=drivers, ts=teleops: d[ts.index(t)].before_cycle(i),
            cycles,
        )
    teleops = pair()
    for teleop in teleops:
        teleop.submit(cmd.SetSpeed(1.0))
    yield "approach (zoom in from home)", teleops, approach, 4000
    yield "at the tissue (pan, zoom)", at_the_tissue(), along_the_tissue, max(cycles, 3000)


def exact_every_cycle(teleop: Teleoperator) -> float:
    """s: every obstacle asked exactly, at this state (what the memories save)."""
    sim = teleop.sim
    clearance = sim.keep_clear.clearance
    top, lens = clearance.scope(sim.kinematics(), sim.estimator.lambda_hat)
    start = time.perf_counter()
    for obstacle in clearance.obstacles:
        obstacle.nearest(top, lens)
    return time.perf_counter() - start


def run(name: str, teleops: tuple[Teleoperator, Teleoperator], driver: Driver, cycles: int) -> dict[str, Any]:
    with_it = teleops[0]
    timed = Timed(with_it.sim.keep_clear.clearance)
    whole: dict[int, list[float]] = {0: [], 1: []}
    exact: list[float] = []
    nearest = np.inf
    for i in range(cycles):
        for k, teleop in enumerate(teleops):
            driver(i, teleop)
            start = time.perf_counter()
            report = teleop.cycle()
            whole[k].append(time.perf_counter() - start)
            if k == 0:
                timed.cycle_done()
                if report.tissue is not None and report.tissue.distance is not None:
                    nearest = min(nearest, report.tissue.distance)
        if i % 10 == 0:
            timed.counting = False
            exact.append(exact_every_cycle(with_it))
            timed.counting = True
    us = {k: np.asarray(v) * 1e6 for k, v in whole.items()}
    own = np.asarray(timed.seconds) * 1e6
    return {
        "scenario": name,
        "cycles": cycles,
        "with_median": float(np.median(us[0])),
        "with_p99": percentile(us[0], 99),
        "without_median": float(np.median(us[1])),
        "without_p99": percentile(us[1], 99),
        "own_median": float(np.median(own)),
        "own_mean": float(np.mean(own)),
        "own_p99": percentile(own, 99),
        "queries_per_1000": 1000.0 * timed.queries / cycles,
        "exact_median": float(np.median(exact)) * 1e6,
        "nearest_mm": nearest * 1e3,
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(prog="python -m bench.clearance", description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=3000, help="cycles per mode from home (default 3000)")
    args = parser.parse_args(argv)
    print(
        f"{'scenario':30s} {'cycle with':>16s} {'cycle without':>16s} {'added':>7s} {'clearance own':>22s} "
        f"{'own/cycle':>9s} {'queries':>8s} {'all exact':>9s} {'nearest':>8s}"
    )
    print(
        f"{'':30s} {'median / p99 µs':>16s} {'median / p99 µs':>16s} {'µs':>7s} {'median / mean / p99 µs':>22s} "
        f"{'median':>9s} {'/1000':>8s} {'µs':>9s} {'mm':>8s}"
    )
    for name, teleops, driver, cycles in scenarios(args.cycles):
        r = run(name, teleops, driver, cycles)
        print(
            f"{r['scenario']:30s} {r['with_median']:7.1f} / {r['with_p99']:6.1f} {r['without_median']:7.1f} / "
            f"{r['without_p99']:6.1f} {r['with_median'] - r['without_median']:7.1f} {r['own_median']:6.1f} / "
            f"{r['own_mean']:5.1f} / {r['own_p99']:6.1f} {r['own_median'] / r['without_median']:9.1%} "
            f"{r['queries_per_1000']:8.1f} {r['exact_median']:9.1f} {r['nearest_mm']:8.2f}"
        )
    print(
        "own: the clearance's scale and reading per cycle, timed inside the run with it; queries: exact ones it "
        "asked; all exact: asking every obstacle exactly, once, at the same states (what its memory saves)"
    )


if __name__ == "__main__":
    main()
