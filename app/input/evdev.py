"""Linux evdev, read directly: the kernel's ``struct input_event`` stream of a gamepad or a 3D mouse.

viser 1.1.1's page runs none of our JavaScript (``gui.add_html`` sets innerHTML: scripts do not run,
and the client has no Gamepad API or WebHID code), so a device is read on the machine that runs the
server, from ``/dev/input/event*``, with no compiled dependency: ``struct`` for the events and
``fcntl.ioctl`` for the device's name, ids and axis ranges.

Each event is 24 bytes on a 64-bit kernel: ``struct timeval`` (two longs), u16 type, u16 code, s32
value; a frame of changes ends with ``EV_SYN/SYN_REPORT``. A FIFO or a regular file holding the same
bytes is a device too (how the tests simulate one): the ioctls fail there, and the documented default
ranges below stand in (``DEFAULT_ABS``; a 3D mouse's ``FULL_SCALE_3D``).
"""

from __future__ import annotations

import errno
import fcntl
import glob
import os
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

EVENT = struct.Struct("llHHi")  # struct input_event: tv_sec, tv_usec, type, code, value
EVENT_SIZE = EVENT.size  # 24 on 64-bit Linux

EV_SYN, EV_KEY, EV_REL, EV_ABS = 0x00, 0x01, 0x02, 0x03
SYN_REPORT = 0
ABS_X, ABS_Y, ABS_Z, ABS_RX, ABS_RY, ABS_RZ = range(6)  # also REL_X .. REL_RZ: the same codes
BTN_MISC, BTN_SOUTH = 0x100, 0x130  # a 3D mouse's buttons are BTN_0.. (0x100), a gamepad's BTN_SOUTH..

# Axis ranges where the device cannot be asked (a FIFO, a file): the Xbox pad driver's (xpad) sticks,
# the common case; a 3D mouse (3Dconnexion, EV_REL or EV_ABS) reports about ±350 at full deflection.
DEFAULT_ABS = (-32768, 32767)
FULL_SCALE_3D = 350

SPACEMOUSE_VENDORS = {0x256F}  # 3Dconnexion's own id
LOGITECH, LOGITECH_3D_PRODUCTS = 0x046D, range(0xC600, 0xC700)  # 3Dconnexion under Logitech: 046d:c6xx


def _ioc_read(nr: int, size: int) -> int:
    """_IOR('E', nr, size) of <linux/ioctl.h>."""
    return (2 << 30) | (size << 16) | (ord("E") << 8) | nr


EVIOCGID = _ioc_read(0x02, 8)  # struct input_id: bustype, vendor, product, version (u16 each)
_ABSINFO = struct.Struct("6i")  # struct input_absinfo: value, minimum, maximum, fuzz, flat, resolution


def eviocgname(length: int = 256) -> int:
    return _ioc_read(0x06, length)


def eviocgabs(axis: int) -> int:
    return _ioc_read(0x40 + axis, _ABSINFO.size)


@dataclass(frozen=True)
class InputEvent:
    type: int
    code: int
    value: int


@dataclass(frozen=True)
class AbsRange:
    """An absolute axis' range (EVIOCGABS): its raw value maps to [-1, 1] about the centre."""

    minimum: int
    maximum: int
    flat: int = 0  # the driver's own dead zone, raw units

    def normalised(self, value: int) -> float:
        half = (self.maximum - self.minimum) / 2.0
        if half <= 0:
            return 0.0
        return max(-1.0, min(1.0, (value - (self.maximum + self.minimum) / 2.0) / half))

    @property
    def flat_fraction(self) -> float:
        half = (self.maximum - self.minimum) / 2.0
        return self.flat / half if half > 0 else 0.0


def encode(events: list[tuple[int, int, int]], seconds: float = 0.0) -> bytes:
    """The bytes the kernel writes for ``(type, code, value)`` events (a simulated device writes these)."""
    sec, usec = int(seconds), int((seconds % 1.0) * 1e6)
    return b"".join(EVENT.pack(sec, usec, t, c, v) for t, c, v in events)


class EventStream:
    """Cuts a byte stream into events (a FIFO may deliver part of one)."""

    def __init__(self) -> None:
        self._pending = b""

    def feed(self, data: bytes) -> Iterator[InputEvent]:
        data = self._pending + data
        whole = len(data) - len(data) % EVENT_SIZE
        self._pending = data[whole:]
        for _, _, type_, code, value in EVENT.iter_unpack(data[:whole]):
            yield InputEvent(type_, code, value)


@dataclass(frozen=True)
class DeviceInfo:
    """What the kernel says about a device; for a FIFO or a file, the path's name and no ids."""

    name: str
    vendor: int | None = None
    product: int | None = None
    abs_ranges: tuple[tuple[int, AbsRange], ...] = ()  # the axes the device has

    @property
    def spacemouse(self) -> bool:
        return self.vendor in SPACEMOUSE_VENDORS or (
            self.vendor == LOGITECH and self.product is not None and self.product in LOGITECH_3D_PRODUCTS
        )


def query(fd: int, path: str) -> DeviceInfo:
    """Name, vendor, product and axis ranges by ioctl; the path's name and defaults where it fails."""
    try:
        name = fcntl.ioctl(fd, eviocgname(), bytes(256)).split(b"\0", 1)[0].decode("utf-8", "replace")
        _, vendor, product, _ = struct.unpack("4H", fcntl.ioctl(fd, EVIOCGID, bytes(8)))
    except OSError as error:
        if error.errno not in (errno.ENOTTY, errno.EINVAL):
            raise
        return DeviceInfo(Path(path).name)
    ranges = []
    for axis in range(ABS_X, ABS_RZ + 1):
        try:
            _, low, high, _, flat, _ = _ABSINFO.unpack(fcntl.ioctl(fd, eviocgabs(axis), bytes(_ABSINFO.size)))
        except OSError:
            continue
        if high > low:  # an axis the device lacks reads as all zeros
            ranges.append((axis, AbsRange(low, high, flat)))
    return DeviceInfo(name or Path(path).name, vendor, product, tuple(ranges))


def _sysfs_id(event_node: str, field: str) -> int | None:
    try:
        return int(Path(f"/sys/class/input/{event_node}/device/id/{field}").read_text().strip(), 16)
    except (OSError, ValueError):
        return None


def discover() -> list[str]:
    """The devices ``--input-device auto`` opens: every joystick udev names by id, and 3D mice by vendor."""
    found = sorted(glob.glob("/dev/input/by-id/*event-joystick"))
    seen = {os.path.realpath(p) for p in found}
    for node in sorted(glob.glob("/dev/input/event*")):
        name = os.path.basename(node)
        info = DeviceInfo(name, _sysfs_id(name, "vendor"), _sysfs_id(name, "product"))
        if info.spacemouse and os.path.realpath(node) not in seen:
            found.append(node)
            seen.add(os.path.realpath(node))
    return found
