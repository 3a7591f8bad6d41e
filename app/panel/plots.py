"""The live plots (tracking error, the weights' trade-off, the fulcrum's motion): each browser's own, off
until it asks for them.

A uPlot draws on a 2D canvas, and where the browser composites on a slow GPU (software GL, a weak
virtual GPU) every draw of one waits for the GPU to finish all the page has queued before it, the 3D
scene's frames included: measured in headless Chromium with SwiftShader, the four plots at 4 Hz held the
page's main thread 0.4-1.1 s at a time, a dozen times a minute of motion. The page then answers
nothing (a held button's repeats, a release, a key) for that long. Without the plots its longest
tasks were one-off (shader compiles; viser's steps of its pixel ratio). So the plots are opt-in, per
browser: an engineer turns them on, a surgeon's page never pays for them.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import viser
from numpy.typing import NDArray

from app.loop.served import ServedLoop
from hisar.weights import task_row_errors_over

AXIS_COLORS = ("#d33", "#2a2", "#36f")  # x, y, z
POINTS = 150  # per trace: the last seconds thinned to this many (bandwidth: bench/)

Trace = tuple[NDArray[np.float32], ...]


@dataclass(frozen=True)
class PlotData:
    """One update of every plot: each a tuple of the time (s, to now) and its series."""

    position: Trace  # gaze tracking error, translation (mm)
    rotation: Trace  # gaze tracking error, rotation (mrad)
    task_rows: Trace  # the mode's H rows and L rows (mm, rotations as arcs)
    fulcrum: Trace  # the fulcrum's x, y motion per cycle (µm)


def plot_data(loop: ServedLoop, points: int = POINTS) -> PlotData | None:
    """The last seconds of the loop's traces, thinned to ``points`` and as float32; None before two cycles.

    The weights' trade-off (the mode's H, M and L rows) is computed here, over the thinned window and
    for the mode in force, at the rate the plots are drawn rather than every control cycle.
    """
    tracking = loop.rings.tracking.latest()
    fulcrum = loop.rings.fulcrum.latest()
    n = len(tracking)
    if n < 2 or loop.latest is None:
        return None
    step = max(1, n // points)
    t = ((np.arange(n)[::step] - n) / loop.rate_hz).astype(np.float32)
    tr = (tracking[::step] * 1e3).astype(np.float32)
    fu = (fulcrum[::step] * 1e6).astype(np.float32)
    rows = task_row_errors_over(loop.latest.mode.spec, tracking[::step], loop.geometry.gaze_distance)
    tr_rows = (rows * 1e3).astype(np.float32)  # (H, M, L); Appendix I's tasks have no M rows
    return PlotData(
        position=(t, tr[:, 0], tr[:, 1], tr[:, 2]),
        rotation=(t, tr[:, 3], tr[:, 4], tr[:, 5]),
        task_rows=(t, tr_rows[:, 0], tr_rows[:, 2]),
        fulcrum=(t, fu[:, 0], fu[:, 1]),
    )


def _time_plot(gui: viser.GuiApi, title: str, labels: tuple[str, ...]) -> viser.GuiUplotHandle:
    """A uPlot of series against time (s), one colour per axis."""
    colored = [{"label": label, "stroke": color} for label, color in zip(labels, AXIS_COLORS, strict=False)]
    series = ({"label": "s"}, *colored)
    return gui.add_uplot(
        (np.zeros(1),) * len(series),
        series,
        title=title,
        scales={"x": {"time": False}, "y": {"auto": True}},
        aspect=2.0,
    )


class ClientPlots:
    """One browser's plots, under a checkbox: made when it is ticked, removed when it is cleared.

    (Not made hidden at connection: a new browser's panel costs the server less, as before.)
    ``traces`` gives the traces now, for the plots' first picture, at rest too.
    """

    def __init__(self, gui: viser.GuiApi, traces: Callable[[], PlotData | None]) -> None:
        self._gui = gui
        self._traces = traces
        self._folder = gui.add_folder("Plots", order=4, expand_by_default=False)
        with self._folder:
            self.live = gui.add_checkbox(
                "Live plots",
                initial_value=False,
                hint="Tracking error, the weights' trade-off and the fulcrum's motion. "
                "Costly where the browser renders in software: its page may pause for a second at each update",
            )
        self._plots: tuple[viser.GuiUplotHandle, ...] = ()
        self._lock = threading.Lock()  # the checkbox's callback (viser's pool) and show (the publisher)
        self.live.on_update(lambda _: self._live_toggled())

    def _live_toggled(self) -> None:
        with self._lock:
            if self.live.value and not self._plots:
                gui = self._gui
                with self._folder:
                    self._plots = (
                        _time_plot(gui, "Gaze tracking error, translation (mm)", ("x mm", "y mm", "z mm")),
                        _time_plot(gui, "Gaze tracking error, rotation (mrad)", ("rx mrad", "ry mrad", "rz mrad")),
                        # The trade-off the weights make (Section 4): the mode's H rows against its L rows.
                        _time_plot(
                            gui,
                            "Task rows: tracking error by weight (mm, rotations as arcs)",
                            ("H rows mm", "L rows mm"),
                        ),
                        _time_plot(gui, "Fulcrum x, y motion per cycle (µm)", ("x µm", "y µm")),
                    )
                self._send(self._traces())
            elif not self.live.value:
                for plot in self._plots:
                    plot.remove()
                self._plots = ()

    @property
    def showing(self) -> bool:
        return bool(self._plots)

    def show(self, data: PlotData | None) -> None:
        """The traces now (the publisher's), if this browser shows its plots."""
        with self._lock:
            if self._plots:
                self._send(data)

    def _send(self, data: PlotData | None) -> None:
        if data is None:
            return
        position, rotation, task_rows, fulcrum = self._plots
        position.data = data.position
        rotation.data = data.rotation
        task_rows.data = data.task_rows
        fulcrum.data = data.fulcrum
