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


def test_the_phases_split_the_error_by_what_the_plant_did(tmp_path: Path):
    """The ideal port's pivot never moves, so it never sinks; a pan drags the compliant wall, whose
    pivot sinks as it is pushed; a wait is rest. The phases partition the rows and their squared errors."""
    import numpy as np

    from hisar.experiments.estimators import PHASES, REST, SINKING, phase_table, run

    script = tmp_path / "pan-wait.script"
    script.write_text("mode pan\nspeed 100\njog right 0.4\nwait 0.3\n")
    runs = {model: run(model, "least-squares", [script], math.radians(0.005), 250.0) for model in PORT_MODELS}
    for r in runs.values():
        assert len(r.phase) == len(r.error) and set(r.phase) <= set(PHASES)
        assert r.phase.count(REST) >= 0.8 * ROW_HZ * 0.3  # the wait
    assert SINKING not in runs["ideal"].phase
    sinking = [e for e, p in zip(runs["compliant"].error, runs["compliant"].phase, strict=True) if p == SINKING]
    assert sinking  # the wall was dragged: its pivot sank
    table = phase_table(list(runs.values()))
    total = sum(float(np.sum(np.square(r.error))) for r in runs.values())
    assert total > 0 and all(name in table for name in PHASES)
    for line in table.splitlines()[2:]:  # each row's shares of the squared error add up to 100 %
        shares = [float(cell.split(", ")[1].split("%")[0]) for cell in line.split("(")[1:]]
        assert abs(sum(shares) - 100) <= 2  # rounded to whole percents
