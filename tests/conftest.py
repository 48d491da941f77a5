"""Shared fixtures: the 2016 PA10 and its simulated camera (read-only, so built once)."""

from __future__ import annotations

import pytest

from qpservo.camera import Camera
from qpservo.models import pa10, pa10_camera
from qpservo.robot import Robot


@pytest.fixture(scope="session")
def robot() -> Robot:
    """The shipped PA10 model (tests must not modify it)."""
    return pa10()


@pytest.fixture(scope="session")
def camera() -> Camera:
    """The workcell camera: 50° vertical field of view, 1024×768 px."""
    return pa10_camera()
