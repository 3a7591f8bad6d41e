"""Drive the robot from Python code, with the commands a browser sends.

Zoom in for a second, store the view, pan right, go home, then back to the stored view. After each
step it prints where the gaze point is and how far the true port is from the instrument axis: the
plant's truth, which the controller never reads (it only estimates the fulcrum, Fig. 3).

    python examples/drive_robot.py
"""

from __future__ import annotations

import argparse

from hisar import Mode, Simulation, Teleoperator
from hisar import commands as cmd

RATE = 500.0  # Hz, the demo's control rate
HOLD_EVERY = 0.1  # s: a held button is renewed this often, or the 0.4 s dead-man stops the jog


def run(teleop: Teleoperator, seconds: float, jog: tuple[float, ...] | None = None) -> float:
    """Run cycles (holding ``jog`` for ``seconds``, then releasing it) until the arm is at rest.

    Returns the largest true port distance seen, m.
    """
    worst = 0.0
    for k in range(round(60 * RATE)):
        if jog is not None and k < seconds * RATE and k % round(HOLD_EVERY * RATE) == 0:
            teleop.submit(cmd.Jog(jog, "hold"))
        elif jog is not None and k == round(seconds * RATE):
            teleop.submit(cmd.Jog(jog, "release"))
        report = teleop.cycle()
        worst = max(worst, report.cycle_report.plant.port_distance)
        if k >= seconds * RATE and teleop.motion == "idle":
            return worst
    raise RuntimeError(f"the arm did not come to rest ({teleop.motion})")


def main() -> None:
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()
    teleop = Teleoperator(Simulation(dt=1 / RATE))
    worst = 0.0

    def show(label: str) -> None:
        x, y, z = teleop.gaze_pose()[:3, 3] * 1e3
        port = teleop.sim.plant.port_distance()
        print(f"{label:<10} gaze point (mm, in {{b}}): {x:8.2f} {y:8.2f} {z:8.2f}   port off axis: {port:.1e} m")

    show("start")
    teleop.submit(cmd.SetMode(Mode.ZOOM_GAZE))
    worst = max(worst, run(teleop, 1.0, Mode.ZOOM_GAZE.spec.jog["in"]))
    show("zoomed in")
    teleop.submit(cmd.StoreView(1))
    teleop.submit(cmd.SetMode(Mode.TRANSLATE_GAZE))
    worst = max(worst, run(teleop, 1.0, Mode.TRANSLATE_GAZE.spec.jog["right"]))
    show("panned")
    teleop.submit(cmd.Home())
    worst = max(worst, run(teleop, 0.0))
    show("home")
    teleop.submit(cmd.GoToView(1))
    worst = max(worst, run(teleop, 0.0))
    show("view 1")
    print(f"largest port distance over {teleop.cycle_index} cycles: {worst:.1e} m")


if __name__ == "__main__":
    main()
