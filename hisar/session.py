"""Session files: what a teleoperation session consumed, so that it can be replayed exactly.

A session file is JSON Lines (one JSON object per line, UTF-8), written and flushed line by line, so
that a crash loses at most the line being written and a partial file is still readable:

    {"type": "header", "format": "hisar-session", "version": 2, "software": "0.1.0", "rate_hz": 500.0,
     "solver": "daqp", "seed": 0, "geometry": {...}, "port": [x, y, z],
     "state": {"q": [7 angles], "lambda_hat": ..., ...}, "settings": {"mode": "translate-gaze", ...}}
    (the geometry names its arm, "hisar7" when absent: then q has 8 angles on "hisar8")
    {"type": "command", "cycle": 1234, "command": {"kind": "Jog", "direction": [1, 0], "phase": "hold"}}
    {"type": "command", "cycle": 1300, "command": {"kind": "SetWeights",
     "weights": {"H": 1.0, "M": 0.1, "L": 0.05, "smooth": 3.0}}}
    {"type": "checkpoint", "cycle": 1500, "q": [7 angles], "lambda_hat": 0.2015, "tissue_distance": 0.0421}
    (tissue_distance: m, the scope to the nearest tissue, issue 22; absent without a tissue clearance)
    {"type": "end", "cycle": 4000}

``cycle`` is the control cycle at whose start the loop applied the command (the teleoperator counts
cycles, never reads a clock), so replaying the commands at their cycles reproduces the states; the
checkpoints (every second) hold them to compare, bit for bit (JSON keeps a float's shortest exact
representation).
"""

from __future__ import annotations

import contextlib
import dataclasses
import importlib
import json
import math
import time
import typing
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

import numpy as np
from numpy.typing import NDArray

from hisar import __version__
from hisar import commands as cmd
from hisar.follow import FOLLOW, follow_mode
from hisar.geometry import Geometry
from hisar.tasks import Mode
from hisar.weights import Weights

FORMAT = "hisar-session"
# Version 2 adds the HoldLost command (the loop's dead-man in seconds); a version 1 file is version 2
# without it, and replays as it always did. Version 2 files also carry the objective weights (issue
# 13.5): "weights" in the settings, and SetWeights commands, the first at cycle 0 when the recording
# starts at weights other than the paper's. A file without them ran at the paper's weights and replays
# as it did; a reader that predates them refuses a file that changed the weights ("unknown command
# kind SetWeights", naming the line) rather than replaying it at the wrong ones.
VERSION = 2
READABLE_VERSIONS = (1, 2)
COMMAND_TYPES: dict[str, type] = {t.__name__: t for t in typing.get_args(cmd.Command)}


class SessionFormatError(ValueError):
    """A session file that cannot be read; the message names the file and line."""


def command_to_json(command: cmd.Command) -> dict[str, Any]:
    fields = {k: (v.value if isinstance(v, Mode) else v) for k, v in dataclasses.asdict(command).items()}
    return {"kind": type(command).__name__, **fields}


def command_from_json(data: dict[str, Any]) -> cmd.Command:
    kind = data.get("kind")
    if kind not in COMMAND_TYPES:
        raise ValueError(f"unknown command kind {kind!r}")
    cls = COMMAND_TYPES[kind]
    args = {k: v for k, v in data.items() if k != "kind"}
    names = {f.name for f in dataclasses.fields(cls)}
    if not set(args) <= names:
        raise ValueError(f"{kind} has no field(s) {sorted(set(args) - names)}")
    for key in ("direction", "position", "wxyz", "port", "tip", "centre", "size"):
        if key in args:
            args[key] = tuple(args[key])
    if cls is cmd.SetMode:
        if args["mode"] == FOLLOW.name:
            follow_mode()  # registered on demand (hisar.follow): a session that follows has it
        args["mode"] = Mode(args["mode"])
    if cls is cmd.SetWeights:
        args["weights"] = Weights.from_json(args.get("weights"))
    return cls(**args)


