"""Built-in robot and camera models.

- the 2016 RoVi1 workcell: the Mitsubishi PA10 arm and its camera (`pa10`, `pa10_camera`);
- the Franka Emika Panda with a flange camera and a marker scenario (`panda`, `panda_camera`,
  `panda_marker_poses`);
- a free-flying camera for the standard visual-servoing cases (`free_camera`).
"""

from __future__ import annotations

from ._free_camera import FREE_CAMERA_FRAME, free_camera, pose_configuration
from ._pa10 import PA10_HOME, pa10, pa10_camera
from ._panda import (
    PANDA_ACCELERATION_LIMITS,
    PANDA_CAMERA_ON_FLANGE,
    PANDA_DH,
    PANDA_HOME,
    PANDA_JERK_LIMITS,
    PANDA_MARKER_START,
    PANDA_MOTION_FILE,
    panda,
    panda_camera,
    panda_marker_poses,
)

__all__ = [
    "FREE_CAMERA_FRAME",
    "PA10_HOME",
    "PANDA_ACCELERATION_LIMITS",
    "PANDA_CAMERA_ON_FLANGE",
    "PANDA_DH",
    "PANDA_HOME",
    "PANDA_JERK_LIMITS",
    "PANDA_MARKER_START",
    "PANDA_MOTION_FILE",
    "free_camera",
    "pa10",
    "pa10_camera",
    "panda",
    "panda_camera",
    "panda_marker_poses",
    "pose_configuration",
]
