"""MCAP recordings: Foxglove's schemas on the channels, and a replay to the same trajectory."""

from __future__ import annotations

import contextlib
import json
from pathlib import Path

import numpy as np
import pytest

# (the test extra installs the mcap extra's foxglove-sdk and mcap: CI runs these)
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory

from hisar import commands as cmd
from hisar.recording.mcap_session import CHANNELS, McapSessionWriter
from hisar.replay import replay_headless
from hisar.robot import Robot
from hisar.session import SessionFormatError, SessionHeader, SessionWriter, read_session
from hisar.simulation import Simulation
from hisar.teleop import Teleoperator, TeleopReport
from tests.test_sessions import RATE, SCRIPT, record_script


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("mcap") / "session.mcap"
    record_script(path, SCRIPT, 2500)
    return path


def test_an_mcap_path_gets_the_mcap_writer_and_a_jsonl_path_the_json_lines_one(tmp_path: Path) -> None:
    header = _header()
    mcap_writer = SessionWriter(tmp_path / "a.MCAP", header)
    jsonl_writer = SessionWriter(tmp_path / "a.jsonl", header)
    assert isinstance(mcap_writer, McapSessionWriter) and type(jsonl_writer) is SessionWriter
    mcap_writer.close(0)
    jsonl_writer.close(0)
    assert (tmp_path / "a.jsonl").read_text().startswith('{"type": "header"')
    assert (tmp_path / "a.MCAP").read_bytes()[:8] == b"\x89MCAP0\r\n"


def test_a_recording_opens_with_the_mcap_reader_on_foxglove_schemas(recorded: Path) -> None:
    with recorded.open("rb") as stream:
        summary = make_reader(stream).get_summary()
    assert summary is not None
    counts = summary.statistics.channel_message_counts
    schemas = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values() if counts.get(c.id)}
    foxglove = {topic: name for topic, name in schemas.items() if name.startswith("foxglove.")}
    assert len(foxglove) >= 6, schemas
    assert {"/tf", "/joint_states", "/gaze", "/fulcrum/estimate", "/port/true", "/arm"} <= set(foxglove)
    assert all(CHANNELS[topic] == name for topic, name in schemas.items())
    # The state channels at 50 Hz over the 5 s: 250 samples each; every command and the 5 checkpoints.
    by_topic = {c.topic: counts[c.id] for c in summary.channels.values() if counts.get(c.id)}
    assert by_topic["/tf"] == by_topic["/joint_states"] == 250
    assert by_topic["/hisar/checkpoints"] == 5


def _decoded(path: Path, topic: str) -> list[tuple[int, object]]:
    with path.open("rb") as stream:
        reader = make_reader(stream, decoder_factories=[DecoderFactory()])
        return [(m.log_time, proto) for _, _, m, proto in reader.iter_decoded_messages(topics=[topic])]


def test_a_recording_replays_to_the_same_trajectory(recorded: Path) -> None:
    session = read_session(recorded)
    assert session.end_cycle == 2499 and len(session.commands) > 20
    gaze: dict[int, np.ndarray] = {}
    result = replay_headless(session, on_cycle=lambda r: gaze.__setitem__(r.cycle, r.cycle_report.q))
    assert result.identical and result.checkpoints_compared == 5, result.mismatches
    robot = Robot(session.header.geometry)
    recorded_gaze = _decoded(recorded, "/gaze")
    with recorded.open("rb") as stream:
        start = int(
            next(m for m in make_reader(stream).iter_metadata() if m.name == "hisar-session").metadata["start_ns"]
        )
    worst = 0.0
    moved = 0.0
    for log_time, proto in recorded_gaze:
        cycle = round((log_time - start) * RATE / 1e9)
        p = proto.pose.position  # type: ignore[attr-defined]
        replayed = robot.pose(gaze[cycle], "g")[:3, 3]
        worst = max(worst, float(np.linalg.norm(replayed - [p.x, p.y, p.z])))
        moved = max(moved, float(np.linalg.norm(replayed - robot.pose(gaze[0], "g")[:3, 3])))
    assert len(recorded_gaze) == 250
    assert moved > 0.01  # the gaze point travelled centimetres: the comparison compares something
    assert worst <= 1e-9


