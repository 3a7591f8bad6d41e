"""Section "cycle": the cycle the demo runs, stage by stage, against pink's ``solve_ik``.

The loop is the one ``hisar-demo --headless --rate 1000 --script S`` runs with every other option at
its default: it is built by the CLI's own functions (``app.cli.parse_args``, ``app.runs.loop_for``),
so the bench times exactly the demo's cycle. Two measures, both ratios taken in one sitting:

* **in process, interleaved**: each period's work of the demo's loop (``ControlLoop._cycle``: the
  commands, the teleoperator, the simulation, the traces and the invariant monitor), then pink's
  ``solve_ik`` at the same joints (bench.pink_compare.PinkIK: one FrameTask on the camera, a posture
  task, daqp with our settings). A busy machine slows both alike. The stages come from the loop's
  own stage rings (app.loop.rings.LOOP_STAGES), the figures the headless summary reports.
* **the CLI itself**: ``hisar-demo --headless`` run as a process, its summary's moving cycles' median,
  against pink timed alone just before and just after it.

A bench cycle that differs from the demo's fails the bench: the in-process run must end on the very
joints the CLI's run ends on (its summary's ``final_joints_rad``).
"""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from app import cli, runs
from app.loop.control_loop import ControlLoop
from app.loop.rings import stage_times
from bench.common import Row, percentile, summary
from bench.pink_compare import PinkIK
from hisar.assets import asset
from hisar.simulation import HOLDING_STILL

SECTION = "cycle"
RATE_HZ = 1000.0
RATIO_TARGET = 0.5  # issue 20: the demo's moving cycle at most half of pink's solve_ik
SCRIPTS = ("pan-square", "zoom-in-out", "pivot-around-organ", "figure4")  # all four view modes
PINK_ALONE = 2000  # pink cycles timed alone before and after each CLI run


def demo_arguments(script: str) -> list[str]:
    """The command line whose loop is measured: the defaults but for the rate and the script."""
    return ["--headless", "--rate", f"{RATE_HZ:g}", "--script", str(asset(f"scripts/{script}.script"))]


def demo_loop(script: str) -> ControlLoop:
    """The control loop ``hisar-demo`` builds for :func:`demo_arguments` (the CLI's own functions)."""
    args = cli.parse_args(demo_arguments(script))
    return runs.loop_for(args, cli.config_for(args))


def interleaved(script: str) -> dict[str, object]:
    """The demo's loop run to the end of the script, each cycle timed, with pink's solve_ik after it."""
    loop = demo_loop(script)
    pink = PinkIK(loop.teleop.sim)
    clock = time.perf_counter
    ours, theirs, moving = [], [], []
    while not loop.source_finished:
        q = loop.teleop.sim.plant.q
        start = clock()
        report = loop._cycle()  # a period's work, as ControlLoop._run runs it
        ours.append(clock() - start)
        moving.append(report.cycle_report.qp.detail != HOLDING_STILL)
        theirs.append(pink.time(q, report.cycle_report.kinematics_after.poses["c"]))
    moving_ = np.array(moving)
    stages = {name: t for name, t in stage_times(loop.rings.stages_moving).items()}
    return {
        "ours": np.array(ours)[moving_],
        "pink": np.array(theirs)[moving_],
        "stages": stages,
        "final_q": loop.teleop.sim.plant.q,
        "pink_failures": pink.failures,
        "broken": loop.monitor.broken if loop.monitor else [],
    }


def cli_run(script: str) -> dict[str, object]:
    """``hisar-demo`` itself on the script, as a process: its summary."""
    with tempfile.TemporaryDirectory() as scratch:
        out = Path(scratch) / "summary.json"
        command = [sys.executable, "-m", "app.cli", *demo_arguments(script), "--summary", str(out)]
        subprocess.run(command, check=True, capture_output=True, timeout=600)
        return json.loads(out.read_text())


