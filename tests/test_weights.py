"""Live weights (issue 13.5): H, M, L and the smoothness weight as data, their effect, their guard."""

from __future__ import annotations

import csv
import itertools
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from app.loop.control_loop import ControlLoop
from hisar import commands as cmd
from hisar.control.constraints import FULCRUM_EPSILON
from hisar.experiments.fig4 import main as fig4_main
from hisar.experiments.fig4_runs import CAPTION_INCREMENTS
from hisar.experiments.fig4_sweep import SWEEP_COLUMNS
from hisar.replay import replay_headless
from hisar.session import read_session
from hisar.simulation import Simulation
from hisar.tasks import TELEOP_SMOOTHING, H, L, M, Mode, build_task
from hisar.teleop import Teleoperator
from hisar.weights import (
    PAPER_WEIGHTS,
    SMOOTH_MAX,
    WEIGHT_MAX,
    WEIGHT_MIN,
    Weights,
    rows_by_letter,
    task_row_errors,
)

RATE = 500.0


def test_the_default_weights_are_the_papers() -> None:
    assert (PAPER_WEIGHTS.H, PAPER_WEIGHTS.M, PAPER_WEIGHTS.L, PAPER_WEIGHTS.smooth) == (H, M, L, TELEOP_SMOOTHING)
    assert Weights() == PAPER_WEIGHTS and "the paper's" in PAPER_WEIGHTS.describe()
    assert Weights.from_json(json.loads(json.dumps(Weights(L=0.05).to_json()))) == Weights(L=0.05)
    # The paper's task, built with the weights spelled out, is the task built without them.
    default = build_task(Mode.TRANSLATE_GAZE, np.ones(6) * 1e-4, smoothing=TELEOP_SMOOTHING)
    spelled = build_task(Mode.TRANSLATE_GAZE, np.ones(6) * 1e-4, smoothing=TELEOP_SMOOTHING, weights=Weights())
    assert [type(t) for t in default.objectives] == [type(t) for t in spelled.objectives]
    for a, b in zip(default.objectives, spelled.objectives, strict=True):
        assert a is b or np.array_equal(a.weights, b.weights)  # the shared terms are the same objects
    np.testing.assert_array_equal(default.objectives[0].weights, [H, H, H, L, L, H])


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("L", -0.01),
        ("L", 0.0),
        ("H", math.nan),
        ("M", math.inf),
        ("H", 1e9),
        ("L", WEIGHT_MIN / 2),
        ("smooth", -1.0),
        ("smooth", SMOOTH_MAX * 2),
        ("L", "0.01"),
        ("H", True),
    ],
)
def test_a_bad_weight_is_refused_with_its_name_and_why(field: str, value: object) -> None:
    with pytest.raises(ValueError, match=f"weights refused: {field} = "):
        Weights(**{field: value})  # type: ignore[arg-type]


def test_the_range_is_closed_and_smoothness_may_be_zero() -> None:
    Weights(H=WEIGHT_MAX, M=WEIGHT_MIN, L=WEIGHT_MIN, smooth=0.0)
    Weights(H=WEIGHT_MIN, M=WEIGHT_MAX, L=WEIGHT_MAX, smooth=SMOOTH_MAX)
    with pytest.raises(ValueError, match="H, M, L and smooth"):
        Weights.from_json({"H": 1.0, "L": 0.01})


def test_rows_by_letter_measures_rotations_as_arcs_at_the_gaze_distance() -> None:
    D = 0.05
    rows = rows_by_letter("HHHLLH", [3e-3, 4e-3, 0, 0.02, 0, 0.01], D)
    assert rows["H"] == pytest.approx(math.hypot(5e-3, 0.01 * D)) and rows["L"] == pytest.approx(0.02 * D)
    assert rows["M"] == 0.0
    # Zoom's rows are those of its camera-frame objective: a gaze error along its z is the camera's z.
    zoom = task_row_errors(Mode.ZOOM_GAZE.spec, [0, 0, 1e-3, 0, 0, 0], D)
    assert zoom["H"] == pytest.approx(1e-3) and zoom["L"] == pytest.approx(0.0, abs=1e-15)


def _one_step_residual(mode: Mode, low_weight: float) -> dict[str, float]:
    """The H- and L-row residual of ‖W_f (ᶠJ Δq − Δᶠx_d)‖ after one Fig. 4 step at L = low_weight."""
    sim = Simulation(dt=0.05)
    spec, D = mode.spec, sim.geometry.gaze_distance
    command = CAPTION_INCREMENTS[mode]
    report = sim.step(build_task(mode, command, gaze_distance=D, weights=Weights(L=low_weight)))
    assert report.qp.ok
    J = report.kinematics.jacobians[spec.frame]
    residual = J @ report.qp.dq - spec.in_frame(command, spec.frame, D)
    return rows_by_letter(spec.objectives[spec.frame], residual, D)


