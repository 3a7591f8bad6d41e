"""Shared fixtures: one robot model per session (building it parses the URDF)."""

from __future__ import annotations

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


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20261212)