def pink_alone(pink: PinkIK, q: np.ndarray, target: np.ndarray) -> float:
    """Median (s) of pink's solve_ik timed alone at one configuration and target."""
    return float(np.median([pink.time(q, target) for _ in range(PINK_ALONE)][100:]))


def run(cycles: int) -> tuple[list[Row], str, dict[str, object]]:
    """``cycles`` is not used: each script runs to its end (the moving cycles are what is measured)."""
    del cycles
    rows: list[Row] = []
    data: dict[str, object] = {"rate_hz": RATE_HZ, "scripts": {}}
    all_ours, all_pink = [], []
    stage_rows: dict[str, list[np.ndarray]] = {}
    for script in SCRIPTS:
        inside = interleaved(script)
        ours, pink = inside["ours"], inside["pink"]
        assert isinstance(ours, np.ndarray) and isinstance(pink, np.ndarray)
        all_ours.append(ours)
        all_pink.append(pink)
        for name, t in inside["stages"].items():  # type: ignore[attr-defined]
            stage_rows.setdefault(name, []).append(t)
        # The CLI's own run, between two runs of pink alone (the same sitting).
        loop = demo_loop(script)
        sim = loop.teleop.sim
        probe = PinkIK(sim)
        home_c = sim.kinematics().poses["c"]
        before = pink_alone(probe, sim.plant.q, home_c)
        summary_ = cli_run(script)
        after = pink_alone(probe, sim.plant.q, home_c)
        moving = summary_["moving"]
        cli_ratio = moving["cycle_us_median"] * 1e-6 / (0.5 * (before + after))
        same = np.allclose(summary_["final_joints_rad"], inside["final_q"], rtol=0, atol=1e-12)
        rows.append(
            Row(SECTION, f"{script}: ours/pink, interleaved medians", float(np.median(ours) / np.median(pink)), "")
        )
        rows.append(Row(SECTION, f"{script}: hisar-demo moving median / pink alone", cli_ratio, "", RATIO_TARGET, "<="))
        if not same or inside["broken"]:
            problem = "the bench's loop ended elsewhere than hisar-demo's" if not same else str(inside["broken"])
            rows.append(Row(SECTION, f"{script}: the bench's cycle is the demo's", float("nan"), "", note=problem))
        data["scripts"][script] = {  # type: ignore[index]
            "moving_cycles": len(ours),
            "ours_us": summary(ours, 1e6),
            "pink_us": summary(pink, 1e6),
            "cli_summary": {k: summary_[k] for k in ("rate_hz", "overruns", "cycle_us_median", "moving", "idle")},
            "pink_alone_us": [before * 1e6, after * 1e6],
            "cli_ratio": cli_ratio,
            "same_trajectory": bool(same),
            "pink_failures": inside["pink_failures"],
        }
    ours, pink = np.concatenate(all_ours) * 1e6, np.concatenate(all_pink) * 1e6
    ratio = float(np.median(ours) / np.median(pink))
    rows.insert(0, Row(SECTION, "demo cycle (moving), median", float(np.median(ours)), "µs"))
    rows.insert(
        1, Row(SECTION, "demo cycle (moving), p99", percentile(ours, 99), "µs", 2 * float(np.median(ours)), "<=")
    )
    rows.insert(2, Row(SECTION, "pink solve_ik, median", float(np.median(pink)), "µs"))
    rows.insert(3, Row(SECTION, "ratio demo/pink, interleaved medians", ratio, "", RATIO_TARGET, "<="))
    stages = {name: np.concatenate(t) * 1e6 for name, t in stage_rows.items()}
    for name, t in stages.items():
        rows.append(Row(SECTION, f"stage {name}, median", float(np.median(t)), "µs"))
    data["ratio_interleaved"] = ratio
    data["stages_us_median"] = {name: float(np.median(t)) for name, t in stages.items()}
    table = "\n".join(f"{name:14s} {np.median(t):8.1f} µs" for name, t in stages.items())
    return rows, "stages of the demo's moving cycles (medians):\n" + table, data
