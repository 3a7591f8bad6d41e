"""Shared fixtures: one robot model per session (building it parses the URDF), and the browser."""

from __future__ import annotations

import os
import shutil
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from hisar.geometry import Geometry
from hisar.robot import Robot


@pytest.fixture(scope="session")
def robot() -> Robot:
    return Robot()


@pytest.fixture(scope="session")
def geometry(robot: Robot) -> Geometry:
    return robot.geometry


@pytest.fixture(autouse=True)
def _registry_as_found() -> Iterator[None]:
    """The Follow mode is registered on demand (a run with a second instrument, hisar.follow): a test
    that ran one leaves the registry of the paper's four modes as it found it."""
    from hisar.modes import Mode, unregister

    before = list(Mode)
    yield
    from hisar.follow import FOLLOW

    if FOLLOW.name not in before and FOLLOW.name in list(Mode):
        unregister(FOLLOW.name)


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261212)


CHROMIUM = os.environ.get("HISAR_CHROMIUM", "/usr/bin/chromium")


@pytest.fixture(scope="session")
def server_gl() -> None:
    """OpenGL on this machine without a window (EGL), which the server renders the scope monitor with."""
    try:
        import moderngl

        moderngl.create_standalone_context(backend="egl").release()
    except Exception as error:  # no libEGL, no driver: any failure of the driver
        message = f"no OpenGL through EGL here ({error})"
        if os.environ.get("CI"):
            pytest.fail(message + " (CI must install Mesa's EGL: see .ci/run)")
        pytest.skip(message)


@pytest.fixture(scope="session")
def browser() -> Iterator[object]:
    if not Path(CHROMIUM).exists() and not shutil.which("chromium"):
        message = f"chromium not found at {CHROMIUM}"
        if os.environ.get("CI"):
            pytest.fail(message + " (CI must install it: see .ci/run)")
        pytest.skip(message)
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        # Software WebGL: there is no GPU here.
        browser = p.chromium.launch(
            executable_path=CHROMIUM if Path(CHROMIUM).exists() else shutil.which("chromium"),
            args=["--use-angle=swiftshader", "--enable-unsafe-swiftshader"],
        )
        yield browser
        browser.close()
