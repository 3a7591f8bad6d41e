"""A supervisor's stop (SIGTERM to the whole process group, as systemd sends it) and Ctrl-C are clean stops."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import pytest

from app.monitor.render import RENDER_NICENESS
from tests.waiting import until


def _processes() -> dict[int, tuple[str, int, int]]:
    """Every live (non-zombie) process: its state, parent and process group, from /proc."""
    found = {}
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[0] != "Z":
            found[int(entry)] = (fields[0], int(fields[1]), int(fields[2]))
    return found


def _group_members(pgid: int) -> list[int]:
    """Live processes of the process group ``pgid``."""
    return [pid for pid, (_, _, group) in _processes().items() if group == pgid]


def _children(pid: int) -> list[int]:
    """Live processes whose parent is ``pid`` (the control process has a session of its own, app/loop/child.py)."""
    return [child for child, (_, parent, _) in _processes().items() if parent == pid]


@pytest.mark.parametrize("signal_name", ["SIGTERM", "SIGINT"])
def test_a_stop_signal_to_the_process_group_stops_cleanly_and_leaves_no_child(
    signal_name: str, server_gl: None
) -> None:
    """A supervisor's SIGTERM, and Ctrl-C in the terminal (SIGINT to the foreground group), once every
    child runs (the control loop's, the scope monitor's render): a clean stop, no traceback."""
    process = subprocess.Popen(
        [sys.executable, "-m", "app.cli", "--port", "0"],
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,  # its own process group, as under a supervisor
    )
    pgid = process.pid
    try:
        seen = []
        for line in process.stdout:  # type: ignore[union-attr]
            seen.append(line)
            if "ready at" in line:
                break
        assert "ready at" in seen[-1], "".join(seen)
        # Its children: the control process, multiprocessing's resource tracker, the scope monitor's
        # render process (which lowers its priority once it runs: its signal handlers are set by then).
        until(
            lambda: any(os.getpriority(os.PRIO_PROCESS, c) == RENDER_NICENESS for c in _children(process.pid)),
            "the scope monitor's render process never started",
        )
        children = _children(process.pid)
        assert len(children) >= 3, children
        os.killpg(pgid, getattr(signal, signal_name))
        rest, _ = process.communicate(timeout=15)
        output = "".join(seen) + rest
        assert process.returncode == 0, output
        assert "ERROR" not in output and "died" not in output, output
        assert f"stopped ({signal_name})" in output and "Traceback" not in output, output
        deadline = time.monotonic() + 5.0
        while left := [pid for pid, (_, _, group) in _processes().items() if pid in children or group == pgid]:
            assert time.monotonic() < deadline, f"left behind: {left}"
            time.sleep(0.05)
    finally:
        if _group_members(pgid):
            os.killpg(pgid, signal.SIGKILL)
        if process.poll() is None:
            process.kill()
            process.communicate(timeout=5)
