"""The Franka Emika Panda 7-DOF arm with a camera on its flange, and a marker scenario for it.

The kinematics are Franka's published modified Denavit-Hartenberg table, written as a URDF by
hand (``qpservo/data/panda.urdf``); the limits are Franka's published joint-space limits
("Robot and interface specifications" of the Franka Control Interface documentation, Panda).
The camera, its mounting and the marker path are qpservo's own choices, documented below.
"""

from __future__ import annotations

import math
from importlib.resources import as_file, files

import numpy as np

from .._validation import FloatArray
from ..camera import Camera
from ..robot import Robot
from ..sequences import load_sequence, pose_from_xyz_rpy

__all__ = [
    "PANDA_ACCELERATION_LIMITS",
    "PANDA_CAMERA_ON_FLANGE",
    "PANDA_DH",
    "PANDA_HOME",
    "PANDA_JERK_LIMITS",
    "PANDA_MARKER_START",
    "PANDA_MOTION_FILE",
    "panda",
    "panda_camera",
    "panda_marker_poses",
]

PANDA_DH: tuple[tuple[float, float, float], ...] = (
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -math.pi / 2),
    (0.0, 0.316, math.pi / 2),
    (0.0825, 0.0, math.pi / 2),
    (-0.0825, 0.384, -math.pi / 2),
    (0.0, 0.0, math.pi / 2),
    (0.088, 0.0, math.pi / 2),
    (0.0, 0.107, 0.0),
)
"""Franka's modified DH table (Craig): ``(a [m], d [m], α [rad])`` of joints 1-7, then the flange
(``θ = 0``). Frame i = frame (i − 1) · RotX(α) · TransX(a) · RotZ(θ_i) · TransZ(d)."""

PANDA_HOME = (0.0, -math.pi / 4, 0.0, -3.0 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4)
"""Franka's "ready" configuration [rad] (libfranka's examples): the flange points down, about
0.59 m above the base; the camera then looks down at the table 0.55 m below it."""

PANDA_ACCELERATION_LIMITS = (15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0)
"""Franka's joint acceleration limits ``q̈_max`` [rad/s²] (URDF has no field for them)."""

PANDA_JERK_LIMITS = (7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0)
"""Franka's joint jerk limits ``q⃛_max`` [rad/s³]: metadata only (qpservo has no jerk limit)."""

PANDA_CAMERA_ON_FLANGE: FloatArray = np.array(
    [
        [math.cos(math.pi / 4), -math.sin(math.pi / 4), 0.0, 0.06 * math.sin(math.pi / 4)],
        [math.sin(math.pi / 4), math.cos(math.pi / 4), 0.0, -0.06 * math.cos(math.pi / 4)],
        [0.0, 0.0, 1.0, 0.04],
        [0.0, 0.0, 0.0, 1.0],
    ]
)
"""The hand-eye transform, flange-from-optical-frame ``(4, 4)`` [m]: RotZ(45°) · Trans(0, −0.06, 0.04).

The optical frame (x right, y down, z forward) looks along the flange's z axis, 4 cm in front of the
flange face and 6 cm off its axis toward the image's top; its image x axis is 45° from the flange's
x, so at `PANDA_HOME` the image's x is the world's −y and its y the world's −x."""
PANDA_CAMERA_ON_FLANGE.flags.writeable = False

PANDA_MOTION_FILE = "PandaMarkerMotion.txt"
"""The Panda scenario's motion file in ``qpservo/data/motions/`` (the course's format)."""

#: The marker path's centre: on the table, 0.5 m below the camera at home, the three 2016 points
#: around the optical axis; the Marker frame's z up (facing the camera), its x along the world's −y.
_PATH_CENTRE = (0.32, 0.05, 0.05)
_PATH_ROLL = -math.pi / 2
_PATH_STEPS = 250

PANDA_MARKER_START: FloatArray = pose_from_xyz_rpy(_PATH_CENTRE, (_PATH_ROLL, 0.0, 0.0))
"""The scenario's world-from-Marker start pose ``(4, 4)`` [m] (line 0 of the motion file): on the
table at z = 0.05 m, 0.5 m below the camera at `PANDA_HOME`, the Marker's z facing up."""
PANDA_MARKER_START.flags.writeable = False