def test_with_the_cycle_s_report_the_desired_pose_and_the_qp_status_are_recorded(
    recorded: Path, tmp_path: Path
) -> None:
    """A writer given each cycle's report (the loop passes it) records the commanded pose and the QP."""
    session = read_session(recorded)
    path = tmp_path / "full.mcap"
    writer = SessionWriter(path, session.header)

    def record(report: TeleopReport) -> None:
        writer.cycle_done(report.cycle, report.cycle_report.q, report.cycle_report.estimator.lambda_hat, report=report)

    replay_headless(session, on_cycle=record)
    writer.close(session.last_cycle)
    desired, gaze = _decoded(path, "/gaze/desired"), _decoded(path, "/gaze")
    assert len(desired) == len(gaze) == 250
    # The commanded pose is where the cycle was sent: within one cycle's step (< 0.1 mm) of the gaze.
    steps = [_distance(d.pose.position, g.pose.position) for (_, d), (_, g) in zip(desired, gaze, strict=True)]  # type: ignore[attr-defined]
    assert 0 < max(steps) < 1e-4
    with path.open("rb") as stream:
        qp = [json.loads(m.data) for _, _, m in make_reader(stream).iter_messages(["/hisar/qp"])]
    assert len(qp) == 250 and {r["status"] for r in qp} == {"ok"}
    assert {r["motion"] for r in qp} >= {"jog", "gizmo"} and {r["mode"] for r in qp} >= {"translate-gaze", "zoom-gaze"}


def _distance(a: object, b: object) -> float:
    return float(np.linalg.norm([a.x - b.x, a.y - b.y, a.z - b.z]))  # type: ignore[attr-defined]


def test_the_link_transforms_place_the_scope_through_the_true_port(recorded: Path) -> None:
    """The recorded frames are the arm's: the fulcrum estimate and the true port on the scope's axis."""
    last_tf = _decoded(recorded, "/tf")[-1][1]
    frames = {t.child_frame_id: t for t in last_tf.transforms}  # type: ignore[attr-defined]
    assert {"torso_link", "upper_arm", "forearm", "holder", "scope", "camera", "gaze", "fulcrum", "port"} <= set(frames)
    scope, port = frames["scope"], frames["port"]
    q = scope.rotation
    R = _rotation(q.w, q.x, q.y, q.z)
    r = np.array([scope.translation.x, scope.translation.y, scope.translation.z])
    p = np.array([port.translation.x, port.translation.y, port.translation.z])
    off_axis = (p - r) - np.dot(p - r, R[:, 2]) * R[:, 2]
    assert np.linalg.norm(off_axis) < 1e-9  # the instrument axis passes through the port (ideal plant)


def _rotation(w: float, x: float, y: float, z: float) -> np.ndarray:
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def test_a_truncated_recording_is_still_readable_up_to_its_last_chunk(recorded: Path, tmp_path: Path) -> None:
    data = recorded.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) * 2 // 3])
    session = read_session(cut)
    assert session.end_cycle is None and len(session.commands) <= len(read_session(recorded).commands)


def test_an_mcap_file_that_is_not_a_session_is_refused_with_its_name(tmp_path: Path) -> None:
    path = tmp_path / "other.mcap"
    path.write_bytes(b"not an mcap file at all")
    with pytest.raises(SessionFormatError, match=r"other\.mcap"):
        read_session(path)


def test_pictures_and_the_tissue_distance_land_on_their_channels(tmp_path: Path) -> None:
    path = tmp_path / "served.mcap"
    writer = SessionWriter(path, _header())  # a served session's feed calls these hooks
    jpeg = bytes.fromhex("ffd8ffe000104a464946") + b"\x00" * 16
    writer.picture(3, jpeg)
    writer.tissue_distance(3, 0.012)
    writer.command(4, cmd.SetSpeed(float("nan")))  # refused by the teleoperator: not recorded, no error
    writer.close(5)
    images = _decoded(path, "/scope/image")
    assert len(images) == 1 and images[0][1].data == jpeg and images[0][1].format == "jpeg"  # type: ignore[attr-defined]
    with path.open("rb") as stream:
        distances = [json.loads(m.data) for _, _, m in make_reader(stream).iter_messages(["/hisar/tissue_distance"])]
    assert distances == [{"distance_m": 0.012}]
    assert read_session(path).commands == [] and read_session(path).end_cycle == 5


def _header() -> SessionHeader:
    sim = Teleoperator(Simulation(dt=1 / RATE))
    return SessionHeader(RATE, "daqp", sim.sim.geometry, sim.sim.plant.port, sim.sim.snapshot(), sim.settings())


def test_the_foxglove_layout_names_only_what_a_recording_holds(recorded: Path) -> None:
    """The shipped layout's panels read channels, fields and frames the writer writes."""
    import re

    from hisar.assets import assets_dir
    from hisar.recording.foxglove_stream import JSON_FIELDS

    layout = json.loads((assets_dir() / "foxglove" / "hisar-layout.json").read_text(encoding="utf-8"))
    panels = layout["configById"]
    assert {p.split("!")[0] for p in panels} >= {"3D", "Plot", "Image"}
    shown = set(re.findall(r'"(?:first|second)": "([^"]+)"', json.dumps(layout["layout"])))
    assert shown == set(panels)  # every panel is placed, none missing
    topics = set(panels["3D!hisar-arm"]["topics"]) | {panels["Image!hisar-scope"]["imageMode"]["imageTopic"]}
    frames = {t.child_frame_id for t in _decoded(recorded, "/tf")[0][1].transforms}  # type: ignore[attr-defined]
    assert {f.removeprefix("frame:") for f in panels["3D!hisar-arm"]["transforms"]} <= frames
    n_joints = read_session(recorded).header.geometry.n_joints
    for name, panel in panels.items():
        for path in panel.get("paths", []):
            topic, field = path["value"].split(".", 1)
            topics.add(topic)
            if topic == "/joint_states":
                index = int(re.fullmatch(r"joints\[(\d+)\]\.position", field).group(1))  # type: ignore[union-attr]
                assert index < n_joints, name
            else:
                assert field in JSON_FIELDS[CHANNELS[topic]], (name, field)
    assert topics <= set(CHANNELS) and "/scope/image" in topics


