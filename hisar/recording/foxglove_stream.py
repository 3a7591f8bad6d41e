"""The Foxglove channels of a run, on one foxglove-sdk context: an MCAP file and a live server log the same.

Channels (``CHANNELS``; Foxglove schemas unless marked JSON):

- ``/tf`` (foxglove.FrameTransforms): every link, ``fulcrum`` (λ̂'s {f}) and ``port`` (the true one);
- ``/joint_states`` (foxglove.JointStates); ``/arm`` (foxglove.SceneUpdate: the arm's shapes);
- ``/gaze``, ``/gaze/desired`` (foxglove.PoseInFrame: the gaze frame, and the pose the cycle commanded);
- ``/fulcrum/estimate``, ``/port/true`` (foxglove.Point3InFrame);
- ``/hisar/fulcrum`` (JSON: λ̂, λ, the estimate's distance from the port), ``/hisar/qp`` (JSON: status);
- ``/hisar/tissue_distance`` (JSON: the scope's distance to the nearest tissue, m, issue 22's clearance),
  at the sample rate when the run has an anatomy;
- ``/scope/image`` (foxglove.CompressedImage), in a served session: :meth:`FoxgloveStream.picture`;
- ``/hisar/commands``, ``/hisar/checkpoints`` (JSON), which only a recording writes (hisar.recording.mcap_session).

The state is sampled at ``SAMPLE_RATE_HZ`` (a scene's rate, not every cycle), its channels spread over
three cycles: ~0.1-0.3 ms each here, where one sample at once was a ~1 ms spike in a 2 ms cycle.
Log times are the cycle's time from the stream's wall-clock start.
"""

from __future__ import annotations

import contextlib
import json
import time
from typing import TYPE_CHECKING, Any

import foxglove
import numpy as np
import pinocchio as pin
from foxglove.channels import (
    CompressedImageChannel,
    FrameTransformsChannel,
    JointStatesChannel,
    Point3InFrameChannel,
    PoseInFrameChannel,
    SceneUpdateChannel,
)
from foxglove.messages import CompressedImage
from numpy.typing import NDArray

from hisar.geometry import Geometry
from hisar.recording import foxglove_messages as fm
from hisar.robot import Robot

if TYPE_CHECKING:
    from hisar.teleop import TeleopReport

SAMPLE_RATE_HZ = 50.0
COMMANDS, CHECKPOINTS = "/hisar/commands", "/hisar/checkpoints"
CHANNELS = {
    "/tf": "foxglove.FrameTransforms",
    "/joint_states": "foxglove.JointStates",
    "/arm": "foxglove.SceneUpdate",
    "/gaze": "foxglove.PoseInFrame",
    "/gaze/desired": "foxglove.PoseInFrame",
    "/fulcrum/estimate": "foxglove.Point3InFrame",
    "/port/true": "foxglove.Point3InFrame",
    "/scope/image": "foxglove.CompressedImage",
    "/hisar/fulcrum": "hisar.Fulcrum",
    "/hisar/qp": "hisar.QPStatus",
    COMMANDS: "hisar.Command",
    CHECKPOINTS: "hisar.Checkpoint",
    "/hisar/tissue_distance": "hisar.TissueDistance",
}
JSON_FIELDS = {  # the JSON channels' fields (a JSON schema lets Foxglove list them for plots)
    "hisar.Fulcrum": {"lambda_hat": "number", "lambda_true": "number", "estimate_error_m": "number"},
    "hisar.QPStatus": {"status": "string", "detail": "string", "solve_time_s": "number", "motion": "string",
                       "mode": "string", "blocked_by": "array", "refusal": "string"},
    "hisar.Command": {"cycle": "integer", "command": "object"},
    "hisar.Checkpoint": {"cycle": "integer", "q": "array", "lambda_hat": "number"},
    "hisar.TissueDistance": {"distance_m": "number"},
}  # fmt: skip


def _json_schema(name: str) -> foxglove.Schema:
    properties = {key: {"type": kind} for key, kind in JSON_FIELDS[name].items()}
    data = json.dumps({"title": name, "type": "object", "properties": properties}).encode()
    return foxglove.Schema(name=name, encoding="jsonschema", data=data)