@dataclass(frozen=True)
class SessionHeader:
    rate_hz: float
    solver: str
    geometry: Geometry
    port: NDArray[np.float64]
    state: dict[str, Any]  # Simulation.snapshot() at the first cycle
    settings: dict[str, Any]  # Teleoperator.settings() at the first cycle
    seed: int = 0
    software: str = __version__

    def to_json(self) -> dict[str, Any]:
        geometry = {f.name: _jsonable(getattr(self.geometry, f.name)) for f in dataclasses.fields(Geometry)}
        return {
            "type": "header",
            "format": FORMAT,
            "version": VERSION,
            "software": self.software,
            "rate_hz": self.rate_hz,
            "solver": self.solver,
            "seed": self.seed,
            "geometry": geometry,
            "port": self.port.tolist(),
            "state": self.state,
            "settings": self.settings,
        }

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> SessionHeader:
        if data.get("format") != FORMAT:
            raise ValueError(f"not a {FORMAT} file (format {data.get('format')!r})")
        if data.get("version") not in READABLE_VERSIONS:
            raise ValueError(
                f"session format version {data.get('version')!r}; this software reads versions {READABLE_VERSIONS}"
            )
        geometry_fields = {f.name: f for f in dataclasses.fields(Geometry)}
        values = {}
        for name, value in data["geometry"].items():
            if name not in geometry_fields:
                raise ValueError(f"unknown geometry field {name!r}")
            values[name] = np.array(value, dtype=float) if isinstance(value, list) else value
        return cls(
            rate_hz=float(data["rate_hz"]),
            solver=str(data["solver"]),
            geometry=Geometry(**values),
            port=np.array(data["port"], dtype=float),
            state=dict(data["state"]),
            settings=dict(data["settings"]),
            seed=int(data.get("seed", 0)),
            software=str(data["software"]),
        )


def _jsonable(value: Any) -> Any:
    if isinstance(value, np.ndarray):
        return value.tolist()
    return value


@dataclass
class Session:
    """A whole session file, read back."""

    header: SessionHeader
    commands: list[tuple[int, cmd.Command]] = field(default_factory=list)
    checkpoints: list[tuple[int, NDArray[np.float64], float]] = field(default_factory=list)  # cycle, q, λ̂
    tissue_distances: dict[int, float] = field(default_factory=dict)  # m, at the checkpoints that have one
    end_cycle: int | None = None  # None: the file was cut short (a crash); it is still usable

    @property
    def last_cycle(self) -> int:
        cycles = [c for c, _ in self.commands] + [c for c, _, _ in self.checkpoints]
        return self.end_cycle if self.end_cycle is not None else max(cycles, default=0)


# Recording formats other than JSON Lines, by file suffix: the writer class and the reader, "module:name".
FORMATS = {
    ".mcap": ("hisar.recording.mcap_session:McapSessionWriter", "hisar.recording.mcap_session:read_mcap_session")
}


class FormatUnavailableError(SessionFormatError, OSError):
    """A format whose library is not installed (an OSError too: the loop refuses to record, and runs on)."""


def _format(path: Path | str, which: int) -> Any | None:
    entry = FORMATS.get(Path(path).suffix.lower())
    if entry is None:
        return None
    module, name = entry[which].split(":")
    try:
        return getattr(importlib.import_module(module), name)
    except ImportError as error:
        raise FormatUnavailableError(
            f"{path}: {Path(path).suffix} sessions need {error.name}: pip install 'hisar-teleop[mcap]'"
        ) from None


