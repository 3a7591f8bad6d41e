"""hisar-fig4 reproduces what Section 4 says of Fig. 4."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace

import numpy as np
import pytest

from hisar.experiments.columns import COLUMNS, read_csv
from hisar.experiments.fig4_runs import run_task, view_task
from hisar.experiments.section4 import check_section4
from hisar.tasks import L, Mode

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def fig4_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("fig4")
    result = subprocess.run(
        [sys.executable, "-m", "hisar.experiments.fig4", "--out", str(out), "--steps", "40"],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    assert "rms" in result.stdout and "final" in result.stdout
    return out


def test_outputs_and_header(fig4_dir):
    for mode in Mode:
        path = fig4_dir / f"{mode.value}.csv"
        header = path.read_text().splitlines()[0].split(",")
        assert header == list(COLUMNS)
        cols = read_csv(path)
        np.testing.assert_array_equal(cols["step"], np.arange(41))
        assert set(cols["qp_status"]) == {"ok"}
        assert np.max(cols["port_distance"]) <= 1e-9
        np.testing.assert_allclose(cols["lambda_est"], cols["lambda_true"], atol=1e-6)
    png = (fig4_dir / "fig4.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 50_000


def test_section4_statements(fig4_dir):
    columns = {m.value: read_csv(fig4_dir / f"{m.value}.csv") for m in Mode}
    for check in check_section4(columns):
        assert check.passed, f"{check.statement}: {check.evidence}"


def test_commanded_trajectories_are_the_captions(fig4_dir):
    t = read_csv(fig4_dir / "translate-gaze.csv")
    assert np.isclose(t["des_x"][20], 0.020) and np.isclose(t["des_y"][20], 0.020) and np.isclose(t["des_x"][40], 0)
    z = read_csv(fig4_dir / "zoom-gaze.csv")
    assert np.isclose(z["des_z"][20], -0.020)  # the gaze frame moves opposite to the camera's +z
    r = read_csv(fig4_dir / "rotate-view.csv")
    assert np.isclose(r["des_rz"][20], 0.2)
    p = read_csv(fig4_dir / "pivot-gaze.csv")
    assert np.isclose(p["des_rx"][20], 0.2) and np.isclose(p["des_ry"][20], 0.2)


def _fig4(out, *options: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "hisar.experiments.fig4", "--out", str(out), *options],
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_lambda_error_run_converges_and_is_judged_after(tmp_path):
    result = _fig4(tmp_path, "--lambda-error", "0.02")
    assert result.returncode == 0, result.stdout + result.stderr
    assert "λ̂ started +20.00 mm off λ and converged" in result.stdout
    cols = read_csv(tmp_path / "translate-gaze.csv")
    assert np.isclose(cols["lambda_est"][0] - cols["lambda_true"][0], 0.02)
    assert np.max(cols["port_distance"]) <= 1e-9
    # Before convergence the point at λ̂ is off the port and swings sideways with every turn: first
    # order, far above ε_f; afterwards only the second-order slide·tan(turn) is left.
    xy = np.linalg.norm(np.diff(np.column_stack([cols["fulcrum_x"], cols["fulcrum_y"]]), axis=0), axis=1)
    assert xy[0] > 1e-5


@pytest.mark.parametrize(
    "options", [("--open-loop",), ("--low-weight", "1e-3"), ("--low-weight", "1e-3", "--open-loop")]
)
def test_section4_holds_open_loop_and_at_another_low_weight(tmp_path, options):
    result = _fig4(tmp_path, *options)
    assert result.returncode == 0, result.stdout + result.stderr
    assert result.stdout.count("[PASS]") == 5


def test_a_first_order_fulcrum_leak_fails_the_fulcrum_check(fig4_dir):
    columns = {m.value: read_csv(fig4_dir / f"{m.value}.csv") for m in Mode}
    leaky = columns["pivot-gaze"]
    leaky["fulcrum_x"] = leaky["fulcrum_x"] + 1e-6 * np.arange(len(leaky["fulcrum_x"]))  # 10 ε_f per step
    (fulcrum,) = [c for c in check_section4(columns) if c.statement.startswith("fulcrum")]
    assert not fulcrum.passed, fulcrum.evidence


def test_zoom_gaze_target_is_the_rigid_transfer_of_the_camera_target(robot, geometry, rng):
    """Appendix I's Δᵍx_d = −Δᶜx_d holds for a pure-z Δᶜx_d only; the rigid transfer holds for any."""
    spec, D = Mode.ZOOM_GAZE.spec, geometry.gaze_distance
    for _ in range(10):
        kin = robot.kinematics(rng.uniform(-0.5, 0.5, 7))
        dq = rng.normal(0, 1e-3, 7)
        d_g, d_c = kin.jacobians["g"] @ dq, kin.jacobians["c"] @ dq
        np.testing.assert_allclose(spec.to_gaze(d_c, D), d_g, atol=1e-12)
        assert np.linalg.norm(-d_c - d_g) > 1e-5  # the negation is wrong for a general motion
    pure_z = np.array([0, 0, 1e-3, 0, 0, 0])
    np.testing.assert_allclose(spec.to_gaze(pure_z, D), -pure_z, atol=1e-15)


def test_closed_loop_zoom_keeps_the_gaze_point_on_its_line(geometry):
    """With the gaze objective given the gaze frame's own target, its sideways drift falls threefold."""
    run = run_task(Mode.ZOOM_GAZE, 50, 0.05, 0.0, open_loop=False, solver="piqp")
    drift = np.sqrt(np.mean((np.array(run.act)[:, 1] - np.array(run.des)[:, 1]) ** 2))
    assert drift < 1.6e-3
    # The same run with Appendix I's −Δᶜx_d for the general 6-vector drifts over 3 mm.
    from hisar.simulation import Simulation
    from hisar.transforms import make_pose, pose_displacement, rotation_from_vector

    sim = Simulation(dt=0.05, solver="piqp")
    g0 = sim.kinematics().poses["g"]
    T_des, errors = g0.copy(), []
    for k in range(50):
        step = np.array([0, 0, -1e-3 if k < 25 else 1e-3, 0, 0, 0])
        T_des = T_des @ make_pose(rotation_from_vector(step[3:]), step[:3])
        wanted_g = pose_displacement(sim.kinematics().poses["g"], T_des)
        command = Mode.ZOOM_GAZE.spec.from_gaze(wanted_g, geometry.gaze_distance)
        task = view_task(Mode.ZOOM_GAZE, command)
        negated = [replace(t, delta_x_d=-command) if getattr(t, "frame", None) == "g" else t for t in task.objectives]
        sim.step(replace(task, objectives=tuple(negated)))
        errors.append(pose_displacement(g0, sim.kinematics().poses["g"])[1] - pose_displacement(g0, T_des)[1])
    assert np.sqrt(np.mean(np.square([0.0, *errors]))) > 2 * drift


def test_low_weight_replaces_every_L_of_appendix_i():
    default, low = (
        view_task(Mode.TRANSLATE_GAZE, np.zeros(6)),
        view_task(Mode.TRANSLATE_GAZE, np.zeros(6), low_weight=1e-3),
    )
    for a, b in zip(default.objectives, low.objectives, strict=True):
        if hasattr(a, "weights"):
            np.testing.assert_array_equal(b.weights, np.where(a.weights == L, 1e-3, a.weights))
    assert any(np.any(o.weights == L) for o in default.objectives if hasattr(o, "weights"))
