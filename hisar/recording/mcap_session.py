"""A session as an MCAP file: what Foxglove shows, and what a replay needs, in one recording.

Written with ``foxglove-sdk`` (its typed channels encode Foxglove's own schemas, so the 3D panel,
plots and the image panel need no setup; its writer is compiled, ~10-50 µs a message here), read
back with ``mcap`` (pure Python: a replay needs only the JSON channels and the metadata).

Channels (``CHANNELS``; Foxglove schemas unless marked JSON):

- ``/tf`` (foxglove.FrameTransforms): every link, ``fulcrum`` (λ̂'s {f}) and ``port`` (the true one);
- ``/joint_states`` (foxglove.JointStates); ``/arm`` (foxglove.SceneUpdate, once: the arm's shapes);
- ``/gaze``, ``/gaze/desired`` (foxglove.PoseInFrame: the gaze frame, and the pose the cycle commanded);
- ``/fulcrum/estimate``, ``/port/true`` (foxglove.Point3InFrame);
- ``/hisar/fulcrum`` (JSON: λ̂, λ, the estimate's distance from the port), ``/hisar/qp`` (JSON: status);
- ``/hisar/commands``, ``/hisar/checkpoints`` (JSON: exactly what a JSON Lines session holds);
- ``/scope/image`` (foxglove.CompressedImage) and ``/hisar/tissue_distance`` (JSON), in a served
  session: :meth:`McapSessionWriter.picture` and :meth:`McapSessionWriter.tissue_distance`.

The state channels are sampled at ``SAMPLE_RATE_HZ`` (a scene's rate, not every cycle: a sample costs
~0.1 ms); commands and checkpoints are every one, so a replay is exact. The session header is the
metadata record ``hisar-session``; ``hisar-session-end`` closes it. Log times are the cycle's time
from the recording's wall-clock start (``start_ns`` in the metadata). A crash loses the chunk being
written (the reader keeps what came before).
"""

from __future__ import annotations

import contextlib
import json
import time
from pathlib import Path
from typing import TYPE_CHECKING, Any, BinaryIO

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
from mcap.exceptions import McapError
from mcap.records import Channel, Message, Metadata
from mcap.stream_reader import StreamReader
from numpy.typing import NDArray

from hisar import commands as cmd
from hisar.recording import foxglove_messages as fm
from hisar.robot import Robot
from hisar.session import Session, SessionFormatError, SessionHeader, SessionWriter, command_from_json, command_to_json

if TYPE_CHECKING:
    from hisar.teleop import TeleopReport

SAMPLE_RATE_HZ = 50.0
HEADER_METADATA, END_METADATA = "hisar-session", "hisar-session-end"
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
_JSON_FIELDS = {  # the JSON channels' fields (a JSON schema lets Foxglove list them for plots)
    "hisar.Fulcrum": {"lambda_hat": "number", "lambda_true": "number", "estimate_error_m": "number"},
    "hisar.QPStatus": {
        "status": "string",
        "detail": "string",
        "solve_time_s": "number",
        "motion": "string",
        "mode": "string",
        "blocked_by": "array",
        "refusal": "string",
    },
    "hisar.Command": {"cycle": "integer", "command": "object"},
    "hisar.Checkpoint": {"cycle": "integer", "q": "array", "lambda_hat": "number"},
    "hisar.TissueDistance": {"distance_m": "number"},
}


def _json_schema(name: str) -> foxglove.Schema:
    properties = {key: {"type": kind} for key, kind in _JSON_FIELDS[name].items()}
    data = json.dumps({"title": name, "type": "object", "properties": properties}).encode()
    return foxglove.Schema(name=name, encoding="jsonschema", data=data)