def _marker_path(steps: int = _PATH_STEPS) -> FloatArray:
    """The scenario's marker poses as ``(steps, 6)`` rows ``x y z R P Y`` [m, rad] (RobWork RPY).

    A figure-eight over the table (±0.15 m across, ±0.08 m to and fro), lifted up to 6 cm toward
    the camera halfway, turning ±0.35 rad about the vertical and tilting ±0.1 rad, with a time warp
    ``s = u − sin(2πu) / 2π`` so the marker starts and stops at rest. The motion file is this, written
    with ``repr`` floats.
    """
    u = np.arange(steps) / (steps - 1)
    s = u - np.sin(2.0 * np.pi * u) / (2.0 * np.pi)
    a, b = 2.0 * np.pi * s, 4.0 * np.pi * s
    x0, y0, z0 = _PATH_CENTRE
    rows = np.empty((steps, 6))
    rows[:, 0] = x0 + 0.08 * np.sin(b)
    rows[:, 1] = y0 + 0.15 * np.sin(a)
    rows[:, 2] = z0 + 0.03 * (1.0 - np.cos(a))
    rows[:, 3] = _PATH_ROLL + 0.35 * np.sin(a)
    rows[:, 4] = 0.1 * np.sin(b)
    rows[:, 5] = 0.0
    return rows


def _motion_text(rows: FloatArray) -> str:
    """The course's motion-file text: tab-separated, CRLF, no newline after the last line."""
    return "\r\n".join("\t".join(repr(float(v)) for v in row) for row in rows)


def panda() -> Robot:
    """The Franka Emika Panda 7-DOF arm with a camera on its flange.

    Loaded from the shipped ``panda.urdf`` (written from Franka's modified DH table, `PANDA_DH`)
    through `Robot.from_urdf`. The world frame is the base ``panda_link0``; ``panda_link1`` ...
    ``panda_link7`` are the DH frames, ``panda_link8`` the flange (the tool frame), ``"camera"`` the
    optical frame (x right, y down, z forward) at `PANDA_CAMERA_ON_FLANGE` on the flange.

    Limits: Franka's published joint limits (Franka Control Interface documentation, "Robot and
    interface specifications", Panda): position ``q_min``/``q_max`` and velocity ``q̇_max``
    (2.175 rad/s for joints 1-4, 2.61 rad/s for 5-7) from the URDF, acceleration
    `PANDA_ACCELERATION_LIMITS` (15, 7.5, 10, 12.5, 15, 20, 20 rad/s²); the jerk limits
    `PANDA_JERK_LIMITS` are not enforced (qpservo has no jerk limit). Home is Franka's "ready"
    pose `PANDA_HOME`.

    Returns
    -------
    Robot
        A fresh robot (its own Pinocchio workspace) with n = 7 joints.
    """
    resource = files("qpservo") / "data" / "panda.urdf"
    with as_file(resource) as path:
        return Robot.from_urdf(
            path,
            camera_frame="camera",
            tool_frame="panda_link8",
            home=PANDA_HOME,
            acceleration_limits=PANDA_ACCELERATION_LIMITS,
            name="Panda",
        )


def panda_camera() -> Camera:
    """The Panda's flange camera: 640×480 px, 42° vertical field of view (f ≈ 625.2 px).

    Roughly the colour stream of an Intel RealSense D435 (a common wrist camera on a Panda), as a
    distortion-free pinhole with the principal point at the image centre; it is a stand-in, not a
    calibration.

    Returns
    -------
    Camera
        640 × 480 px, 42° vertical field of view (``fx = fy ≈ 625`` px), principal point at the centre.
    """
    return Camera.from_fov(42.0, 640, 480)


def panda_marker_poses() -> FloatArray:
    """The Panda scenario: the marker's path, one pose per control period.

    Loaded from ``qpservo/data/motions/PandaMarkerMotion.txt`` (the course's motion-file format:
    ``x y z R P Y`` per line, RobWork RPY). The marker starts at `PANDA_MARKER_START`, runs a
    figure-eight over the table (±0.15 m, ±0.08 m, up to 6 cm toward the camera, turning ±0.35 rad
    and tilting ±0.1 rad) and stops there again, at rest at both ends, in 250 periods (at most
    11 mm and 20 mrad a period, like the course's medium sequence). Track the 2016 point sets on it
    (``points=1`` or ``3``), with ``marker_start=PANDA_MARKER_START`` for the target.

    Returns
    -------
    poses : ndarray
        ``(250, 4, 4)`` world-from-Marker homogeneous transforms [m], one per control period.
    """
    resource = files("qpservo") / "data" / "motions" / PANDA_MOTION_FILE
    with as_file(resource) as path:
        return load_sequence(path)
