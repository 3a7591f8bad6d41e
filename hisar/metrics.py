"""Study metrics of a teleoperation session: what interface studies of camera holders report.

AutoLap counts camera moves (12.8 against an assistant's 99), ViKY false moves per procedure, AutoCam
the time the instruments are in view (99.84 %). :class:`MetricsCollector` watches a run cycle by cycle
(the commands it applied and each :class:`~hisar.teleop.TeleopReport`) and :func:`summarise` gives,
for the whole run and for each command segment (from one operator action to the next):

- ``duration_s``; ``gaze_path_m`` (the gaze point's path length); ``view_rotation_deg`` (the camera's
  rotation, summed sample to sample);
- ``commands`` (every camera command, holds and drag updates included; not the second instrument's
  moves), ``actions`` (the operator's
  actions: a new jog, a drag, a click, a mode, Home, ...), ``mode_switches``;
- ``target_in_view_s`` / ``target_in_view_fraction`` (the target: the last clicked point, or the second
  instrument's tip in Follow; inside the angle of view), ``centring_error_deg`` (mean and final angle
  of the target off the optical axis, while there is one);
- ``jerk_rms`` / ``jerk_max`` (m/s³, the camera's position, third differences at ``JERK_RATE_HZ``);
- ``fulcrum_excursion_m`` (the largest distance of the fulcrum estimate {f} from the true port),
  ``fulcrum_lateral_travel_m`` (the instrument's sideways motion at {f}, summed: what Eq. 6 bounds
  by ε_f a cycle, the stress on the abdominal wall), ``insertion_range_m`` (how far the scope slid
  through the port) and ``port_distance_max_m`` (the instrument axis from the true port: ~0 at an
  ideal port).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from hisar import commands as cmd
from hisar.follow import FOLLOW, tip_in_image
from hisar.teleop import TeleopReport

MERGE_S = 0.1  # actions closer than this open one segment
JERK_RATE_HZ = 50.0  # third differences at the cycle rate would amplify the solver's last digits


@dataclass
class _Segment:
    label: str
    start: int  # first cycle


@dataclass
class MetricsCollector:
    """Fed by a run: :meth:`commands` with what each cycle applied, then :meth:`__call__` with its report."""

    rate_hz: float
    angle_of_view: float  # rad, the optics' full cone
    port: NDArray[np.float64]  # m, the true port where the plant does not report its pivot
    mode: str  # the mode the run starts in
    segments: list[_Segment] = field(default_factory=list)
    command_cycles: list[int] = field(default_factory=list)
    mode_switch_cycles: list[int] = field(default_factory=list)
    camera: list[NDArray[np.float64]] = field(default_factory=list)  # ᵇT_c after each cycle
    gaze: list[NDArray[np.float64]] = field(default_factory=list)
    centring: list[float] = field(default_factory=list)  # rad off the optical axis; NaN: no target
    in_view: list[bool] = field(default_factory=list)
    fulcrum_error: list[float] = field(default_factory=list)
    port_distance: list[float] = field(default_factory=list)
    lateral: list[float] = field(default_factory=list)  # m, the instrument's sideways motion at {f} this cycle
    insertion: list[float] = field(default_factory=list)  # m, the true λ (how deep the scope is)
    _clicked: NDArray[np.float64] | None = None
    _jogging: tuple[float, ...] | None = None
    _cycle: int = 0

    def commands(self, cycle: int, commands: list[cmd.Command]) -> None:
        """The commands applied at the start of ``cycle`` (all of them; actions open segments)."""
        labels = []
        self._cycle = cycle
        for command in commands:
            if not isinstance(command, cmd.MoveInstrument):  # the other instrument's motion, no camera command
                self.command_cycles.append(cycle)
            label = self._action(command)
            if label:
                labels.append(label)
        if labels:
            if self.segments and self.segments[-1].start == cycle:
                self.segments[-1].label += " + " + " + ".join(labels)
            else:
                self.segments.append(_Segment(" + ".join(labels), cycle))

    def _action(self, command: cmd.Command) -> str | None:
        """The label of an operator action, or None for a command that goes on with one."""
        if isinstance(command, cmd.Jog):
            if command.phase == "release":
                self._jogging = None
                return None
            direction = tuple(round(float(d), 3) for d in command.direction)
            if direction == self._jogging:
                return None  # a renewed hold
            self._jogging = direction
            return f"jog {direction}"
        if isinstance(command, cmd.GizmoTarget):
            return "drag" if command.phase == "start" else None
        if isinstance(command, cmd.CentreOn):
            self._clicked = np.array(command.point, dtype=float)
            return "centre on a point"
        if isinstance(command, cmd.SetMode):
            if command.mode.value != self.mode:
                self.mode_switch_cycles.append(self._cycle)
                self.mode = command.mode.value
            return f"mode {self.mode}"
        if isinstance(command, cmd.MoveInstrument | cmd.HoldLost):
            return None  # the instrument's own motion; the dead-man ends a jog, it is no action
        self._jogging = None if isinstance(command, cmd.Stop | cmd.Home | cmd.GoToView) else self._jogging
        return type(command).__name__

    def __call__(self, report: TeleopReport) -> None:
        after = report.cycle_report.kinematics_after
        c = after.poses["c"]
        self.camera.append(c)
        self.gaze.append(after.poses["g"][:3, 3])
        target = self._target(report)
        if target is None:
            self.centring.append(math.nan)
            self.in_view.append(False)
        else:
            view = tip_in_image(c, target, self.angle_of_view)
            self.centring.append(view.angle)
            self.in_view.append(view.in_view())
        plant = report.cycle_report.plant
        fulcrum = after.fulcrum_pose(report.cycle_report.estimator.lambda_hat)[:3, 3]
        port = plant.pivot if plant.pivot is not None else self.port
        self.fulcrum_error.append(float(np.linalg.norm(fulcrum - port)))
        self.port_distance.append(plant.port_distance)
        self.lateral.append(math.hypot(report.fulcrum_motion[0], report.fulcrum_motion[1]))
        self.insertion.append(plant.lambda_true)

    def series(self) -> dict[str, list[float]]:
        """Per cycle: the gaze point's speed (m/s), the target's angle off axis (°, NaN: none), ‖f̂ − port‖ (m)."""
        gaze = np.array(self.gaze).reshape(-1, 3)
        speed = np.linalg.norm(np.diff(gaze, axis=0, prepend=gaze[:1]), axis=1) * self.rate_hz
        return {
            "gaze_speed": speed.tolist(),
            "centring_deg": np.degrees(self.centring).tolist(),
            "fulcrum_error": list(self.fulcrum_error),
        }

    def _target(self, report: TeleopReport) -> NDArray[np.float64] | None:
        if report.instrument is not None and report.mode.value == FOLLOW.name:
            return np.asarray(report.instrument.tip, dtype=float)
        return self._clicked


def _rotation_angle(Ra: NDArray[np.float64], Rb: NDArray[np.float64]) -> float:
    cos = (np.trace(Ra.T @ Rb) - 1.0) / 2.0
    return math.acos(min(1.0, max(-1.0, float(cos))))


def _jerk(positions: NDArray[np.float64], dt: float) -> NDArray[np.float64]:
    if len(positions) < 4:
        return np.zeros(0)
    return np.linalg.norm(np.diff(positions, n=3, axis=0), axis=1) / dt**3


def summarise(collector: MetricsCollector, start: int = 0, end: int | None = None) -> dict[str, Any]:
    """The metrics of cycles [start, end) (the whole run by default)."""
    c = collector
    end = len(c.camera) if end is None else min(end, len(c.camera))
    dt = 1.0 / c.rate_hz
    n = max(0, end - start)
    gaze = np.array(c.gaze[start:end]).reshape(-1, 3)
    every = max(1, round(c.rate_hz / JERK_RATE_HZ))
    sampled = list(range(start, end, every))
    camera_positions = np.array([c.camera[i][:3, 3] for i in sampled]).reshape(-1, 3)
    jerk = _jerk(camera_positions, every * dt)
    rotation = sum(_rotation_angle(c.camera[i][:3, :3], c.camera[j][:3, :3]) for i, j in itertools.pairwise(sampled))
    centring = np.array(c.centring[start:end])
    has_target = ~np.isnan(centring)
    in_view = np.array(c.in_view[start:end], dtype=bool)
    fulcrum = np.array(c.fulcrum_error[start:end])
    return {
        "duration_s": n * dt,
        "gaze_path_m": float(np.linalg.norm(np.diff(gaze, axis=0), axis=1).sum()) if n > 1 else 0.0,
        "view_rotation_deg": math.degrees(rotation),
        "commands": sum(start <= k < end for k in c.command_cycles),
        "actions": sum(start <= s.start < end for s in c.segments),
        "mode_switches": sum(start <= k < end for k in c.mode_switch_cycles),
        "target_s": float(has_target.sum() * dt),
        "target_in_view_s": float(in_view.sum() * dt),
        "target_in_view_fraction": float(in_view.sum() / has_target.sum()) if has_target.any() else None,
        "centring_error_deg_mean": math.degrees(float(centring[has_target].mean())) if has_target.any() else None,
        "centring_error_deg_final": math.degrees(float(centring[has_target][-1])) if has_target.any() else None,
        "jerk_rms": float(np.sqrt(np.mean(jerk**2))) if len(jerk) else 0.0,
        "jerk_max": float(jerk.max()) if len(jerk) else 0.0,
        "fulcrum_excursion_m": float(fulcrum.max()) if n else 0.0,
        "port_distance_max_m": float(max(c.port_distance[start:end], default=0.0)),
        "fulcrum_lateral_travel_m": float(sum(c.lateral[start:end])),
        "insertion_range_m": float(np.ptp(c.insertion[start:end])) if n else 0.0,
    }


def session_metrics(collector: MetricsCollector) -> dict[str, Any]:
    """The whole run and each segment (from one action to the next, the last to the run's end)."""
    merged: list[_Segment] = []
    for segment in collector.segments:  # actions in one go (a mode, a speed, then a jog) are one segment
        if merged and segment.start - merged[-1].start < MERGE_S * collector.rate_hz:
            merged[-1] = _Segment(f"{merged[-1].label} + {segment.label}", merged[-1].start)
        else:
            merged.append(segment)
    bounds = [s.start for s in merged] + [len(collector.camera)]
    segments = []
    for segment, stop in zip(merged, bounds[1:], strict=True):
        segments.append({"label": segment.label, "start_s": segment.start / collector.rate_hz,
                         **summarise(collector, segment.start, stop)})  # fmt: skip
    return {"rate_hz": collector.rate_hz, "whole": summarise(collector), "segments": segments}
