"""``--foxglove``: the run's Foxglove channels served live (foxglove-sdk's WebSocket server), beside viser.

Open the Foxglove app, "Open connection", ``ws://localhost:8765``, and the layout of
``assets/foxglove/hisar-layout.json``: the same channels as a recording (hisar.recording.foxglove_stream),
at the same 50 Hz. It listens on 127.0.0.1 unless told otherwise, like the demo. Off by default.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import foxglove
import numpy as np
from numpy.typing import NDArray

from hisar.geometry import Geometry
from hisar.recording.foxglove_stream import FoxgloveStream

if TYPE_CHECKING:
    from hisar.teleop import TeleopReport

DEFAULT_PORT = 8765  # Foxglove's own default
SCENE_EVERY_S = 1.0  # the arm's shapes again, for a viewer that connects later (a server keeps no message)


class FoxgloveLive:
    """Serves a run live; call it with each cycle's report (a control loop's ``on_cycle``)."""

    def __init__(
        self,
        geometry: Geometry,
        port: NDArray[np.float64],
        rate_hz: float,
        host: str = "127.0.0.1",
        server_port: int = DEFAULT_PORT,
    ) -> None:
        self.context = foxglove.Context()
        self.server = foxglove.start_server(name="hisar", host=host, port=server_port, context=self.context)
        self.stream = FoxgloveStream(self.context, geometry, port, rate_hz)
        self._scene_every = max(1, round(rate_hz * SCENE_EVERY_S))

    @property
    def port(self) -> int:
        return self.server.port

    def __call__(self, report: TeleopReport) -> None:
        cycle = report.cycle
        if cycle % self._scene_every == 0:
            self.stream.scene(cycle)
        self.stream.cycle_done(cycle, report.cycle_report.q, report.cycle_report.estimator.lambda_hat, report)

    def close(self) -> None:
        self.server.stop()