def test_a_live_foxglove_server_advertises_the_channels_and_streams_the_gaze() -> None:
    """--foxglove: a Foxglove client (the WebSocket protocol, as the app speaks it) gets the run live."""
    from websockets.sync.client import connect

    from app.loop.control_loop import ControlLoop
    from hisar.recording.foxglove_live import FoxgloveLive

    loop = ControlLoop(Teleoperator(Simulation(dt=1 / RATE)), RATE)
    sim = loop.teleop.sim
    live = FoxgloveLive(sim.geometry, sim.plant.port, RATE, server_port=0)
    loop.on_cycle = live
    try:
        with connect(f"ws://127.0.0.1:{live.port}", subprotocols=["foxglove.sdk.v1"], open_timeout=10) as ws:
            advertised: dict[str, int] = {}
            while not {"/tf", "/gaze", "/joint_states", "/arm"} <= set(advertised):
                message = json.loads(ws.recv(timeout=10))
                if message["op"] == "advertise":
                    advertised.update({c["topic"]: c["id"] for c in message["channels"]})
            assert all(CHANNELS[topic].startswith("foxglove.") for topic in ("/tf", "/gaze", "/joint_states", "/arm"))
            ws.send(json.dumps({"op": "subscribe", "subscriptions": [{"id": 1, "channelId": advertised["/gaze"]}]}))
            loop.submit(cmd.Jog((1.0, 0.0)))
            frames = []
            for _ in range(40):  # the subscription reaches the server while the loop runs
                loop.run_cycles(10)
                with contextlib.suppress(TimeoutError):
                    while True:
                        data = ws.recv(timeout=0.05)
                        if isinstance(data, bytes) and data[0] == 1:  # a message data frame
                            frames.append(data)
                if len(frames) >= 3:
                    break
            assert len(frames) >= 3 and int.from_bytes(frames[0][1:5], "little") == 1  # our subscription's id
    finally:
        live.close()
        loop.stop()


class _WatchingMonitor:
    """A browser's monitor as the feed sees it (no viser): it shows the scope, and takes every picture."""

    def __init__(self) -> None:
        self.pictures = 0

    def wants_scope(self) -> bool:
        return True

    def offer(self, key: tuple, jpeg: str, state_read: float = float("inf")) -> None:  # type: ignore[type-arg]
        self.pictures += 1

    def wake(self) -> None:
        pass


@pytest.mark.slow
def test_a_served_session_recorded_to_mcap_keeps_the_monitor_s_pictures_and_the_tissue_distance(
    tmp_path: Path, server_gl: None
) -> None:
    """The server's feed renders the scope, the control process (the default) writes the recording:
    the pictures reach it over the pipe, the tissue distance comes with each cycle's report."""
    import time

    from app.server import DemoConfig, DemoServer

    server = DemoServer(DemoConfig(port=0, watchdog_stop_s=1.0, record_dir=None))
    server.start()
    path = tmp_path / "served.mcap"
    try:
        assert server.scope_feed is not None
        monitor = _WatchingMonitor()
        server.scope_feed.attach(monitor)
        server.loop.record(path)
        deadline = time.monotonic() + 60
        while monitor.pictures < 5:  # the arm jogs (holds renewed as a page renews them), the feed renders
            assert time.monotonic() < deadline, f"{monitor.pictures} pictures in 60 s"
            server.loop.submit(cmd.Jog((1.0, 0.0)))
            time.sleep(0.05)
        server.loop.submit(cmd.Jog((0.0, 0.0), "release"))
        server.loop.stop_recording()
        while server.loop.recording is not None:
            assert time.monotonic() < deadline, "the recording never closed"
            server.loop.refresh()
            time.sleep(0.05)
    finally:
        server.stop()
    images = _decoded(path, "/scope/image")
    assert len(images) >= 1 and all(image.data[:2] == b"\xff\xd8" for _, image in images)  # type: ignore[attr-defined]
    with path.open("rb") as stream:
        distances = [
            json.loads(m.data)["distance_m"]
            for _, _, m in make_reader(stream).iter_messages(["/hisar/tissue_distance"])
        ]
    assert distances and all(0.0 < d < 0.5 for d in distances)  # the scope inside the default patient
    assert read_session(path).end_cycle > 0
