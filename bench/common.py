"""Shared pieces: result rows with their targets, percentiles, the table printer."""

from __future__ import annotations

import math
import os
import time
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

Comparison = Literal["<=", ">=", ""]


@dataclass(frozen=True)
class Row:
    """One figure of the report, with its target if it has one."""

    section: str
    metric: str
    value: float
    unit: str
    target: float | None = None
    comparison: Comparison = ""
    note: str = ""

    @property
    def meets(self) -> bool | None:
        """True/False against the target; None when the figure has no target (or is not a number)."""
        if self.target is None or not self.comparison or not math.isfinite(self.value):
            return None if self.target is None or not self.comparison else False
        return self.value <= self.target if self.comparison == "<=" else self.value >= self.target

    def as_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["meets"] = self.meets
        return out


def percentile(values: ArrayLike, p: float) -> float:
    """The p-th percentile of the finite values, NaN when there are none."""
    x = np.asarray(values, dtype=float).ravel()
    x = x[np.isfinite(x)]
    return float(np.percentile(x, p)) if x.size else float("nan")


def summary(values: ArrayLike, scale: float = 1.0) -> dict[str, float]:
    """Median, p95, p99, max and count of ``values * scale`` (for results.json)."""
    x = np.asarray(values, dtype=float).ravel() * scale
    x = x[np.isfinite(x)]
    if not x.size:
        return {"n": 0}
    return {
        "n": int(x.size),
        "median": float(np.median(x)),
        "p95": float(np.percentile(x, 95)),
        "p99": float(np.percentile(x, 99)),
        "max": float(np.max(x)),
        "mean": float(np.mean(x)),
    }


def _fmt(value: float) -> str:
    if not math.isfinite(value):
        return str(value)
    magnitude = abs(value)
    if magnitude == 0:
        return "0"
    if magnitude >= 1e5 or magnitude < 1e-3:
        return f"{value:.3g}"
    if magnitude >= 100:
        return f"{value:.0f}"
    if magnitude >= 10:
        return f"{value:.1f}"
    return f"{value:.3g}"


def format_table(rows: Sequence[Row]) -> str:
    """A plain-text table: section, metric, value, target, verdict, note."""
    header = ("section", "metric", "value", "target", "ok", "note")
    lines = []
    for row in rows:
        target = f"{row.comparison} {_fmt(row.target)} {row.unit}" if row.target is not None else ""
        verdict = {True: "yes", False: "NO", None: ""}[row.meets]
        lines.append((row.section, row.metric, f"{_fmt(row.value)} {row.unit}", target, verdict, row.note))
    widths = [max(len(str(c)) for c in column) for column in zip(header, *lines, strict=True)]
    widths[-1] = 0  # the note column is not padded

    def join(cells: Iterable[str]) -> str:
        return "  ".join(str(c).ljust(w) for c, w in zip(cells, widths, strict=True)).rstrip()

    rule = "  ".join("-" * w for w in widths[:-1]) + "  ----"
    return "\n".join([join(header), rule, *(join(line) for line in lines)])


def _jiffies(pid: int | str) -> int:
    """utime + stime of a process (clock ticks), 0 if it is gone."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
        return 0
    return int(fields[11]) + int(fields[12])


def _machine_jiffies() -> tuple[int, int]:
    """(busy, total) clock ticks over all CPUs since boot."""
    with open("/proc/stat") as f:
        values = [int(v) for v in f.readline().split()[1:]]
    idle = values[3] + values[4]
    return sum(values) - idle, sum(values)


class CpuMonitor:
    """How many cores this benchmark's processes, and everything else, kept busy over an interval."""

    def __init__(self, pids: Sequence[int | str] = ("self",)) -> None:
        self.pids = list(pids)
        self._start = self._read()

    def add(self, pid: int) -> None:
        self.pids.append(pid)
        busy, total, own = self._start
        self._start = (busy, total, own + _jiffies(pid))

    def _read(self) -> tuple[int, int, int]:
        busy, total = _machine_jiffies()
        return busy, total, sum(_jiffies(p) for p in self.pids)

    def cores(self) -> tuple[float, float]:
        """(ours, others) in cores since construction."""
        busy, total, own = self._read()
        b0, t0, o0 = self._start
        cpus = os.cpu_count() or 1
        elapsed = (total - t0) / cpus
        if elapsed <= 0:
            return 0.0, 0.0
        return (own - o0) / elapsed, max(0.0, (busy - b0) - (own - o0)) / elapsed


def background_load(seconds: float = 1.0) -> float:
    """Cores kept busy by other processes over the next ``seconds``."""
    monitor = CpuMonitor()
    time.sleep(seconds)
    return monitor.cores()[1]
