"""Exports of a session (recorded or scripted): CSV for analysis, a PNG of it, a .viser recording.

The .viser file is a recording of scene messages that viser's own client plays back from a static
web server, with no Python running: copy ``viser/client/build/index.html`` next to it and open
``index.html?playbackPath=recording.viser``.
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import viser

from app.scene.overview import SceneView
from hisar.teleop import Teleoperator, TeleopReport
from hisar.transforms import make_pose, rotation_from_vector, rotation_vector

CSV_COLUMNS = (
    ["t"]
    + [f"q{i}" for i in range(1, 8)]
    + [f"gaze_{k}" for k in ("x", "y", "z", "rx", "ry", "rz")]
    + [f"desired_{k}" for k in ("x", "y", "z", "rx", "ry", "rz")]
    + ["lambda_hat", "lambda_true", "port_distance", "qp_status", "tissue_distance"]
)


def _pose6(T: np.ndarray) -> list[float]:
    return [*T[:3, 3].tolist(), *rotation_vector(T[:3, :3]).tolist()]


class CsvExporter:
    """Per-cycle rows, sampled at ``sample_hz``: time, q, gaze pose, desired gaze pose, λ̂, port distance,
    the QP's status and the scope's distance to the nearest tissue (nan without a tissue clearance)."""

    def __init__(self, path: Path | str, rate_hz: float, sample_hz: float = 50.0) -> None:
        self.path = Path(path)
        self.dt = 1.0 / rate_hz
        self.every = max(1, round(rate_hz / sample_hz))
        self._file = self.path.open("w", newline="", encoding="utf-8")
        self._writer = csv.writer(self._file)
        self._writer.writerow(CSV_COLUMNS)
        self._desired: np.ndarray | None = None

    def __call__(self, report: TeleopReport) -> None:
        cycle = report.cycle_report
        actual = cycle.kinematics_after.poses["g"]
        if report.motion in ("idle", "stopped") or self._desired is None:
            self._desired = actual
        else:  # the commanded increments, accumulated in the gaze frame
            d = report.delta_g_x_d
            self._desired = self._desired @ make_pose(rotation_from_vector(d[3:]), d[:3])
        if report.cycle % self.every:
            return
        tissue = report.tissue.distance if report.tissue is not None else None
        self._writer.writerow(
            [f"{report.cycle * self.dt:.4f}"]
            + [repr(float(v)) for v in [*cycle.q, *_pose6(actual), *_pose6(self._desired)]]
            + [repr(float(v)) for v in (cycle.estimator.lambda_hat, cycle.plant.lambda_true, cycle.plant.port_distance)]
            + [cycle.qp.status if cycle.plant.status == "ok" else f"plant_{cycle.plant.status}"]
            + [repr(float("nan") if tissue is None else tissue)]  # m, the scope to the nearest tissue
        )

    def close(self) -> None:
        self._file.close()


def plot_csv(csv_path: Path | str, png_path: Path | str) -> None:
    """Four panels: joints, gaze position (actual thick, desired thin), λ̂ error, port distance."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    with Path(csv_path).open(encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ValueError(f"{csv_path}: no rows to plot")
    col = {k: np.array([float(r[k]) for r in rows]) for k in CSV_COLUMNS if k != "qp_status"}
    t = col["t"]
    fig, axes = plt.subplots(4, 1, figsize=(9, 10), sharex=True)
    for i in range(1, 8):
        axes[0].plot(t, np.rad2deg(col[f"q{i}"]), label=f"θ{i}")
    axes[0].set_ylabel("joint (°)")
    axes[0].legend(ncol=7, fontsize=7)
    for k, color in zip("xyz", ("C3", "C2", "C0"), strict=True):
        axes[1].plot(t, col[f"gaze_{k}"] * 1e3, color=color, lw=2, label=f"gaze {k}")
        axes[1].plot(t, col[f"desired_{k}"] * 1e3, color=color, lw=0.8, ls="--", label=f"desired {k}")
    axes[1].set_ylabel("gaze position (mm)")
    axes[1].legend(ncol=3, fontsize=7)
    axes[2].plot(t, (col["lambda_hat"] - col["lambda_true"]) * 1e3)
    axes[2].set_ylabel("λ̂ − λ (mm)")
    axes[3].plot(t, col["port_distance"] * 1e9)
    axes[3].set_ylabel("port ↔ axis (nm)")
    axes[3].set_xlabel("time (s)")
    fig.tight_layout()
    fig.savefig(png_path, dpi=110)
    plt.close(fig)


class ViserExporter:
    """Scene frames at ``fps`` into viser's scene serializer (a local, unexposed server builds them)."""

    def __init__(self, teleop: Teleoperator, rate_hz: float, fps: float = 15.0) -> None:
        self.server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
        self.server.scene.set_up_direction("+z")
        sim = teleop.sim
        self.scene = SceneView(self.server, sim.geometry, sim.plant.port)
        self.serializer = self.server.get_scene_serializer()
        self.every = max(1, round(rate_hz / fps))
        self.frame_time = self.every / rate_hz

    def __call__(self, report: TeleopReport) -> None:
        if report.cycle % self.every == 0:
            self.scene.update(report)
            self.serializer.insert_sleep(self.frame_time)

    def write(self, path: Path | str) -> int:
        data = self.serializer.serialize()
        Path(path).write_bytes(data)
        self.server.stop()
        return len(data)
