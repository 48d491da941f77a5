"""The image task: for N tracked points, the image Jacobian ``Z = L · J_cam`` and the current pixels.

``L`` (2N × 6) is the point-feature interaction matrix of `Camera.interaction_matrix` and
``J_cam`` (6 × n) the camera Jacobian of `Robot.camera_jacobian`, both in the optical frame,
so ``Z`` (2N × n) maps a joint step [rad] to the pixel change [px] of a point fixed in the world:
``Δs ≈ Z · dq``. The 2016 report wrote the same matrix as ``J_image · S(q) · J(q)`` in RobWork's
CameraSim frame; see `report_image_jacobian`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from ._validation import FloatArray, as_finite_float, as_float_array
from .camera import Camera, point_interaction
from .errors import DepthError, RangeError, ShapeError
from .robot import Robot

__all__ = [
    "INTERACTIONS",
    "ImageTask",
    "Interaction",
    "check_depth",
    "check_interaction",
    "image_task",
    "points_in_camera",
    "report_image_jacobian",
    "task_from_pixels",
    "task_matrix",
]

Depth = float | Literal["true"]
Interaction = Literal["current", "desired", "mean"]
"""Which interaction matrix ``L`` the task uses: at the current pixels, at the target, or their mean."""
INTERACTIONS = ("current", "desired", "mean")
"""The interaction-matrix choices (as ViSP's ``vpServo`` CURRENT, DESIRED, MEAN)."""


def check_interaction(interaction: str) -> Interaction:
    """An interaction choice, checked: ``"current"``, ``"desired"`` or ``"mean"``.

    Parameters
    ----------
    interaction
        The choice, as a user passed it.

    Returns
    -------
    Interaction
        ``interaction`` itself, once checked.

    Raises
    ------
    RangeError
        If it is none of `INTERACTIONS`.
    """
    if not isinstance(interaction, str) or interaction not in INTERACTIONS:
        raise RangeError(f"interaction: expected one of {INTERACTIONS}, got {interaction!r}")
    return interaction  # type: ignore[return-value]


def task_matrix(
    intrinsics: tuple[float, float, float, float],
    pixels: FloatArray,
    depths: FloatArray,
    jacobian: FloatArray,
    *,
    interaction: Interaction = "current",
    desired: FloatArray | None = None,
) -> FloatArray:
    """The task kernel, unchecked: ``Z = L · J_cam``, the one place qpservo forms it.

    Parameters
    ----------
    intrinsics
        ``(fx, fy, cx, cy)`` [px].
    pixels
        ``(N, 2)`` current pixels [px].
    depths
        ``(N,)`` their depths [m], > 0.
    jacobian
        ``(6, n)`` camera Jacobian in the optical frame.
    interaction
        ``"current"``: ``L`` of the current pixels and depths; ``"desired"``: ``desired`` (the
        interaction matrix of the target pixels at the target depths); ``"mean"``: the mean of the two.
    desired
        ``(2N, 6)`` the target's interaction matrix, for ``"desired"`` and ``"mean"``.

    Returns
    -------
    Z : ndarray
        ``(2N, n)`` the image Jacobian [px/rad], rows ``u1, v1, u2, v2, ...``.
    """
    if interaction == "desired":
        assert desired is not None
        return desired @ jacobian
    fx, fy, cx, cy = intrinsics
    L = point_interaction(fx, fy, cx, cy, pixels, depths)
    if interaction == "mean":
        assert desired is not None
        L += desired
        L *= 0.5
    return L @ jacobian


@dataclass(frozen=True, slots=True)
class ImageTask:
    """The image task at one configuration.

    Attributes
    ----------
    Z
        ``(2N, n)`` image Jacobian [px/rad]; rows alternate u, v per point.
    pixels
        ``(N, 2)`` current pixels [px].
    depths
        ``(N,)`` depths used in the interaction matrix [m].
    """

    Z: FloatArray
    pixels: FloatArray
    depths: FloatArray

    @property
    def n_points(self) -> int:
        """Number of points N."""
        return int(self.pixels.shape[0])

    def error(self, target: ArrayLike) -> FloatArray:
        """The pixel error.

        Parameters
        ----------
        target
            ``(N, 2)`` target pixels [px].

        Returns
        -------
        dU : ndarray
            ``(2N,)`` ``target − pixels`` [px], stacked ``u1, v1, u2, v2, ...``.
        """
        t = as_float_array(target, "target", self.pixels.shape, units="[px]")
        return (t - self.pixels).reshape(-1)


def points_in_camera(camera_pose: ArrayLike, points_world: ArrayLike) -> FloatArray:
    """Points in the optical frame from world points and the world-from-camera pose.

    Parameters
    ----------
    camera_pose
        ``(4, 4)`` world-from-camera transform [m].
    points_world
        ``(N, 3)`` points in the world [m].

    Returns
    -------
    points : ndarray
        ``(N, 3)`` the points in the camera's optical frame [m].
    """
    T = as_float_array(camera_pose, "camera_pose", (4, 4), units="[m]")
    P = as_float_array(points_world, "points_world", (None, 3), units="[m]")
    return (P - T[:3, 3]) @ T[:3, :3]


def check_depth(depth: Depth) -> float | None:
    """The fixed depth of a ``depth`` argument.

    Parameters
    ----------
    depth
        A depth [m] > 0, or ``"true"``.

    Returns
    -------
    float or None
        The depth [m], or None for ``"true"``.

    Raises
    ------
    DepthError
        For anything else.
    """
    if isinstance(depth, str):
        if depth != "true":
            raise DepthError(f'depth: expected a depth > 0 m or "true", got {depth!r}')
        return None
    d = as_finite_float(depth, "depth", units="m")
    if d <= 0.0:
        raise DepthError(f'depth: expected a depth > 0 m or "true", got {d}')
    return d


def image_task(
    robot: Robot,
    camera: Camera,
    q: ArrayLike,
    points_world: ArrayLike,
    *,
    depth: Depth = "true",
) -> ImageTask:
    """The image task for world points seen by the robot's camera at ``q``.

    Parameters
    ----------
    robot
        The robot; its camera frame is the optical frame.
    camera
        The camera intrinsics.
    q
        ``(nq,)`` configuration [rad].
    points_world
        ``(N, 3)`` tracked points in the world [m].
    depth
        Depth used in the interaction matrix: ``"true"`` (each point's own depth) or a fixed
        number [m] (the 2016 report used 0.5 m).

    Returns
    -------
    ImageTask
        ``Z`` (2N, n) [px/rad], the points' ``pixels`` (N, 2) [px] and the ``depths`` (N,) [m] used in
        ``L``.

    Raises
    ------
    DepthError
        If a point is behind the camera, or ``depth`` is not positive.
    """
    R, t, J = robot.camera_kinematics(q)
    P = as_float_array(points_world, "points_world", (None, 3), units="[m]")
    pc = (P - t) @ R
    pixels, z = camera.project(pc)
    fixed = check_depth(depth)
    d = z if fixed is None else np.full(z.shape[0], fixed)
    Z = task_matrix((camera.fx, camera.fy, camera.cx, camera.cy), pixels, d, J)
    return ImageTask(Z=Z, pixels=pixels, depths=d)


def task_from_pixels(
    camera: Camera,
    camera_jacobian: ArrayLike,
    pixels: ArrayLike,
    depths: ArrayLike | float,
) -> ImageTask:
    """The image task from measured pixels (a detector's output) and depths.

    Parameters
    ----------
    camera
        The camera intrinsics.
    camera_jacobian
        ``(6, n)`` camera Jacobian in the optical frame (`Robot.camera_jacobian`).
    pixels
        ``(N, 2)`` measured pixels [px].
    depths
        ``(N,)`` or one depth [m], > 0 (an estimate: the report used 0.5 m).

    Returns
    -------
    ImageTask
        ``Z`` (2N, n) [px/rad], the measured ``pixels`` (N, 2) [px] and the ``depths`` (N,) [m].
    """
    J = as_float_array(camera_jacobian, "camera_jacobian", (6, None))
    uv = as_float_array(pixels, "pixels", (None, 2), units="[px]")
    camera.interaction_matrix(uv, depths)  # checks the depths, naming them
    d = np.broadcast_to(np.asarray(depths, dtype=float), (uv.shape[0],)).copy()
    Z = task_matrix((camera.fx, camera.fy, camera.cx, camera.cy), uv, d, J)
    return ImageTask(Z=Z, pixels=uv.copy(), depths=d)


def report_image_jacobian(
    robot: Robot,
    camera: Camera,
    q: ArrayLike,
    points_world: ArrayLike,
    *,
    depth: float = 0.5,
    sim_frame: str = "camera_sim",
) -> tuple[FloatArray, FloatArray]:
    """The 2016 report's ``Z = J_image · S(q) · J(q)`` and pixels, in RobWork's CameraSim frame.

    CameraSim looks along its −z axis, so a point in front has ``z < 0``; the report used
    ``u = f x / z``, ``v = f y / z`` (origin at the principal point) and its image Jacobian with a
    fixed ``z = −depth``. ``J(q)`` is the (6 × n) Jacobian of the CameraSim frame's origin in world
    axes (the report's tool Jacobian carried to the camera) and
    ``S(q) = diag(Rᵀ, Rᵀ)`` with ``R`` the world-from-CameraSim rotation.
    This function exists to check qpservo's conventions against the report's (see tests and
    ``docs/theory.md``): its ``Z`` equals `image_task`'s with the u rows negated.

    Parameters
    ----------
    robot
        The robot; it must have the frame ``sim_frame``.
    camera
        The camera intrinsics, with ``fx == fy`` (the report has one focal length).
    q
        ``(nq,)`` configuration [rad].
    points_world
        ``(N, 3)`` tracked points in the world [m].
    depth
        The fixed depth of the report's image Jacobian [m], > 0.
    sim_frame
        Name of the RobWork CameraSim frame in the model (z backward).

    Returns
    -------
    Z : ndarray
        ``(2N, n)`` the image Jacobian [px/rad] in the report's convention.
    pixels : ndarray
        ``(N, 2)`` the report's ``(u, v)`` [px], relative to the principal point.
    """
    import pinocchio as pin

    if camera.fx != camera.fy:
        raise ShapeError("camera: the report's model has one focal length (fx == fy)")
    qa = robot.check_q(q)
    model, data = robot.model, robot.data
    if not model.existFrame(sim_frame):
        raise ShapeError(f"sim_frame: no frame named {sim_frame!r} in the model")
    fid = model.getFrameId(sim_frame)
    pin.computeJointJacobians(model, data, qa)
    M = pin.updateFramePlacement(model, data, fid)
    J_world = pin.getFrameJacobian(model, data, fid, pin.LOCAL_WORLD_ALIGNED)
    R = M.rotation
    S = np.zeros((6, 6))
    S[:3, :3] = R.T
    S[3:, 3:] = R.T
    P = as_float_array(points_world, "points_world", (None, 3), units="[m]")
    pc = (P - M.translation) @ R
    d = as_finite_float(depth, "depth", units="m")
    if d <= 0.0:
        raise DepthError(f"depth: expected the report's depth > 0 m (its z = -depth in CameraSim), got {d}")
    f = camera.fx
    u = f * pc[:, 0] / pc[:, 2]
    v = f * pc[:, 1] / pc[:, 2]
    z = -d
    rows = []
    for ui, vi in zip(u, v, strict=True):
        rows.append([-f / z, 0.0, ui / z, ui * vi / f, -(f * f + ui * ui) / f, vi])
        rows.append([0.0, -f / z, vi / z, (f * f + vi * vi) / f, -ui * vi / f, -ui])
    J_image = np.array(rows)
    return J_image @ S @ J_world, np.column_stack((u, v))
