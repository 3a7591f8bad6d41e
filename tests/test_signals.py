"""A supervisor's stop (SIGTERM to the whole process group, as systemd sends it) is a clean stop."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time


def _group_members(pgid: int) -> list[int]:
    """Live (non-zombie) processes of the process group ``pgid``, from /proc."""
    members = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        state, process_group = fields[0], int(fields[2])
        if process_group == pgid and state != "Z":
            members.append(int(entry))
    return members


def test_sigterm_to_the_process_group_stops_cleanly_and_leaves_no_child() -> None:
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
        assert len(_group_members(pgid)) >= 2, "the control loop should run in a child process of the group"
        os.killpg(pgid, signal.SIGTERM)
        rest, _ = process.communicate(timeout=15)
        output = "".join(seen) + rest
        assert process.returncode == 0, output
        assert "ERROR" not in output and "died" not in output, output
        assert "stopped (SIGTERM)" in output, output
        deadline = time.monotonic() + 5.0
        while _group_members(pgid):
            assert time.monotonic() < deadline, f"left behind: {_group_members(pgid)}"
            time.sleep(0.05)
    finally:
        if _group_members(pgid):
            os.killpg(pgid, signal.SIGKILL)
        if process.poll() is None:
            process.kill()
            process.communicate(timeout=5)