class FoxgloveStream:
    """A run's state as Foxglove messages on ``context`` (which an MCAP sink or a server listens to)."""

    def __init__(
        self,
        context: foxglove.Context,
        geometry: Geometry,
        port: NDArray[np.float64],
        rate_hz: float,
        sample_rate_hz: float = SAMPLE_RATE_HZ,
    ) -> None:
        self.context = context
        self.port = np.asarray(port, dtype=float)
        self.sample_every = max(1, round(rate_hz / sample_rate_hz))
        self.start_ns = time.time_ns()
        self._cycle_ns = 1e9 / rate_hz
        self._tf = FrameTransformsChannel("/tf", context=context)
        self._joints = JointStatesChannel("/joint_states", context=context)
        self._gaze = PoseInFrameChannel("/gaze", context=context)
        self._desired = PoseInFrameChannel("/gaze/desired", context=context)
        self._fulcrum = Point3InFrameChannel("/fulcrum/estimate", context=context)
        self._port = Point3InFrameChannel("/port/true", context=context)
        self._scene = SceneUpdateChannel("/arm", context=context)
        self._image: CompressedImageChannel | None = None  # made at the first picture
        self._json: dict[str, foxglove.Channel] = {}
        self._phases = (self._frames, self._views, self._status)
        robot = Robot(geometry)
        self._links = fm.LinkFrames(robot)
        self._urdf = robot.urdf
        self.scene(0)

    def ns(self, cycle: int) -> int:
        return self.start_ns + round(cycle * self._cycle_ns)

    def scene(self, cycle: int) -> None:
        """The arm's shapes (once for a file; again now and then for viewers that join a live server)."""
        self._scene.log(fm.arm_scene(self._urdf, self.ns(cycle)), log_time=self.ns(cycle))

    def log_json(self, topic: str, cycle: int, record: dict[str, Any]) -> None:
        """One JSON message (ValueError for a NaN: JSON cannot hold it)."""
        channel = self._json.get(topic)
        if channel is None:
            schema = _json_schema(CHANNELS[topic])
            channel = self._json[topic] = foxglove.Channel(
                topic, schema=schema, message_encoding="json", context=self.context
            )
        channel.log(json.dumps(record, allow_nan=False).encode(), log_time=self.ns(cycle))

    def cycle_done(
        self,
        cycle: int,
        q: NDArray[np.float64],
        lambda_hat: float,
        report: TeleopReport | None = None,
        tissue_distance: float | None = None,
    ) -> None:
        """After each cycle: the state's channels when a sample is due (``report`` adds the commanded
        pose, λ and the QP's status; the tissue distance, m, is ``tissue_distance`` or the report's)."""
        phase = cycle % self.sample_every
        if phase == 0:
            tissue = getattr(report, "tissue", None) if tissue_distance is None else None
            distance = tissue.distance if tissue is not None else tissue_distance
            if distance is not None:
                self.tissue_distance(cycle, distance)
        if self.sample_every >= len(self._phases):
            if phase < len(self._phases):
                self._phases[phase](cycle, q, lambda_hat, report)
        elif phase == 0:
            for write in self._phases:
                write(cycle, q, lambda_hat, report)

    def _frames(self, cycle: int, q: NDArray[np.float64], lambda_hat: float, report: TeleopReport | None) -> None:
        """Every link's transform, the fulcrum estimate's frame and the true port's."""
        ns = self.ns(cycle)
        poses = self._links.poses(q)
        fulcrum, port = self._fulcrum_and_port(poses, lambda_hat, report)
        poses[fm.FULCRUM_FRAME] = pin.SE3(poses["scope"].rotation, fulcrum)
        poses[fm.PORT_FRAME] = pin.SE3(np.eye(3), port)
        self._tf.log(self._links.transforms(poses, ns), log_time=ns)

    def _views(self, cycle: int, q: NDArray[np.float64], lambda_hat: float, report: TeleopReport | None) -> None:
        """The joints, the gaze frame and the pose the cycle commanded."""
        ns = self.ns(cycle)
        self._joints.log(self._links.joint_states(q, ns), log_time=ns)
        self._gaze.log(fm.pose_in_frame(self._links.poses(q)["gaze"], ns), log_time=ns)
        before = report.cycle_report.kinematics if report is not None else None
        if before is not None:  # (None in the lean report a server gets: hisar's loop passes the whole one)
            desired = fm.desired_gaze(before.poses["g"], report.delta_g_x_d)  # type: ignore[union-attr]
            self._desired.log(fm.pose_in_frame(desired, ns), log_time=ns)

    def _status(self, cycle: int, q: NDArray[np.float64], lambda_hat: float, report: TeleopReport | None) -> None:
        """The fulcrum estimate against the true port, and the QP's status."""
        ns = self.ns(cycle)
        fulcrum, port = self._fulcrum_and_port(self._links.poses(q), lambda_hat, report)
        self._fulcrum.log(fm.point_in_frame(fulcrum, ns), log_time=ns)
        self._port.log(fm.point_in_frame(port, ns), log_time=ns)
        record: dict[str, Any] = {"lambda_hat": lambda_hat, "estimate_error_m": float(np.linalg.norm(fulcrum - port))}
        if report is not None:
            record["lambda_true"] = report.cycle_report.plant.lambda_true
            qp = report.cycle_report.qp
            self.log_json("/hisar/qp", cycle, {
                "status": qp.status, "detail": qp.detail, "solve_time_s": qp.solve_time, "motion": report.motion,
                "mode": report.mode.value, "blocked_by": list(report.blocked_by), "refusal": report.refusal or "",
            })  # fmt: skip
        self.log_json("/hisar/fulcrum", cycle, record)

    def _fulcrum_and_port(
        self, poses: dict[str, pin.SE3], lambda_hat: float, report: TeleopReport | None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        r = poses["scope"]  # {r}, the task frame on the instrument axis (hisar.urdf.FRAME_LINKS)
        pivot = report.cycle_report.plant.pivot if report is not None else None
        port = np.asarray(pivot, dtype=float) if pivot is not None else self.port
        return r.translation - lambda_hat * r.rotation[:, 2], port  # Eq. 7's {f}, the true port

    def picture(self, cycle: int, jpeg: bytes) -> None:
        """The scope monitor's picture shown at ``cycle`` (JPEG), in the camera's frame."""
        if self._image is None:
            self._image = CompressedImageChannel("/scope/image", context=self.context)
        ns = self.ns(cycle)
        message = CompressedImage(timestamp=fm.timestamp(ns), frame_id="camera", data=jpeg, format="jpeg")
        self._image.log(message, log_time=ns)

    def tissue_distance(self, cycle: int, distance_m: float) -> None:
        """The scope's distance to the nearest tissue (TeleopReport.tissue, the clearance's reading)."""
        with contextlib.suppress(ValueError):  # a NaN distance: no tissue in reach, nothing to log
            self.log_json("/hisar/tissue_distance", cycle, {"distance_m": float(distance_m)})