class McapSessionWriter(SessionWriter):
    """Records a session to MCAP; :class:`SessionWriter` picks it for a ``.mcap`` path."""

    def __init__(
        self,
        path: Path | str,
        header: SessionHeader,
        checkpoint_every: int | None = None,
        sample_rate_hz: float = SAMPLE_RATE_HZ,
    ) -> None:
        self.path = Path(path)
        self.header = header
        self.checkpoint_every = checkpoint_every or max(1, round(header.rate_hz))  # one per second
        self.sample_every = max(1, round(header.rate_hz / sample_rate_hz))
        self._cycle_ns = 1e9 / header.rate_hz
        self._start_ns = time.time_ns()
        self._context = foxglove.Context()  # its own: other recordings and a live server are untouched
        options = foxglove.mcap.MCAPWriteOptions(compression_threads=0)  # no compression threads beside the loop
        self._writer = foxglove.open_mcap(
            self.path, allow_overwrite=True, context=self._context, writer_options=options
        )
        self._closed = False
        context = self._context
        self._tf = FrameTransformsChannel("/tf", context=context)
        self._joints = JointStatesChannel("/joint_states", context=context)
        self._gaze = PoseInFrameChannel("/gaze", context=context)
        self._desired = PoseInFrameChannel("/gaze/desired", context=context)
        self._fulcrum = Point3InFrameChannel("/fulcrum/estimate", context=context)
        self._port = Point3InFrameChannel("/port/true", context=context)
        self._image: CompressedImageChannel | None = None  # made at the first picture
        self._json: dict[str, foxglove.Channel] = {}
        self._phases = (self._frames, self._views, self._status)
        self._writer.write_metadata(
            HEADER_METADATA, {"header": json.dumps(header.to_json(), allow_nan=False), "start_ns": str(self._start_ns)}
        )
        robot = Robot(header.geometry)
        self._links = fm.LinkFrames(robot)
        SceneUpdateChannel("/arm", context=context).log(
            fm.arm_scene(robot.urdf, self._start_ns), log_time=self._start_ns
        )

    def _ns(self, cycle: int) -> int:
        return self._start_ns + round(cycle * self._cycle_ns)

    def _log_json(self, topic: str, cycle: int, record: dict[str, Any]) -> None:
        channel = self._json.get(topic)
        if channel is None:
            schema = _json_schema(CHANNELS[topic])
            channel = self._json[topic] = foxglove.Channel(
                topic, schema=schema, message_encoding="json", context=self._context
            )
        channel.log(json.dumps(record, allow_nan=False).encode(), log_time=self._ns(cycle))

    def command(self, cycle: int, command: cmd.Command) -> None:
        # A command JSON cannot hold (NaN, garbage) is one the teleoperator refused: it changed nothing.
        with contextlib.suppress(TypeError, ValueError):
            self._log_json(COMMANDS, cycle, {"cycle": cycle, "command": command_to_json(command)})

    def cycle_done(
        self, cycle: int, q: NDArray[np.float64], lambda_hat: float, report: TeleopReport | None = None
    ) -> None:
        """After each cycle: a checkpoint when one is due, the state at the sample rate."""
        if (cycle + 1) % self.checkpoint_every == 0:
            self._log_json(CHECKPOINTS, cycle, {"cycle": cycle, "q": q.tolist(), "lambda_hat": lambda_hat})
        # A sample's channels are spread over three cycles (~0.1-0.3 ms each here, not one spike of ~1 ms).
        phase = cycle % self.sample_every
        if self.sample_every >= len(self._phases):
            if phase < len(self._phases):
                self._phases[phase](cycle, q, lambda_hat, report)
        elif phase == 0:
            for write in self._phases:
                write(cycle, q, lambda_hat, report)

    def _frames(self, cycle: int, q: NDArray[np.float64], lambda_hat: float, report: TeleopReport | None) -> None:
        """Every link's transform, the fulcrum estimate's frame and the true port's."""
        ns = self._ns(cycle)
        poses = self._links.poses(q)
        fulcrum, port = self._fulcrum_and_port(poses, lambda_hat, report)
        poses[fm.FULCRUM_FRAME] = pin.SE3(poses["scope"].rotation, fulcrum)
        poses[fm.PORT_FRAME] = pin.SE3(np.eye(3), port)
        self._tf.log(self._links.transforms(poses, ns), log_time=ns)

    def _views(self, cycle: int, q: NDArray[np.float64], lambda_hat: float, report: TeleopReport | None) -> None:
        """The joints, the gaze frame and the pose the cycle commanded."""
        ns = self._ns(cycle)
        self._joints.log(self._links.joint_states(q, ns), log_time=ns)
        self._gaze.log(fm.pose_in_frame(self._links.poses(q)["gaze"], ns), log_time=ns)
        if report is not None:
            desired = fm.desired_gaze(report.cycle_report.kinematics.poses["g"], report.delta_g_x_d)
            self._desired.log(fm.pose_in_frame(desired, ns), log_time=ns)

    def _status(self, cycle: int, q: NDArray[np.float64], lambda_hat: float, report: TeleopReport | None) -> None:
        """The fulcrum estimate against the true port, and the QP's status."""
        ns = self._ns(cycle)
        fulcrum, port = self._fulcrum_and_port(self._links.poses(q), lambda_hat, report)
        self._fulcrum.log(fm.point_in_frame(fulcrum, ns), log_time=ns)
        self._port.log(fm.point_in_frame(port, ns), log_time=ns)
        record: dict[str, Any] = {"lambda_hat": lambda_hat, "estimate_error_m": float(np.linalg.norm(fulcrum - port))}
        if report is not None:
            record["lambda_true"] = report.cycle_report.plant.lambda_true
            qp = report.cycle_report.qp
            self._log_json("/hisar/qp", cycle, {
                "status": qp.status, "detail": qp.detail, "solve_time_s": qp.solve_time, "motion": report.motion,
                "mode": report.mode.value, "blocked_by": list(report.blocked_by), "refusal": report.refusal or "",
            })  # fmt: skip
        self._log_json("/hisar/fulcrum", cycle, record)

    def _fulcrum_and_port(
        self, poses: dict[str, pin.SE3], lambda_hat: float, report: TeleopReport | None
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        r = poses["scope"]  # {r}, the task frame on the instrument axis (hisar.urdf.FRAME_LINKS)
        pivot = report.cycle_report.plant.pivot if report is not None else None
        port = np.asarray(pivot if pivot is not None else self.header.port, dtype=float)
        return r.translation - lambda_hat * r.rotation[:, 2], port  # Eq. 7's {f}, the true port

    def picture(self, cycle: int, jpeg: bytes) -> None:
        """The scope monitor's picture shown at ``cycle`` (JPEG), in the camera's frame."""
        if self._image is None:
            self._image = CompressedImageChannel("/scope/image", context=self._context)
        ns = self._ns(cycle)
        self._image.log(
            CompressedImage(timestamp=fm.timestamp(ns), frame_id="camera", data=jpeg, format="jpeg"), log_time=ns
        )

    def tissue_distance(self, cycle: int, distance_m: float) -> None:
        """The scope tip's clearance from the tissue (the hook for the anatomy's distance, when it exists)."""
        with contextlib.suppress(ValueError):  # a NaN distance: no tissue in reach, nothing to log
            self._log_json("/hisar/tissue_distance", cycle, {"distance_m": float(distance_m)})

    def close(self, cycle: int) -> None:
        if not self._closed:
            self._closed = True
            self._writer.write_metadata(END_METADATA, {"cycle": str(cycle)})
            self._writer.close()


def read_mcap_session(path: Path | str) -> Session:
    """The session an MCAP recording holds; a problem is a :class:`SessionFormatError` naming it."""
    path = Path(path)
    try:
        with path.open("rb") as stream:
            return _read(stream, path)
    except OSError as error:
        raise SessionFormatError(f"{path}: cannot read: {error}") from None


def _read(stream: BinaryIO, path: Path) -> Session:
    session: Session | None = None
    topics: dict[int, str] = {}
    pending: list[tuple[str, dict[str, Any]]] = []  # messages before the header (none from our writer)
    try:
        for record in StreamReader(stream).records:
            if isinstance(record, Metadata) and record.name == HEADER_METADATA:
                session = Session(SessionHeader.from_json(json.loads(record.metadata["header"])))
            elif isinstance(record, Metadata) and record.name == END_METADATA and session is not None:
                session.end_cycle = int(record.metadata["cycle"])
            elif isinstance(record, Channel):
                topics[record.id] = record.topic
            elif isinstance(record, Message) and topics.get(record.channel_id) in (COMMANDS, CHECKPOINTS):
                pending.append((topics[record.channel_id], json.loads(record.data)))
    except (McapError, EOFError) as error:
        if session is None:
            raise SessionFormatError(f"{path}: not a readable MCAP session ({error})") from None
        # A file cut short by a crash: what came before is usable (end_cycle stays None).
    except (KeyError, TypeError, ValueError) as error:
        raise SessionFormatError(f"{path}: {error}") from None
    if session is None:
        raise SessionFormatError(f"{path}: no {HEADER_METADATA!r} metadata: not a recorded HISAR session")
    try:
        for topic, data in pending:
            if topic == COMMANDS:
                session.commands.append((int(data["cycle"]), command_from_json(data["command"])))
            else:
                q = np.array(data["q"], dtype=float)
                if q.shape != (session.header.geometry.n_joints,):
                    raise ValueError(f"a checkpoint's q has {len(q)} angles")
                session.checkpoints.append((int(data["cycle"]), q, float(data["lambda_hat"])))
    except (KeyError, TypeError, ValueError) as error:
        raise SessionFormatError(f"{path}: {error}") from None
    return session
