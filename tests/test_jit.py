"""The compiled kernels (hisar.jit) and their plain-Python form compute the same control cycle."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from app import cli, runs
from hisar import jit
from hisar.assets import asset

SCRIPT = str(asset("scripts/zoom-in-out.script"))


def final_joints(env: dict[str, str]) -> list[float]:
    """hisar-demo --headless on the script, in a process of its own: the joints it ends on."""
    out = subprocess.run(
        [sys.executable, "-m", "app.cli", "--headless", "--rate", "500", "--script", SCRIPT],
        capture_output=True,
        text=True,
        check=True,
        timeout=600,
        env={**os.environ, **env},
    ).stdout
    return json.loads(out)["final_joints_rad"]


@pytest.mark.slow
def test_the_kernels_compiled_and_as_python_give_the_same_trajectory() -> None:
    if not jit.COMPILED:
        pytest.skip("numba is not installed: the kernels only run as Python here")
    compiled = final_joints({"HISAR_NO_JIT": ""})
    python = final_joints({"HISAR_NO_JIT": "1"})
    # The same arithmetic in the same order: any difference is the compiler's rounding, far below a nanoradian.
    np.testing.assert_allclose(compiled, python, rtol=0, atol=1e-12)
    args = cli.parse_args(["--headless", "--rate", "500", "--script", SCRIPT])
    loop = runs.loop_for(args, cli.config_for(args))
    while not loop.source_finished:  # and in this process (compiled, or not), the same again
        loop.run_cycles(1)
    np.testing.assert_allclose(loop.teleop.sim.plant.q, compiled, rtol=0, atol=1e-12)