class SessionWriter:
    """Writes a session file line by line; every line is flushed (a crash loses at most one).

    ``SessionWriter(path, header)`` opens the writer of the path's format (``FORMATS``: an ``.mcap``
    path gets :class:`hisar.recording.mcap_session.McapSessionWriter`), JSON Lines otherwise.
    """

    def __new__(cls, path: Path | str, *args: Any, **kwargs: Any) -> SessionWriter:
        writer = _format(path, 0) if cls is SessionWriter else None
        return super().__new__(writer or cls)

    def __init__(self, path: Path | str, header: SessionHeader, checkpoint_every: int | None = None) -> None:
        self.path = Path(path)
        self._file: IO[str] = self.path.open("w", encoding="utf-8")
        self.checkpoint_every = checkpoint_every or max(1, round(header.rate_hz))  # one per second
        self._write(header.to_json())

    def _write(self, record: dict[str, Any]) -> None:
        self._file.write(json.dumps(record, allow_nan=False) + "\n")
        self._file.flush()

    def command(self, cycle: int, command: cmd.Command) -> None:
        # A command JSON cannot hold (NaN, garbage) is one the teleoperator refused: it changed nothing.
        with contextlib.suppress(TypeError, ValueError):
            self._write({"type": "command", "cycle": cycle, "command": command_to_json(command)})

    def cycle_done(
        self,
        cycle: int,
        q: NDArray[np.float64],
        lambda_hat: float,
        tissue_distance: float | None = None,
        report: Any = None,
    ) -> None:
        """Call after each cycle; writes a checkpoint of the state after it when one is due (with the
        scope's distance to the nearest tissue, m, when there is one: for reading, not compared).

        ``report`` (the cycle's TeleopReport) is for formats that hold more than the replay needs."""
        if (cycle + 1) % self.checkpoint_every == 0:
            record = {"type": "checkpoint", "cycle": cycle, "q": q.tolist(), "lambda_hat": lambda_hat}
            if tissue_distance is not None and math.isfinite(tissue_distance):
                record["tissue_distance"] = tissue_distance
            self._write(record)

    def picture(self, cycle: int, jpeg: bytes) -> None:
        """The scope monitor's picture at ``cycle``: kept by formats that hold pictures (MCAP), not here."""

    def tissue_distance(self, cycle: int, distance_m: float) -> None:
        """The scope's clearance from the tissue at ``cycle``: kept by MCAP, not here."""

    def close(self, cycle: int) -> None:
        if not self._file.closed:
            self._write({"type": "end", "cycle": cycle})
            self._file.close()


def read_session(path: Path | str) -> Session:
    """Read a session file (of its suffix's format); any problem is a :class:`SessionFormatError` naming the line."""
    reader = _format(path, 1)
    if reader is not None:
        return reader(path)
    path = Path(path)
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as error:
        raise SessionFormatError(f"{path}: cannot read: {error}") from None
    session: Session | None = None
    for number, line in _numbered(lines):
        where = f"{path}:{number}"
        try:
            record = json.loads(line)
            if not isinstance(record, dict):
                raise ValueError("not a JSON object")
            kind = record.get("type")
            if session is None:
                if kind != "header":
                    raise ValueError("the first line must be the header")
                session = Session(SessionHeader.from_json(record))
            elif kind == "command":
                session.commands.append((int(record["cycle"]), command_from_json(record["command"])))
            elif kind == "checkpoint":
                q = np.array(record["q"], dtype=float)
                n = session.header.geometry.n_joints
                if q.shape != (n,):
                    raise ValueError(f"a checkpoint's q has {n} angles (the {session.header.geometry.arm} arm)")
                session.checkpoints.append((int(record["cycle"]), q, float(record["lambda_hat"])))
                if "tissue_distance" in record:
                    session.tissue_distances[int(record["cycle"])] = float(record["tissue_distance"])
            elif kind == "end":
                session.end_cycle = int(record["cycle"])
            else:
                raise ValueError(f"unknown record type {kind!r}")
        except json.JSONDecodeError as error:
            if number == len(lines) and session is not None and session.end_cycle is None:
                break  # the last line of a file cut short by a crash: the rest is usable
            raise SessionFormatError(f"{where}: not valid JSON ({error.msg})") from None
        except (KeyError, TypeError, ValueError) as error:
            raise SessionFormatError(f"{where}: {error}") from None
    if session is None:
        raise SessionFormatError(f"{path}: empty file, no header")
    return session


def _numbered(lines: list[str]) -> Iterator[tuple[int, str]]:
    for number, line in enumerate(lines, start=1):
        if line.strip():
            yield number, line


def default_recording_path(directory: Path) -> Path:
    """A new session file in ``directory`` (made if needed), named by the local time."""
    directory.mkdir(parents=True, exist_ok=True)
    return directory / time.strftime("session-%Y%m%d-%H%M%S.jsonl")
