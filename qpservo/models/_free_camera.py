"""A free-flying camera: a robot whose configuration is the camera's pose.

The standard image-based visual-servoing cases (ViSP's ``tutorial-ibvs-4pts``, the IBVS examples
of Corke's *Robotics, Vision and Control*) servo a camera that moves freely in space. Here that
camera is a `Robot` over a Pinocchio model with one free-flyer joint, so the same servo loop,
limits and solvers run on it as on an arm.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from .._validation import FloatArray, as_float_array
from ..errors import RangeError, ShapeError
from ..robot import JointLimits, Robot

__all__ = ["FREE_CAMERA_FRAME", "free_camera", "pose_configuration"]

FREE_CAMERA_FRAME = "camera"
"""Name of the free camera's optical frame (x right, y down, z forward)."""

#: Tolerance of the rigid-transform check of a start pose.
_RIGID_TOL = 1e-6


def _rigid(T: ArrayLike, name: str) -> FloatArray:
    """A ``(4, 4)`` rigid transform ``[R p; 0 0 0 1]`` with ``R`` a rotation, or a `ShapeError` naming it."""
    arr = as_float_array(T, name, (4, 4), units="[m] (a world-from-camera pose)")
    R = arr[:3, :3]
    if (
        np.abs(R @ R.T - np.eye(3)).max() > _RIGID_TOL
        or np.linalg.det(R) <= 0.0
        or np.abs(arr[3] - [0.0, 0.0, 0.0, 1.0]).max() > 1e-12
    ):
        raise ShapeError(f"{name}: expected a rigid (4, 4) pose [R p; 0 0 0 1] with R a rotation, got {arr.tolist()}")
    return arr


def pose_configuration(T: ArrayLike) -> FloatArray:
    """The free camera's configuration for a world-from-optical-frame pose.

    Parameters
    ----------
    T
        ``(4, 4)`` world-from-camera pose [m]: a rigid transform.

    Returns
    -------
    q : ndarray
        ``(7,)`` position ``(x, y, z)`` [m] then the unit quaternion ``(qx, qy, qz, qw)``: Pinocchio's
        ``SE3ToXYZQUAT``, the free-flyer joint's coordinates.

    Raises
    ------
    ShapeError
        If ``T`` is not a ``(4, 4)`` rigid transform.
    """
    arr = _rigid(T, "T")
    # Re-orthonormalise R (within the tolerance above) so the quaternion is a unit one.
    u, _, vt = np.linalg.svd(arr[:3, :3])
    M = pin.SE3(u @ vt, arr[:3, 3].copy())
    return np.array(pin.SE3ToXYZQUAT(M), dtype=float)


def _velocity_limits(value: ArrayLike | None) -> FloatArray:
    if value is None:
        return np.full(6, math.inf)
    arr = np.asarray(value, dtype=object)
    if arr.ndim == 0:
        v = as_float_array(value, "velocity_limits", (), units="[m/s, rad/s]", finite=False)
        out = np.full(6, float(v))
    else:
        out = np.array(as_float_array(value, "velocity_limits", (6,), units="[m/s, rad/s]", finite=False))
    if np.isnan(out).any() or not (out > 0.0).all():
        raise RangeError(
            "velocity_limits: expected limits > 0 (inf: none), (vx, vy, vz) [m/s] then (wx, wy, wz) [rad/s], "
            f"got {out.tolist()}"
        )
    return out


def free_camera(
    start: ArrayLike | None = None,
    *,
    velocity_limits: ArrayLike | None = None,
    name: str = "free_camera",
) -> Robot:
    """A free-flying camera: a `Robot` whose configuration is the optical frame's pose.

    The model has one Pinocchio free-flyer joint (``nq = 7``: position and unit quaternion;
    ``n = nv = 6``) and the frame ``"camera"`` on it, the optical frame (x right, y down,
    z forward). A motion ``dq = (v, ω)`` is the camera's displacement twist over one period in its
    own frame: ``v`` [m] the translation, ``ω`` [rad] the rotation vector, and
    ``robot.integrate(q, dq)`` moves the pose by the SE(3) exponential, ``T ← T · exp(dq)`` (ViSP's
    ``vpSimulatorCamera`` with its twist times the sampling time). The camera Jacobian is the
    identity. There are no position limits.

    Parameters
    ----------
    start
        ``(4, 4)`` world-from-optical-frame start pose [m]; ``robot.home`` is its configuration.
        Default: the identity (the camera at the world origin, looking along the world's z).
    velocity_limits
        Limits of the twist's components: None (default) for none (``inf``), one number for all
        six, or ``(6,)``: ``(vx, vy, vz)`` [m/s] then ``(ωx, ωy, ωz)`` [rad/s], each > 0 (``inf``
        where there is no limit). `qpservo.limits.VelocityLimit` then bounds each period's step
        by ``v_max (dt − tau)``.
    name
        The robot's name in messages and records.

    Returns
    -------
    Robot
        ``nq = 7``, ``n = 6``, ``camera_frame == "camera"``, no acceleration limits.

    Raises
    ------
    ShapeError
        If ``start`` is not a ``(4, 4)`` rigid transform, or ``velocity_limits`` has the wrong shape.
    RangeError
        If a velocity limit is not > 0.

    Examples
    --------
    >>> import numpy as np
    >>> T = np.eye(4); T[2, 3] = -0.75
    >>> cam = free_camera(T)
    >>> cam.nq, cam.n
    (7, 6)
    >>> bool(np.allclose(cam.camera_pose(cam.home), T))
    True
    """
    T = np.eye(4) if start is None else _rigid(start, "start")
    v_max = _velocity_limits(velocity_limits)
    home = pose_configuration(T)
    model = pin.Model()
    model.name = name
    joint = model.addJoint(0, pin.JointModelFreeFlyer(), pin.SE3.Identity(), "free_flyer")
    model.addFrame(pin.Frame(FREE_CAMERA_FRAME, joint, pin.SE3.Identity(), pin.FrameType.OP_FRAME))
    limits = JointLimits(
        q_min=np.full(model.nq, -math.inf),
        q_max=np.full(model.nq, math.inf),
        v_max=v_max,
        a_max=np.full(model.nv, math.inf),
    )
    return Robot(model, camera_frame=FREE_CAMERA_FRAME, limits=limits, home=home, name=name)
