"""A session as an MCAP file: what Foxglove shows, and what a replay needs, in one recording.

Written with ``foxglove-sdk`` (its typed channels encode Foxglove's own schemas, so the 3D panel,
plots and the image panel need no setup; its writer is compiled), read back with ``mcap`` (pure
Python: a replay needs only the JSON channels and the metadata). The channels are
:mod:`hisar.recording.foxglove_stream`'s, plus ``/hisar/commands`` and ``/hisar/checkpoints``:
exactly what a JSON Lines session holds, every command and a checkpoint a second, so a replay is
exact. The session header is the metadata record ``hisar-session`` (with ``start_ns``, the log times'
origin); ``hisar-session-end`` closes it. A crash loses the chunk being written (the reader keeps
what came before).
"""

from __future__ import annotations

import contextlib
import json
from pathlib import Path
from typing import TYPE_CHECKING, Any, BinaryIO

import foxglove
import numpy as np
from mcap.exceptions import McapError
from mcap.records import Channel, Message, Metadata
from mcap.stream_reader import StreamReader
from numpy.typing import NDArray

from hisar import commands as cmd
from hisar.recording.foxglove_stream import CHANNELS, CHECKPOINTS, COMMANDS, JSON_FIELDS, SAMPLE_RATE_HZ, FoxgloveStream
from hisar.session import Session, SessionFormatError, SessionHeader, SessionWriter, command_from_json, command_to_json

if TYPE_CHECKING:
    from hisar.teleop import TeleopReport

__all__ = ["CHANNELS", "JSON_FIELDS", "McapSessionWriter", "read_mcap_session"]
HEADER_METADATA, END_METADATA = "hisar-session", "hisar-session-end"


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
        context = foxglove.Context()  # its own: other recordings and a live server are untouched
        options = foxglove.mcap.MCAPWriteOptions(compression_threads=0)  # no compression threads beside the loop
        self._writer = foxglove.open_mcap(self.path, allow_overwrite=True, context=context, writer_options=options)
        self._closed = False
        self.stream = FoxgloveStream(context, header.geometry, header.port, header.rate_hz, sample_rate_hz)
        header_json = json.dumps(header.to_json(), allow_nan=False)
        self._writer.write_metadata(HEADER_METADATA, {"header": header_json, "start_ns": str(self.stream.start_ns)})

    def command(self, cycle: int, command: cmd.Command) -> None:
        # A command JSON cannot hold (NaN, garbage) is one the teleoperator refused: it changed nothing.
        with contextlib.suppress(TypeError, ValueError):
            self.stream.log_json(COMMANDS, cycle, {"cycle": cycle, "command": command_to_json(command)})

    def cycle_done(
        self,
        cycle: int,
        q: NDArray[np.float64],
        lambda_hat: float,
        tissue_distance: float | None = None,
        report: TeleopReport | None = None,
    ) -> None:
        """After each cycle: a checkpoint when one is due, the state (and the tissue distance, m, when
        there is one) when a sample is."""
        if (cycle + 1) % self.checkpoint_every == 0:
            self.stream.log_json(CHECKPOINTS, cycle, {"cycle": cycle, "q": q.tolist(), "lambda_hat": lambda_hat})
        self.stream.cycle_done(cycle, q, lambda_hat, report, tissue_distance)

    def picture(self, cycle: int, jpeg: bytes) -> None:
        self.stream.picture(cycle, jpeg)

    def tissue_distance(self, cycle: int, distance_m: float) -> None:
        self.stream.tissue_distance(cycle, distance_m)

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
