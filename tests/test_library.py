"""The public library API: ``from hisar import ...``, and the README's example runs and says what it should."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np

import hisar

README = Path(__file__).resolve().parent.parent / "README.md"


def _readme_example() -> str:
    text = README.read_text(encoding="utf-8")
    section = text.split("## Using the library", 1)[1].split("\n## ", 1)[0]
    (code,) = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    return code


def test_every_public_name_exists_and_none_is_the_server():
    assert len(set(hisar.__all__)) == len(hisar.__all__)
    for name in hisar.__all__:
        assert getattr(hisar, name) is not None, name
    for name in ("Geometry", "Robot", "Plant", "Controller", "FulcrumEstimator", "Simulation", "Teleoperator"):
        assert name in hisar.__all__
    result = subprocess.run(
        [sys.executable, "-c", "import sys, hisar; print('viser' in sys.modules)"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.stdout.strip() == "False", result.stderr


def test_the_readme_example_runs_and_prints_a_sane_fulcrum_motion():
    result = subprocess.run([sys.executable, "-c", _readme_example()], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    lines = result.stdout.splitlines()

    def numbers(prefix: str) -> np.ndarray:
        (line,) = [ln for ln in lines if ln.startswith(prefix)]
        return np.array(re.findall(r"[-+]?\d+\.?\d*(?:e[-+]?\d+)?", line.split(":", 1)[1]), dtype=float)

    gaze = numbers("gaze point moved")  # mm: 100 cycles of 10 µm along x
    assert 0.9 <= gaze[0] <= 1.01 and np.all(np.abs(gaze[1:]) <= 0.05 * gaze[0])
    fulcrum = numbers("fulcrum moved")  # µm: Eq. 6 holds x, y to ε_f = 0.1 µm a cycle, 100 cycles
    assert fulcrum.shape == (3,) and np.all(np.abs(fulcrum[:2]) <= 100 * 0.1)
    assert abs(fulcrum[2]) < 1e3  # the slide through the port: far less than the 1 mm the gaze moved
    (port,) = numbers("true port off")
    assert 0 <= port <= 1e-9
