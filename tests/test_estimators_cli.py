"""hisar-estimators: the CLI contract (CSV columns and rows, the PNG, the RMS table)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

from hisar.estimator import ESTIMATORS
from hisar.experiments.estimators import COLUMNS, ROW_HZ, main
from hisar.port import PORT_MODELS


def test_hisar_estimators_writes_the_csv_and_the_png(tmp_path: Path, capsys):
    script = tmp_path / "short.script"
    script.write_text("mode pan\nspeed 100\njog right 0.4\njog up 0.4\n")
    out = tmp_path / "out"
    assert main(["--out", str(out), "--script", str(script), "--rate", "250"]) == 0
    with (out / "estimators.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert tuple(rows[0]) == COLUMNS
    pairs = {(r["port_model"], r["estimator"]) for r in rows}
    assert pairs == {(m, e) for m in PORT_MODELS for e in ESTIMATORS}
    for pair in pairs:
        mine = [r for r in rows if (r["port_model"], r["estimator"]) == pair]
        t = [float(r["t"]) for r in mine]
        assert t == sorted(t) and t[0] == 0.0
        assert len(mine) >= 0.8 * ROW_HZ * 0.8  # 50 Hz over the two 0.4 s jogs, at least
        errors = [float(r["lambda_error_m"]) for r in mine]
        assert all(math.isfinite(e) for e in errors)
        assert abs(errors[0]) <= 1e-3  # λ̂ starts at the true λ (one cycle of noisy readings later)
    png = out / "estimators.png"
    assert png.stat().st_size > 10_000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    printed = capsys.readouterr().out
    for model in PORT_MODELS:
        for name in ESTIMATORS:
            assert any(line.startswith(model) and name in line for line in printed.splitlines())


def test_the_entry_point_is_registered():
    import importlib
    import re

    pyproject = (Path(__file__).parents[1] / "pyproject.toml").read_text()
    (target,) = re.findall(r'^hisar-estimators = "(.+)"$', pyproject, flags=re.M)  # (tomllib is 3.11+)
    module, _, function = target.partition(":")
    assert getattr(importlib.import_module(module), function) is main
