"""The image through the laparoscope (hisar.render), rendered on the server in a process of its own.

The scope monitor must refresh at 10 Hz or more while the arm moves, on any browser. A browser that
renders WebGL in software (hospital PCs, VMs, remote desktops) draws our page 2-4 times a second,
and ``client.get_render`` renders inside one of those frames, so a monitor rendered by the page ran
at 0.5 images/s there (bench/page_cost.py). The scope sees only the abdominal cavity, a few thousand
triangles: rendered here, once for every browser, it takes a few milliseconds (a GPU's driver, or
Mesa's llvmpipe where there is none), and each page only shows a 320x240 JPEG.
"""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
from multiprocessing.connection import Connection

import numpy as np
from numpy.typing import NDArray

from hisar.follow import Instrument
from hisar.nogo import NoGoRegion
from hisar.render import Cavity, CavityRenderer
from hisar.transforms import Mat

__all__ = ["Cavity", "CavityRenderer", "RenderProcess"]

RENDER_NICENESS = 10  # the picture yields to the control loop and the browsers on a small machine
STARTUP_S = 30.0  # for the render process to import, open EGL and load the cavity (~1 s here)


class RenderProcess:
    """A :class:`CavityRenderer` in a process of its own, asked for one image at a time.

    OpenGL calls hold Python's GIL for the whole frame: in the server's process another thread
    waited up to 7 ms (p99; 86 ms for the first frame) per image, so the publisher and the websocket
    would wait for every image, and a control loop run as a thread would miss its cycles. Here the
    server's thread only waits on a pipe (which releases the GIL); the pixels come back as bytes.
    """

    def __init__(self, cavity: Cavity, width: int, height: int) -> None:
        context = multiprocessing.get_context("spawn")  # a fresh interpreter: no copy of the server's threads
        self._conn, child = context.Pipe()
        self._process = context.Process(
            target=_serve, args=(child, cavity, width, height), name="hisar-scope-render", daemon=True
        )
        self._process.start()
        child.close()
        self.width, self.height = width, height
        if not self._conn.poll(STARTUP_S):
            self.close()
            raise RuntimeError(f"the scope renderer did not start in {STARTUP_S:.0f} s")
        status, detail = self._conn.recv()
        if status != "ready":
            self.close()
            raise RuntimeError(detail)
        self.renderer: str = detail  # the GL renderer's name

    def render(
        self, pose: Mat, fov: float, instrument: Instrument | None = None, regions: tuple[NoGoRegion, ...] = ()
    ) -> NDArray[np.uint8]:
        """As :meth:`CavityRenderer.render`; EOFError or OSError if the process is gone."""
        self._conn.send((pose, fov, instrument, regions))
        pixels = self._conn.recv_bytes()
        return np.frombuffer(pixels, dtype=np.uint8).reshape(self.height, self.width, 3)

    def close(self) -> None:
        with contextlib.suppress(OSError, ValueError):  # already gone
            self._conn.send(None)
        self._process.join(2.0)
        if self._process.is_alive():
            self._process.terminate()
            self._process.join(2.0)
        self._conn.close()


def _serve(conn: Connection, cavity: Cavity, width: int, height: int) -> None:
    """The render process: open the renderer, say so (or why not), then answer each request with pixels."""
    # Ctrl-C, and a supervisor's SIGTERM, reach the whole process group; the server ends us (its pipe
    # closes). Without this a Ctrl-C printed this process's KeyboardInterrupt traceback to the person.
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, signal.SIG_IGN)
    os.nice(RENDER_NICENESS)
    try:
        renderer = CavityRenderer(cavity, width, height)
    except Exception as error:  # no EGL, no OpenGL 3.3: the server's browsers render instead
        conn.send(("failed", f"{type(error).__name__}: {error}"))
        return
    conn.send(("ready", renderer.renderer))
    try:
        while (request := conn.recv()) is not None:
            conn.send_bytes(renderer.render(*request).tobytes())
    except (EOFError, OSError):  # the server is gone
        pass
    finally:
        renderer.release()
