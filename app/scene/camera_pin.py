"""A browser's camera pinned to a pose: any orbit, pan, dolly or key move of viser's camera is undone.

viser 1.1.1's client lets the server set its camera but not disable its camera controls (its camera
locks are leased only by the client's own drags), and its camera keys (W A S D Q E and the arrows)
cannot be switched off. So a pin undoes each move instead: the browser reports its camera after
every change (``client.camera.on_update``), and a report away from the pinned pose sends the pose
back at once, in the same server turn, without waiting for the scene publisher's next frame.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import viser

POSITION_TOLERANCE_M = 1e-4  # the browser reports float32 poses: well above their rounding
ANGLE_TOLERANCE_RAD = 1e-3


def rotation_angle(wxyz_a: np.ndarray, wxyz_b: np.ndarray) -> float:
    """The rotation angle between two unit quaternions (q and -q are one rotation)."""
    dot = abs(float(np.dot(wxyz_a, wxyz_b)))
    return 2.0 * float(np.arccos(min(1.0, dot)))


class CameraPin:
    """Hold one browser's camera on a pose (position in {b}, wxyz in viser's OpenCV convention)."""

    def __init__(self, client: viser.ClientHandle) -> None:
        self.client = client
        self._lock = threading.Lock()
        self._pose: tuple[np.ndarray, np.ndarray] | None = None
        self._off_since: float | None = None  # when the browser first reported a pose off the pin
        self._release_at: float | None = None  # a release waiting for the page to settle on the pin
        self.undone = 0  # moves undone
        self.undo_times: list[float] = []  # s from the first report off the pin to the first back on it
        self.reports = 0  # camera reports from the browser while pinned
        self.back_on_pin = True  # the browser's last report (while pinned) was on the pinned pose
        client.camera.on_update(self._reported)

    @property
    def pinned(self) -> bool:
        """Whether a report of the page now would be undone (a pending release counts until it is due)."""
        release_at = self._release_at
        return self._pose is not None and (release_at is None or time.monotonic() <= release_at)

    def hold(self, position: np.ndarray, wxyz: np.ndarray) -> None:
        """Pin the camera to this pose and send it (a no-op for viser if the browser is already there)."""
        with self._lock:
            self._release_at = None
            self._pose = (np.array(position, dtype=float), np.array(wxyz, dtype=float))
            self._send(*self._pose)

    def hold_here(self) -> None:
        """Pin the camera where the browser last reported it."""
        camera = self.client.camera
        self.hold(np.array(camera.position), np.array(camera.wxyz))

    def release(self, settle_s: float = 0.0) -> None:
        """Unpin now, or (``settle_s`` > 0) at the page's next report on the pin: a move the page
        made just before (its camera keys act until their keyup) is still undone. After ``settle_s``
        the next report is the page's own."""
        with self._lock:
            if settle_s > 0 and self._pose is not None:
                self._release_at = time.monotonic() + settle_s
                return
            self._pose = None
            self._off_since = None
            self._release_at = None

    def on_pin(self, position: np.ndarray, wxyz: np.ndarray) -> bool:
        """Whether a camera pose is the pinned one, within the tolerances (True when not pinned)."""
        pose = self._pose
        if pose is None:
            return True
        return bool(
            np.linalg.norm(np.asarray(position) - pose[0]) <= POSITION_TOLERANCE_M
            and rotation_angle(np.asarray(wxyz), pose[1]) <= ANGLE_TOLERANCE_RAD
        )

    def _send(self, position: np.ndarray, wxyz: np.ndarray) -> None:
        camera = self.client.camera
        with self.client.atomic():
            camera.wxyz = wxyz
            camera.position = position  # after wxyz: the orientation setter keeps the old position

    def _reported(self, camera: viser.CameraHandle) -> None:
        position, wxyz = np.array(camera.position), np.array(camera.wxyz)
        with self._lock:
            pose = self._pose
            if pose is None:
                return
            if self._release_at is not None and time.monotonic() > self._release_at:
                self._pose = self._off_since = self._release_at = None
                return
            self.reports += 1
            self.back_on_pin = self.on_pin(position, wxyz)
            if self.back_on_pin:
                if self._off_since is not None:
                    self.undo_times.append(time.monotonic() - self._off_since)
                    self._off_since = None
                if self._release_at is not None:  # settled: the release asked for
                    self._pose = self._release_at = None
                return
            if self._off_since is None:
                self._off_since = time.monotonic()
                self.undone += 1
            self._send(*pose)
