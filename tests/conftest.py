"""Shared fixtures: robots are loaded once per session (parsing the G1 URDF costs ~0.1 s each time)."""

from __future__ import annotations

import pytest

from hybridopt.model.robot import Robot, load_robot
from tests import ROOT


@pytest.fixture(scope="session")
def g1() -> Robot:
    return load_robot(ROOT / "robots" / "g1" / "robot.yaml")


@pytest.fixture(scope="session")
def rabbit() -> Robot:
    return load_robot(ROOT / "robots" / "rabbit" / "robot.yaml")


@pytest.fixture(params=["g1", "rabbit"], scope="session")
def robot(request) -> Robot:
    return request.getfixturevalue(request.param)
