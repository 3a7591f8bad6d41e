"""A view mode registered from outside the package: a pan along the image's x only.

A mode is data (hisar.modes.ModeSpec): the DOF it commands, the frame they are in, the Appendix I
weights of its task-frame objectives, its speeds and named jog directions, and its word in scripts.
Once registered, the tasks, the teleoperator, scripts and session files know it (the same spec in
hisar/modes.py also gives the demo's panel a button: docs/modes.md). Here a script drives it
(``mode xpan``, ``jog right 1``) and the gaze point's motion is measured in the first gaze frame:
along x, next to nothing along y or z.

    python examples/custom_mode.py
"""

from __future__ import annotations

import argparse

from hisar import Mode, ModeSpec, Simulation, Teleoperator, register
from hisar.script import ScriptRunner, parse_script
from hisar.transforms import pose_displacement

RATE = 500.0  # Hz

X_PAN = ModeSpec(
    name="x-pan",  # recorded in session files: Mode("x-pan")
    script_name="xpan",  # scripts say `mode xpan`
    dofs=(0,),  # of (x, y, z, rx, ry, rz): the gaze point along the image's x
    objectives={"g": "HHHLLH"},  # translate-gaze's weights on the gaze frame {g} (Appendix I)
    max_speed=0.010,  # m/s at full speed (the script's `speed 50` is half of it)
    click_step=0.001,  # m, one click
    jog={"left": (-1,), "right": (1,)},
    frame="g",
    horizon=True,  # θ7 may keep the image upright during it
)


def main() -> None:
    argparse.ArgumentParser(description=__doc__.splitlines()[0]).parse_args()
    mode = register(X_PAN)
    print("modes:", ", ".join(m.value for m in Mode))

    teleop = Teleoperator(Simulation(dt=1 / RATE))
    runner = ScriptRunner(parse_script("mode xpan\nspeed 50\njog right 1.0\nwait 0.5\n"), RATE)
    g0 = teleop.gaze_pose()
    while not runner.finished:
        for command in runner.commands(teleop.cycle_index, teleop):
            teleop.submit(command)
        report = teleop.cycle()
        assert report.cycle_report.qp.ok, report.cycle_report.qp.detail
    moved = pose_displacement(g0, teleop.gaze_pose())[:3] * 1e3
    print(f"mode in force: {teleop.mode.value}; after {teleop.cycle_index} cycles")
    print(f"gaze point moved (mm, first gaze frame): x {moved[0]:.3f}, y {moved[1]:.3f}, z {moved[2]:.3f}")
    print(f"expected about {mode.spec.max_speed * 0.5 * 1.0 * 1e3:.1f} mm along x (1 s at half of 10 mm/s)")


if __name__ == "__main__":
    main()
