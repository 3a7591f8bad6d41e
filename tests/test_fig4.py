"""hisar-fig4 reproduces what Section 4 says of Fig. 4."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from hisar.experiments.fig4 import COLUMNS, read_csv
from hisar.experiments.section4 import check_section4
from hisar.tasks import Mode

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


def test_lambda_error_option_starts_the_estimate_off(tmp_path):
    result = subprocess.run(
        [
            sys.executable,
            "-m",
            "hisar.experiments.fig4",
            "--out",
            str(tmp_path),
            "--steps",
            "10",
            "--lambda-error",
            "0.02",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode in (0, 1), result.stderr  # the Section 4 verdicts may differ with a wrong λ̂
    cols = read_csv(tmp_path / "translate-gaze.csv")
    assert np.isclose(cols["lambda_est"][0] - cols["lambda_true"][0], 0.02)
    assert np.max(cols["port_distance"]) <= 1e-9
