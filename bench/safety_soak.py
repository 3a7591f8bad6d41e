"""Safety soak: minutes of random driving, garbage included, with the invariants checked every cycle.

    python -m bench.safety_soak [--minutes 10] [--rate 500] [--seed 1] [--out bench/safety_soak.json]

The real control loop thread runs at its rate; a driver thread sends what a careless or hostile
browser might (jogs in every mode, gizmo drags and garbage poses, mode changes mid-drag, floods of
clicks, Stop / Resume / Home, out-of-range speeds). Each cycle is checked: joints within limits,
|Δq| within the velocity limits of one period, the true port on the axis (≤ 1e-9 m), Eq. 6 on the
commanded step, everything finite. RSS is sampled every 10 s. Exits non-zero on any violation.
"""

from __future__ import annotations

import argparse
import json
import math
import random
import resource
import sys
import threading
import time
from pathlib import Path

import numpy as np

from app.loop.control_loop import ControlLoop
from hisar import commands as cmd
from hisar.monitor import InvariantMonitor
from hisar.simulation import Simulation
from hisar.tasks import Mode
from hisar.teleop import Teleoperator

GARBAGE = [math.nan, math.inf, -math.inf, 1e300, -7.0, 0.0]


def rss_mb() -> float:
    with open("/proc/self/status", encoding="ascii") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def random_command(rng: random.Random, teleop: Teleoperator) -> list[cmd.Command]:
    mode = teleop.mode
    roll = rng.random()
    if roll < 0.45:  # a held jog for a while (the common case)
        direction = rng.choice(list(mode.spec.jog.values()))
        return [cmd.Jog(direction, "hold")] * rng.randint(1, 8)
    if roll < 0.55:
        return [cmd.SetMode(rng.choice(list(Mode)))]
    if roll < 0.70:  # a gizmo drag, sometimes far, sometimes garbage
        g = teleop.gaze_pose()
        offset = np.array([rng.uniform(-0.03, 0.03) for _ in range(3)])
        position = tuple(g[:3, 3] + (offset if rng.random() < 0.8 else offset * 100))
        if rng.random() < 0.1:
            position = (rng.choice(GARBAGE), 0.0, 0.0)
        phase = rng.choice(["start", "update", "update", "end"])
        return [cmd.GizmoTarget(position, (1.0, 0.0, 0.0, 0.0), phase)]
    if roll < 0.75:
        return [cmd.Jog((1.0,) * len(mode.spec.dofs), "hold")] * 100  # a flood of clicks
    if roll < 0.80:
        return [cmd.SetSpeed(rng.choice([*GARBAGE, 0.2, 0.5, 1.0]))]
    if roll < 0.85:
        return [cmd.Stop("soak")]
    if roll < 0.95:
        return [cmd.Resume()]
    return [rng.choice([cmd.Home(), cmd.StoreView(rng.randint(0, 4)), cmd.GoToView(rng.randint(0, 4))])]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=10.0)
    parser.add_argument("--rate", type=float, default=500.0)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--out", default="bench/safety_soak.json")
    args = parser.parse_args(argv)
    teleop = Teleoperator(Simulation(dt=1.0 / args.rate))
    loop = ControlLoop(teleop, args.rate)
    monitor = InvariantMonitor()
    loop.on_cycle = monitor
    rng = random.Random(args.seed)
    counts = {"commands": 0}
    stop = threading.Event()

    def drive() -> None:
        while not stop.is_set():
            for command in random_command(rng, teleop):
                loop.submit(command)
                counts["commands"] += 1
            time.sleep(rng.uniform(0.02, 0.3))

    rss = [(0.0, rss_mb())]
    start = time.monotonic()
    loop.start()
    driver = threading.Thread(target=drive, daemon=True)
    driver.start()
    try:
        while time.monotonic() - start < args.minutes * 60 and loop.running:
            time.sleep(10.0 if args.minutes >= 1 else 1.0)
            rss.append((round(time.monotonic() - start, 1), round(rss_mb(), 2)))
    finally:
        stop.set()
        loop.stop()
    stats = loop.stats()
    result = {
        "minutes": args.minutes,
        "cycles": monitor.steps,
        "commands_sent": counts["commands"],
        "qp_failures": monitor.qp_failures,
        "overruns": stats.overruns,
        "max_port_distance_m": monitor.max_port_distance_m,
        "max_fulcrum_xy_commanded_m": monitor.max_fulcrum_xy_commanded_m,
        "max_joint_limit_excess_rad": monitor.max_joint_limit_excess_rad,
        "velocity_violations": monitor.velocity_violations,
        "invariants_broken": monitor.broken,
        "loop_error": repr(loop.error) if loop.error else None,
        "rss_mb": rss,
        "rss_growth_mb": round(rss[-1][1] - rss[1][1], 2) if len(rss) > 2 else None,
    }
    Path(args.out).write_text(json.dumps(result, indent=1) + "\n", encoding="utf-8")
    print(json.dumps({k: v for k, v in result.items() if k != "rss_mb"}, indent=1))
    broken = monitor.broken or loop.error
    return 1 if broken else 0


if __name__ == "__main__":
    sys.exit(main())
