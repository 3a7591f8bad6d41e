"""Every script in examples/ runs as a researcher runs it (``python examples/NAME.py`` from the
repository's root) and prints or writes what its docstring says."""

from __future__ import annotations

import ast
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"
TESTED = {"custom_mode", "drive_robot", "figure4", "fulcrum_estimators", "record_replay", "view_task_plot"}
NUMBER = r"[-+]?\d+\.?\d*(?:e[-+]?\d+)?"


def run(name: str, *args: str) -> str:
    result = subprocess.run(
        [sys.executable, f"examples/{name}.py", *args], cwd=ROOT, capture_output=True, text=True, timeout=600
    )
    assert result.returncode == 0, result.stderr
    return result.stdout


def numbers(line: str) -> list[float]:
    return [float(v) for v in re.findall(NUMBER, line)]


def line_of(out: str, prefix: str) -> str:
    (line,) = [ln for ln in out.splitlines() if ln.startswith(prefix)]
    return line


def assert_a_picture(path: Path) -> None:
    """A PNG of a real plot: not tiny, and drawn on (more than a blank canvas's few colours)."""
    assert path.stat().st_size > 10_000
    with Image.open(path) as image:
        assert image.width >= 600 and image.height >= 300
        assert len(image.convert("RGB").getcolors(maxcolors=1 << 20) or ()) > 50


def test_every_example_is_tested_short_documented_and_has_a_typed_main() -> None:
    found = {path.stem for path in EXAMPLES.glob("*.py")}
    assert found == TESTED
    for name in found:
        source = (EXAMPLES / f"{name}.py").read_text(encoding="utf-8")
        assert len(source.splitlines()) < 80, name
        tree = ast.parse(source)
        assert ast.get_docstring(tree), name
        (main,) = [n for n in tree.body if isinstance(n, ast.FunctionDef) and n.name == "main"]
        assert main.returns is not None, name
        private = re.findall(r"hisar[\w.]*\._\w+|from hisar[\w.]* import [^\n]*\b_\w+", source)
        assert not private, (name, private)


@pytest.mark.slow
def test_drive_robot_keeps_the_port_and_comes_back_home_and_to_the_stored_view() -> None:
    out = run("drive_robot")
    gaze = {label: np.array(numbers(line_of(out, label).split(":", 1)[1])[:3]) for label in
            ("start", "zoomed in", "panned", "home", "view 1")}  # fmt: skip
    assert np.linalg.norm(gaze["zoomed in"] - gaze["start"]) > 5  # mm: a second of zoom moved it
    assert np.linalg.norm(gaze["panned"] - gaze["zoomed in"]) > 5
    assert np.linalg.norm(gaze["home"] - gaze["start"]) < 0.1
    assert np.linalg.norm(gaze["view 1"] - gaze["zoomed in"]) < 0.1
    (worst,) = numbers(line_of(out, "largest port distance").split(":", 1)[1])
    assert 0 <= worst < 1e-9


@pytest.mark.slow
def test_view_task_plot_tracks_the_circle_holds_the_port_and_writes_the_plot(tmp_path: Path) -> None:
    out = run("view_task_plot", "--out", str(tmp_path))
    assert_a_picture(tmp_path / "view_task.png")
    (miss,) = numbers(line_of(out, "1500 cycles").split(":", 1)[1])
    assert miss < 0.05  # mm, of a 10 mm circle
    sideways, along = numbers(line_of(out, "the point at the port"))
    assert sideways * 1e-3 < 0.01 * along  # µm against mm: Eq. 6 holds x, y, z is free
    assert float(line_of(out, "largest true port distance").split(":")[1].split()[0]) < 1e-9


@pytest.mark.slow
def test_figure4_passes_every_section4_statement_and_writes_the_figure(tmp_path: Path) -> None:
    out = run("figure4", "--out", str(tmp_path))
    verdicts = [ln for ln in out.splitlines() if ln.startswith(("[PASS]", "[FAIL]"))]
    assert len(verdicts) == 5 and all(v.startswith("[PASS]") for v in verdicts), verdicts
    assert_a_picture(tmp_path / "fig4.png")
    assert len(list(tmp_path.glob("*.csv"))) == 4


@pytest.mark.slow
def test_fulcrum_estimators_rank_as_measured_and_the_wall_model_meets_the_target() -> None:
    out = run("fulcrum_estimators")
    table = {ln.split()[0]: numbers(ln) for ln in out.splitlines() if ln.split()[:1] in (["two-line"],
             ["least-squares"], ["wall-model"])}  # fmt: skip
    ideal = {name: values[0] for name, values in table.items()}
    compliant = {name: values[1] for name, values in table.items()}
    assert compliant["wall-model"] < compliant["least-squares"] < compliant["two-line"]
    assert compliant["wall-model"] < 0.5  # mm: the target
    assert ideal["least-squares"] < ideal["two-line"]  # noise alone ruins Fig. 3's two lines


@pytest.mark.slow
def test_custom_mode_is_registered_and_moves_the_gaze_along_x_only() -> None:
    out = run("custom_mode")
    assert "x-pan" in line_of(out, "modes:").split(", ")[-1]
    assert line_of(out, "mode in force").startswith("mode in force: x-pan;")
    x, y, z = numbers(line_of(out, "gaze point moved").split(":", 1)[1])
    assert 4.5 < x < 5.1  # mm: 1 s at 5 mm/s, with the 0.15 s ramps
    assert abs(y) < 0.05 * x and abs(z) < 0.05 * x


@pytest.mark.slow
def test_record_replay_is_bit_exact_and_a_tampered_file_is_caught(tmp_path: Path) -> None:
    out = run("record_replay", "--out", str(tmp_path))
    assert (tmp_path / "session.jsonl").exists() and (tmp_path / "tampered.jsonl").exists()
    replay = line_of(out, "replay:")
    assert "identical True" in replay and numbers(replay)[0] >= 3
    assert "identical False" in line_of(out, "tampered replay:")