@pytest.mark.parametrize("mode", [Mode.TRANSLATE_GAZE, Mode.ZOOM_GAZE, Mode.PIVOT_GAZE])
def test_raising_L_shrinks_the_L_rows_error_against_the_H_rows(mode: Mode) -> None:
    """Section 4: the weights "force errors in certain DOF to become smaller at the expense of errors
    in other DOF". One QP step of a task the arm is deficient for, at L from 1e-3 to H."""
    residuals = [_one_step_residual(mode, low) for low in (1e-3, 1e-2, 1e-1, 1.0)]
    ratios = [r["L"] / r["H"] for r in residuals]
    assert all(b < a for a, b in itertools.pairwise(ratios)), ratios
    assert residuals[-1]["H"] > residuals[0]["H"]  # the H rows pay for it
    assert residuals[-1]["L"] <= residuals[0]["L"] * (1 + 1e-9)


def test_rotate_view_stays_exact_at_the_papers_weights_and_degrades_as_L_nears_H() -> None:
    """θ7 alone can turn the image: the only error is the minimum-motion pull, (L/H)² of the step."""
    small, large = _one_step_residual(Mode.ROTATE_VIEW, 1e-2), _one_step_residual(Mode.ROTATE_VIEW, 1.0)
    D, step = Simulation().geometry.gaze_distance, CAPTION_INCREMENTS[Mode.ROTATE_VIEW][5]
    assert small["H"] < 1e-3 * D * step and large["H"] > 100 * small["H"]


# The corners of the allowed range (H and L each at either end; M and the smoothness low or high).
CORNERS = [
    Weights(H, M, low, smooth)
    for H, low, (M, smooth) in itertools.product(
        (WEIGHT_MIN, WEIGHT_MAX), (WEIGHT_MIN, WEIGHT_MAX), ((WEIGHT_MIN, 0.0), (WEIGHT_MAX, SMOOTH_MAX))
    )
]
# A full-speed jog per mode, 3 s long: pan up and zoom out run into a joint limit and the insertion range.
INTO_LIMITS = {Mode.TRANSLATE_GAZE: "up", Mode.ZOOM_GAZE: "out", Mode.ROTATE_VIEW: "left", Mode.PIVOT_GAZE: "up"}


@pytest.mark.slow
@pytest.mark.parametrize("mode", list(INTO_LIMITS))
def test_the_fulcrum_and_the_joint_limits_hold_at_every_corner_of_the_weights(mode: Mode, geometry) -> None:  # type: ignore[no-untyped-def]
    """Eq. (6) on ᶠJ Δq, the joint range and the port on the plant, in every cycle of a long full-speed
    jog at each corner of the allowed weights; every QP solves."""
    direction = mode.spec.jog[INTO_LIMITS[mode]]
    blocked = 0
    for weights in CORNERS:
        teleop = Teleoperator(Simulation(dt=0.02))
        for command in (cmd.SetMode(mode), cmd.SetSpeed(1.0), cmd.SetHorizon(True), cmd.SetWeights(weights)):
            assert teleop.submit(command) is None
        for _ in range(150):
            teleop.submit(cmd.Jog(direction))
            report = teleop.cycle()
            cycle = report.cycle_report
            assert cycle.qp.ok, (weights, cycle.qp.status, cycle.qp.detail)
            fulcrum_xy = (cycle.context.fulcrum_jacobian @ cycle.qp.dq)[:2]
            assert np.linalg.norm(fulcrum_xy) <= FULCRUM_EPSILON * (1 + 1e-6)
            assert np.all(cycle.q >= geometry.q_min - 1e-12) and np.all(cycle.q <= geometry.q_max + 1e-12)
            assert cycle.plant.port_distance <= 1e-9
            blocked += bool(report.blocked_by)
    if mode in (Mode.TRANSLATE_GAZE, Mode.ZOOM_GAZE):
        assert blocked, "no run reached a limit: the test would not see one broken"


def test_a_weights_command_that_is_not_weights_is_refused_and_changes_nothing() -> None:
    teleop = Teleoperator(Simulation(dt=1 / RATE))
    assert teleop.submit(cmd.SetWeights(Weights(L=0.2))) is None
    refusal = teleop.submit(cmd.SetWeights({"H": -1}))  # type: ignore[arg-type]  # what a bad decoder could hand over
    assert refusal and "Weights" in refusal
    assert teleop.weights == Weights(L=0.2) and teleop.settings()["weights"]["L"] == 0.2
    teleop.submit(cmd.Jog((1, 0)))
    assert teleop.cycle().cycle_report.qp.ok  # the loop goes on, at the weights in force
    # A session recorded before the weights were live ran at the paper's.
    settings = teleop.settings()
    del settings["weights"]
    teleop.apply_settings(settings)
    assert teleop.weights == PAPER_WEIGHTS


