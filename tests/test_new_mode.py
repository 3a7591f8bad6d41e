"""A fifth view mode, registered here and nowhere else, runs through every part that reads the registry.

The mode is a slow pan along the image's x only: gaze frame, one DOF, translate-gaze's weights, a
quarter of pan's speed. Nothing in hisar/ or app/ is edited for it.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from hisar import commands as cmd
from hisar.control.constraints import FULCRUM_EPSILON
from hisar.modes import Mode, ModeSpec, register, unregister
from hisar.script import ScriptError, ScriptRunner, parse_script
from hisar.session import command_from_json, command_to_json
from hisar.simulation import Simulation
from hisar.tasks import build_task
from hisar.teleop import Teleoperator
from hisar.transforms import pose_displacement

RATE = 500.0
X_PAN = ModeSpec(
    name="x-pan",
    script_name="xpan",
    dofs=(0,),
    objectives={"g": "HHHLLH"},
    max_speed=0.010,
    click_step=0.001,
    jog={"left": (-1,), "right": (1,)},
)


@pytest.fixture
def x_pan() -> Iterator[Mode]:
    mode = register(X_PAN)
    yield mode
    unregister(mode)


def test_its_task_moves_the_gaze_along_x_through_the_port(x_pan: Mode) -> None:
    sim = Simulation(dt=0.01)
    g0 = sim.kinematics().poses["g"]
    step = np.array([2e-4, 0, 0, 0, 0, 0])
    for _ in range(20):
        report = sim.step(build_task(x_pan, step, gaze_distance=sim.geometry.gaze_distance))
        assert report.qp.ok, report.qp.detail
        J_f = report.kinematics.fulcrum_jacobian(report.context.lambda_hat)
        assert np.linalg.norm(J_f[:2] @ report.qp.dq) <= FULCRUM_EPSILON  # Eq. (6)
        assert report.plant.port_distance <= 1e-9
    moved = pose_displacement(g0, sim.kinematics().poses["g"])
    assert moved[0] == pytest.approx(20 * 2e-4, rel=0.05)
    assert np.linalg.norm(moved[1:3]) < 0.05 * moved[0]


def drive(teleop: Teleoperator, commands: dict[int, list[cmd.Command]], cycles: int) -> np.ndarray:
    """Run the teleoperator with commands at given cycles; the gaze displacement in its first frame."""
    g0 = teleop.gaze_pose()
    for k in range(cycles):
        for command in commands.get(k, []):
            assert teleop.submit(command) is None
        report = teleop.cycle()
        assert np.linalg.norm(report.fulcrum_motion[:2]) < 1e-5  # the port holds (to second order)
        assert report.cycle_report.plant.port_distance <= 1e-9
    return pose_displacement(g0, teleop.gaze_pose())


def test_the_teleoperator_jogs_it_at_its_own_speed(x_pan: Mode) -> None:
    hold = 0.6  # s
    moved = {}
    for mode in (x_pan, Mode.TRANSLATE_GAZE):
        teleop = Teleoperator(Simulation(dt=1 / RATE))
        direction = (1,) if mode is x_pan else (1, 0)
        holds = {k: [cmd.Jog(direction, "hold")] for k in range(1, round(hold * RATE), 50)}
        release = {round(hold * RATE): [cmd.Jog(direction, "release")]}
        moved[mode] = drive(teleop, {0: [cmd.SetMode(mode)], **holds, **release}, round((hold + 0.6) * RATE))
        assert teleop.motion == "idle" and teleop.settings()["mode"] == mode.value
    x = moved[x_pan]
    top = X_PAN.max_speed * 0.5 * hold  # half speed is the default
    assert 0.7 * top < x[0] < 1.2 * top and np.linalg.norm(x[1:3]) < 0.1 * x[0]
    # The same hold in pan goes as much further as pan's full speed is higher.
    ratio = moved[Mode.TRANSLATE_GAZE][0] / x[0]
    assert ratio == pytest.approx(Mode.TRANSLATE_GAZE.spec.max_speed / X_PAN.max_speed, rel=0.1)


def test_a_jog_must_have_its_one_dof(x_pan: Mode) -> None:
    teleop = Teleoperator(Simulation(dt=1 / RATE))
    teleop.submit(cmd.SetMode(x_pan))
    assert "1 direction entries" in (teleop.submit(cmd.Jog((1, 0), "hold")) or "")


def test_a_script_selects_and_jogs_it_by_its_script_name(x_pan: Mode) -> None:
    teleop = Teleoperator(Simulation(dt=1 / RATE))
    runner = ScriptRunner(parse_script("mode xpan\nspeed 100\njog left 0.4\n"), RATE)
    g0 = teleop.gaze_pose()
    for k in range(round(4 * RATE)):
        if runner.finished:
            break
        for command in runner.commands(k, teleop):
            teleop.submit(command)
        teleop.cycle()
    assert runner.finished and teleop.mode is x_pan
    moved = pose_displacement(g0, teleop.gaze_pose())
    assert -1.2 * X_PAN.max_speed * 0.4 < moved[0] < -0.7 * X_PAN.max_speed * 0.4
    with pytest.raises(ScriptError, match=r":2: in x-pan, jog takes a direction \(left, right\)"):
        parse_script("mode xpan\njog up 1\n")


def test_it_is_recorded_by_name(x_pan: Mode) -> None:
    data = command_to_json(cmd.SetMode(x_pan))
    assert data == {"kind": "SetMode", "mode": "x-pan"}
    assert command_from_json(data).mode is x_pan


def test_the_panel_builds_its_controls_without_labels_for_it(x_pan: Mode) -> None:
    from app.input.gizmo import gizmo_handles
    from app.panel.labels import JOG_BUTTONS, MODE_HELP, MODE_LABELS

    assert MODE_LABELS[x_pan] == "x-pan" and x_pan in MODE_LABELS and len(MODE_LABELS) == 5
    assert dict(MODE_LABELS.items())[Mode.ZOOM_GAZE] == "Zoom"
    assert [d for _, d in JOG_BUTTONS[x_pan]] == [(-1,), (1,)]
    assert len({label for label, _ in JOG_BUTTONS[x_pan]}) == 2
    assert gizmo_handles(x_pan) == ((True, False, False), False)
    assert "x-pan" in MODE_HELP[x_pan]


def test_unregistered_it_is_gone() -> None:
    mode = register(X_PAN)
    unregister(mode)
    with pytest.raises(ValueError):
        Mode("x-pan")
    assert len(Mode) == 4


def test_the_documented_example_registers_a_working_mode() -> None:
    import hisar.modes

    doc = (Path(__file__).parents[1] / "docs" / "modes.md").read_text(encoding="utf-8")
    section = doc.split("## Adding a view mode", 1)[1]
    code = section.split("```python\n", 1)[1].split("```", 1)[0]
    namespace = vars(hisar.modes).copy()
    exec(code, namespace)  # what a contributor would add to hisar/modes.py
    try:
        mode = Mode("x-pan")
        assert mode.spec.script_name == "xpan" and build_task(mode, np.zeros(6)).mode is mode
    finally:
        unregister("x-pan")
        del Mode.X_PAN  # type: ignore[attr-defined]
