"""The shared status readouts: the mode and motion, the loop's timing, the QP, the port and the
estimators, the joints against their limits, and the last refusal and the watchdog's alarm.
"""

from __future__ import annotations

import numpy as np
import viser

from app.loop.rings import LoopStats
from app.loop.served import ServedLoop
from app.panel.labels import MODE_LABELS
from app.scene.port_view import estimates
from hisar.geometry import Geometry
from hisar.monitor import InvariantMonitor
from hisar.simulation import CycleReport
from hisar.teleop import TeleopReport
from hisar.weights import Weights


def _qp_times(stats: LoopStats) -> str:
    if not np.isfinite(stats.qp_median):
        return "none lately (at rest the arm holds without a QP)"
    return f"{stats.qp_median * 1e6:.0f} µs median, {stats.qp_p99 * 1e6:.0f} µs p99"


def _overruns(stats: LoopStats) -> str:
    """The count and the share of all cycles: a count alone grows with uptime and alarms for nothing."""
    share = 100.0 * stats.overruns / stats.cycles if stats.cycles else 0.0
    return f"{stats.overruns} overruns ({share:.2g} % of {stats.cycles} cycles)"


def _bar(value: float, low: float, high: float, width: int = 12) -> str:
    filled = round(float(np.clip((value - low) / (high - low), 0, 1) * (width - 1)))
    return "".join("●" if i == filled else "·" for i in range(width))


def _invariants(monitor: InvariantMonitor | None) -> str:
    if monitor is None:
        return "not checked"
    if monitor.broken:
        return "⚠ " + "; ".join(monitor.broken)
    return f"all held, {monitor.steps} cycles checked"


def port_rows(cycle: CycleReport) -> list[str]:
    """The status panel's rows: the port model and its push, each estimator's error against the true λ."""
    plant = cycle.plant
    force = float(np.linalg.norm(plant.wall_force)) if plant.wall_force is not None else 0.0
    port = "a fixed point" if plant.port_model == "ideal" else f"pushed with {force:.2f} N"
    lam = plant.lambda_true
    errors = " · ".join(f"{u.name} {abs(u.lambda_hat - lam) * 1e3:.2f} mm" for u in estimates(cycle))
    return [f"| port ({plant.port_model}) | {port} |", f"| λ̂ errors | {errors} |"]


def status_markdown(
    report: TeleopReport,
    stats: LoopStats,
    geometry: Geometry,
    nominal_hz: float,
    monitor: InvariantMonitor | None,
    priority: str,
    weights: Weights | None = None,
) -> str:
    cycle = report.cycle_report
    lam_hat, lam_true = cycle.estimator.lambda_hat, cycle.plant.lambda_true
    lines = [
        f"**Mode** {MODE_LABELS[report.mode]} · **motion** {report.motion}",
        "",
        "| | |",
        "|---|---|",
        f"| rate | {stats.rate_hz:.0f} Hz of {nominal_hz:.0f}, {_overruns(stats)} |",
        f"| scheduling | {priority} |",
        f"| cycle | {stats.cycle_median * 1e6:.0f} µs median, {stats.cycle_p99 * 1e6:.0f} µs p99 |",
        f"| QP solve | {_qp_times(stats)} |",
        f"| QP status | {cycle.qp.status} |",
        *([f"| weights | {weights.describe()} |"] if weights is not None else []),
        f"| port ↔ axis | {cycle.plant.port_distance * 1e9:.2f} nm |",
        f"| λ̂ / λ | {lam_hat * 1e3:.1f} / {lam_true * 1e3:.1f} mm (error {abs(lam_hat - lam_true) * 1e3:.2f} mm) |",
        *port_rows(cycle),
        f"| singularity | wrist {report.singularity_distance * 1e3:.0f} mm from the torso axis |",
        f"| invariants | {_invariants(monitor)} |",
        "",
        "| joint | angle | range |",
        "|---|---|---|",
    ]
    q = cycle.q
    arm = geometry.arm_spec  # 7 or 8 joints
    for i, name in enumerate(arm.joint_names):
        lo, hi = np.rad2deg(geometry.q_min[i]), np.rad2deg(geometry.q_max[i])
        tag = " *(passive)*" if i in arm.passive_joints else ""
        lines.append(
            f"| {arm.symbols[i]} {name}{tag} | {np.rad2deg(q[i]):6.1f}° "
            f"| {lo:.0f}° {_bar(np.rad2deg(q[i]), lo, hi)} {hi:.0f}° |"
        )
    if report.motion == "stopped":
        lines += ["", f"**Stopped** ({report.stopped}): the driver must press Resume."]
    if report.blocked_by:
        lines += ["", f"**Blocked:** {', '.join(report.blocked_by)}"]
    return "\n".join(lines)


class StatusPanel:
    """Shared readouts: the status table, the last refusal, the watchdog's alarm (the plots: app/panel/plots.py)."""

    def __init__(self, server: viser.ViserServer, loop: ServedLoop, geometry: Geometry) -> None:
        self.loop = loop
        self.geometry = geometry
        gui = server.gui
        with gui.add_folder("Status", order=3):
            self.alarm = gui.add_markdown("")  # the watchdog's: set from its thread, at once
            self.refusal = gui.add_markdown("")
            self.text = gui.add_markdown("starting…")

    def show_watchdog(self, text: str) -> None:
        self.alarm.content = text

    def show_refusal(self, text: str) -> None:
        self.refusal.content = f"⚠ **{text}**" if text else ""

    def update_text(self, report: TeleopReport) -> None:
        loop = self.loop
        weights = loop.settings().get("weights")
        self.text.content = status_markdown(
            report,
            loop.stats(),
            self.geometry,
            loop.rate_hz,
            loop.monitor,
            loop.priority,
            Weights.from_json(weights) if weights is not None else None,
        )
