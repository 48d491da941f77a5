"""Built-in robot and camera models.

- the 2016 RoVi1 workcell: the Mitsubishi PA10 arm and its camera (`pa10`, `pa10_camera`);
- a free-flying camera for the standard visual-servoing cases (`free_camera`).
"""

from __future__ import annotations

from ._free_camera import FREE_CAMERA_FRAME, free_camera, pose_configuration
from ._pa10 import PA10_HOME, pa10, pa10_camera

__all__ = [
    "FREE_CAMERA_FRAME",
    "PA10_HOME",
    "free_camera",
    "pa10",
    "pa10_camera",
    "pose_configuration",
]