def test_a_forged_nan_weight_only_holds_the_arm_still() -> None:
    """Weights cannot be made bad, but if one were (past its validation), the QP refuses the
    problem as non-finite and the arm holds: nothing non-finite reaches the plant."""
    forged = object.__new__(Weights)
    for name, value in (("H", math.nan), ("M", M), ("L", L), ("smooth", TELEOP_SMOOTHING)):
        object.__setattr__(forged, name, value)
    teleop = Teleoperator(Simulation(dt=1 / RATE))
    q0 = teleop.sim.plant.q
    teleop.weights = forged
    teleop.submit(cmd.Jog((1, 0)))
    report = teleop.cycle()
    assert report.cycle_report.qp.status == "non_finite" and report.refusal
    np.testing.assert_array_equal(teleop.sim.plant.q, q0)
    teleop.submit(cmd.SetWeights(PAPER_WEIGHTS))
    teleop.submit(cmd.Jog((1, 0)))
    assert teleop.cycle().cycle_report.qp.ok


def test_changing_a_weight_changes_the_motion_and_the_row_errors_follow() -> None:
    """The teleoperator's per-cycle H/L split (the GUI's trade-off plot) moves as the paper says."""
    ends = {}
    for low in (1e-3, 1.0):
        teleop = Teleoperator(Simulation(dt=1 / RATE))
        teleop.submit(cmd.SetMode(Mode.PIVOT_GAZE))
        teleop.submit(cmd.SetWeights(Weights(L=low)))
        for _ in range(200):
            teleop.submit(cmd.Jog((1, 0)))
            report = teleop.cycle()
        h, m, low_rows = report.row_errors
        assert m == 0.0 and h > 0 and low_rows > 0
        ends[low] = (h, low_rows, report.cycle_report.q)
    assert ends[1.0][1] / ends[1.0][0] < 0.1 * ends[1e-3][1] / ends[1e-3][0]
    assert not np.array_equal(ends[1.0][2], ends[1e-3][2])


def _record(path: Path, start_weights: Weights | None = None) -> None:
    loop = ControlLoop(Teleoperator(Simulation(dt=1 / RATE)), RATE)
    if start_weights is not None:
        loop.submit(cmd.SetWeights(start_weights))
        loop.run_cycles(1)
    loop.record(path)
    loop.submit(cmd.SetMode(Mode.PIVOT_GAZE))
    for k in range(12):
        if k == 4:
            loop.submit(cmd.SetWeights(Weights(L=0.3, smooth=1.0)))  # while driving
        if k == 8:
            loop.submit(cmd.SetWeights(PAPER_WEIGHTS))  # the reset button
        loop.submit(cmd.Jog((1, 0)))
        loop.run_cycles(50)
    loop.stop()


@pytest.mark.parametrize("start", [None, Weights(L=0.05)], ids=["from-the-papers", "from-other-weights"])
def test_a_session_that_changes_the_weights_replays_bit_for_bit(tmp_path: Path, start: Weights | None) -> None:
    path = tmp_path / "weights.jsonl"
    _record(path, start)
    session = read_session(path)
    kinds = [type(c).__name__ for _, c in session.commands]
    assert kinds.count("SetWeights") == 2 + (start is not None)
    if start is not None:  # the recording starts with them, so that an older reader refuses the file
        assert session.commands[0] == (0, cmd.SetWeights(start))
        assert session.header.settings["weights"] == start.to_json()
    result = replay_headless(session)
    assert result.identical and result.checkpoints_compared == 1, result.mismatches
    # The comparison can fail: another L in the file gives other states.
    text = path.read_text().replace('"L": 0.3', '"L": 0.02')
    path.write_text(text)
    assert not replay_headless(read_session(path)).identical


def _fig4(out: Path, *options: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "hisar.experiments.fig4", "--out", str(out), *options],
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_hisar_fig4_sweeps_L_into_a_table_whose_errors_trade_as_section_4_says(tmp_path: Path) -> None:
    result = _fig4(tmp_path, "--steps", "10", "--sweep-L", "0.003", "0.3")
    assert result.returncode == 0, result.stdout + result.stderr
    assert "| task | L | H rows (mm) | L rows (mm) |" in result.stdout
    with (tmp_path / "sweep-L.csv").open(newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert tuple(rows[0]) == SWEEP_COLUMNS and len(rows) == 2 * len(CAPTION_INCREMENTS)
    by = {(r["task"], float(r["low_weight"])): r for r in rows}
    for mode in CAPTION_INCREMENTS:
        low, high = by[(mode.value, 0.003)], by[(mode.value, 0.3)]
        assert float(high["L_over_H"]) < float(low["L_over_H"]), mode
        assert float(high["H_rows_mm"]) > float(low["H_rows_mm"]), mode
        assert low["qp_failures"] == high["qp_failures"] == "0"
    pivot_low, pivot_high = by[("pivot-gaze", 0.003)], by[("pivot-gaze", 0.3)]
    assert float(pivot_high["L_rows_mm"]) < 0.1 * float(pivot_low["L_rows_mm"])
    assert (tmp_path / "sweep-L.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("value", ["0", "-0.01", "nan", "1e9"])
def test_hisar_fig4_refuses_a_bad_L_to_sweep(tmp_path: Path, value: str, capsys) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(SystemExit) as exit_:
        fig4_main(["--out", str(tmp_path), "--sweep-L", "0.01", value])
    assert exit_.value.code == 2 and "weights refused: L" in capsys.readouterr().err
    assert not (tmp_path / "sweep-L.csv").exists()
