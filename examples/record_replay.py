"""Record a session from Python code and replay it bit for bit, then show that the check can fail.

A session file (JSON Lines, hisar.session) holds the start state, every command with the control
cycle it was applied at, and a checkpoint of the joints and λ̂ every second. The teleoperator counts
cycles and never reads a clock, so a replay of the same commands gives the same states exactly.
A copy with one jog turned the other way no longer matches.

    python examples/record_replay.py --out out/examples
"""

from __future__ import annotations

import argparse
from pathlib import Path

from hisar import Simulation, Teleoperator
from hisar.replay import replay_headless
from hisar.script import ScriptRunner, parse_script
from hisar.session import SessionHeader, SessionWriter, read_session

RATE = 500.0  # Hz
SCRIPT = "mode pan\njog right 0.8\nmode pivot\njog up 0.6\nmode zoom\njog in 0.5\nwait 1\n"


def record(path: Path) -> int:
    """Run the script on a fresh teleoperator, writing the session file; returns the cycles run."""
    sim = Simulation(dt=1 / RATE)
    teleop = Teleoperator(sim)
    header = SessionHeader(
        rate_hz=RATE,
        solver=sim.controller.solver,
        geometry=sim.geometry,
        port=sim.plant.port,
        state=sim.snapshot(),
        settings=teleop.settings(),
    )
    writer = SessionWriter(path, header)
    runner = ScriptRunner(parse_script(SCRIPT), RATE)
    while not runner.finished:
        for command in runner.commands(teleop.cycle_index, teleop):
            if teleop.submit(command) is None:  # recorded as applied: at the start of this cycle
                writer.command(teleop.cycle_index, command)
        report = teleop.cycle()
        writer.cycle_done(report.cycle, report.cycle_report.q, report.cycle_report.estimator.lambda_hat)
    writer.close(teleop.cycle_index - 1)
    return teleop.cycle_index


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("out/examples"), help="directory for the session files")
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    path = args.out / "session.jsonl"
    cycles = record(path)
    print(f"recorded {cycles} cycles to {path} ({len(path.read_text().splitlines())} lines)")
    result = replay_headless(read_session(path))
    print(f"replay: identical {result.identical}, {result.checkpoints_compared} checkpoints compared")

    lines = path.read_text().splitlines()
    jog = next(i for i, line in enumerate(lines) if '"Jog"' in line and '"hold"' in line)
    lines[jog] = lines[jog].replace("[1, 0]", "[-1, 0]")  # one hold of the pan turned left
    tampered = args.out / "tampered.jsonl"
    tampered.write_text("\n".join(lines) + "\n")
    result = replay_headless(read_session(tampered))
    print(f"tampered replay: identical {result.identical}; first mismatch: {result.mismatches[:1]}")


if __name__ == "__main__":
    main()
