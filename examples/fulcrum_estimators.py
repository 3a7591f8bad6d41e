"""The fulcrum estimators side by side on a compliant port, with noisy encoders.

The plant's port is a wall that gives (hisar.port: 1 mm of lateral play, the pivot sinking up to
10 mm through the wall as it is pushed), and each joint reading has 0.005° of Gaussian noise. The
controller never reads the true port: it reads one estimator's λ̂ (Eq. 7), here the wall model,
while Fig. 3's two-line method and the least-squares point watch the same readings. A pan round a
square drives (a script, hisar.script), once at the paper's ideal port and once at the compliant
one; the table is the RMS of λ̂ − λ per estimator (``hisar-estimators`` runs every shipped script
with each estimator driving in turn).

    python examples/fulcrum_estimators.py
"""

from __future__ import annotations

import argparse

import numpy as np

from hisar import ESTIMATORS, PortOptions, Simulation, Teleoperator
from hisar.script import ScriptRunner, parse_script

RATE = 500.0  # Hz
NOISE = np.deg2rad(0.005)  # rad, σ of each joint reading (about one count of a 16-bit encoder)
DRIVING = "wall-model"  # the estimator the controller reads; the others watch
PAN_SQUARE = "mode pan\nspeed 50\njog right 1\njog up 1\njog left 1\njog down 1\nwait 0.5\n"


def lambda_errors(port_model: str) -> dict[str, float]:
    """RMS of λ̂ − λ (m) of every estimator over the pan square at this port."""
    watch = tuple(name for name in ESTIMATORS if name != DRIVING)
    sim = Simulation(
        dt=1 / RATE, port_options=PortOptions(port_model), encoder_noise=NOISE, estimator=DRIVING, watch=watch
    )
    teleop = Teleoperator(sim)
    runner = ScriptRunner(parse_script(PAN_SQUARE), RATE)
    squares: dict[str, list[float]] = {name: [] for name in ESTIMATORS}
    while not runner.finished:
        for command in runner.commands(teleop.cycle_index, teleop):
            teleop.submit(command)
        report = teleop.cycle().cycle_report
        for name, update in ((DRIVING, report.estimator), *report.watched):
            squares[name].append((update.lambda_hat - report.plant.lambda_true) ** 2)
    return {name: float(np.sqrt(np.mean(values))) for name, values in squares.items()}


def main() -> None:
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()
    results = {port: lambda_errors(port) for port in ("ideal", "compliant")}
    print(f"RMS of λ̂ − λ (mm), a pan square at {RATE:.0f} Hz, σ = 0.005°, {DRIVING} driving")
    print(f"{'estimator':<16}{'ideal':>10}{'compliant':>12}")
    for name in ESTIMATORS:
        print(f"{name:<16}{results['ideal'][name] * 1e3:>10.2f}{results['compliant'][name] * 1e3:>12.2f}")


if __name__ == "__main__":
    main()
