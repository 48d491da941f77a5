"""A robot arm over a Pinocchio model, with joint limits and a camera frame.

All kinematics come from Pinocchio; nothing here is hand-written.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from os import PathLike
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from ._validation import FloatArray, as_float_array, vector_fast
from .errors import JointLimitError, RangeError, ShapeError

__all__ = ["JointLimits", "Robot"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class JointLimits:
    """Joint limits of an arm with ``n`` joints.

    Parameters
    ----------
    q_min, q_max
        ``(n,)`` position limits [rad] (or [m] for prismatic joints).
    v_max
        ``(n,)`` velocity limits [rad/s], each > 0.
    a_max
        ``(n,)`` acceleration limits [rad/s²], each > 0 (``inf`` where unknown).
    """

    q_min: FloatArray
    q_max: FloatArray
    v_max: FloatArray
    a_max: FloatArray

    def __post_init__(self) -> None:
        n = np.asarray(self.q_min).shape[0] if np.ndim(self.q_min) == 1 else -1
        for name in ("q_min", "q_max", "v_max", "a_max"):
            arr = np.array(as_float_array(getattr(self, name), name, (n,), units="[rad, rad/s, rad/s²]", finite=False))
            if np.isnan(arr).any():
                raise ShapeError(f"{name}: expected numbers, got NaN in {arr.tolist()}")
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)
        if (self.q_min > self.q_max).any():
            raise RangeError(
                f"q_min, q_max: expected q_min <= q_max, got {self.q_min.tolist()} and {self.q_max.tolist()}"
            )
        if (self.v_max <= 0).any() or not np.isfinite(self.v_max).all():
            raise RangeError(f"v_max: expected finite velocity limits > 0 rad/s, got {self.v_max.tolist()}")
        if (self.a_max <= 0).any():
            raise RangeError(f"a_max: expected acceleration limits > 0 rad/s², got {self.a_max.tolist()}")

    @property
    def n(self) -> int:
        """Number of joints."""
        return int(self.q_min.shape[0])


class Robot:
    """A fixed-base arm over a Pinocchio model, with limits, a home configuration and a camera frame.

    Parameters
    ----------
    model
        A Pinocchio model whose joints each have one degree of freedom (``nq == nv``).
    camera_frame
        Name of the Pinocchio frame that is the camera's optical frame (x right, y down, z forward).
    limits
        Joint limits; by default taken from the model (position and velocity) with no
        acceleration limit.
    home
        ``(n,)`` home configuration [rad]; by default the middle of the position limits.
    tool_frame
        Name of the tool frame whose pose runs record; by default the camera frame.
    name
        A name for messages and records.

    Notes
    -----
    A ``Robot`` owns one ``pinocchio.Data`` workspace and is therefore not safe to share between threads.
    """

    def __init__(
        self,
        model: pin.Model,
        *,
        camera_frame: str,
        limits: JointLimits | None = None,
        home: ArrayLike | None = None,
        tool_frame: str | None = None,
        name: str | None = None,
    ) -> None:
        if model.nq != model.nv:
            raise ShapeError(
                f"model: expected one coordinate per degree of freedom (nq == nv), got nq={model.nq}, nv={model.nv};"
                " continuous or free joints are not supported"
            )
        if not model.existFrame(camera_frame):
            names = [f.name for f in model.frames]
            raise ShapeError(f"camera_frame: no frame named {camera_frame!r} in the model; frames are {names}")
        self.model = model
        self.data = model.createData()
        self.name = name or model.name
        self.camera_frame = camera_frame
        self._fid = model.getFrameId(camera_frame)
        self.tool_frame = tool_frame or camera_frame
        if not model.existFrame(self.tool_frame):
            raise ShapeError(f"tool_frame: no frame named {self.tool_frame!r} in the model")
        self._tool_fid = model.getFrameId(self.tool_frame)
        n = model.nv
        if limits is None:
            limits = JointLimits(
                q_min=np.array(model.lowerPositionLimit, dtype=float),
                q_max=np.array(model.upperPositionLimit, dtype=float),
                v_max=np.array(model.velocityLimit, dtype=float),
                a_max=np.full(n, np.inf),
            )
        if limits.n != n:
            raise ShapeError(f"limits: expected limits for {n} joints, got {limits.n}")
        self.limits = limits
        if home is None:
            home_arr = 0.5 * (limits.q_min + limits.q_max)
        else:
            home_arr = as_float_array(home, "home", (n,), units="[rad]")
        home_arr = home_arr.copy()
        home_arr.flags.writeable = False
        self.home = home_arr
        self.joint_names: tuple[str, ...] = tuple(model.names[1:])
        self.check_within_limits(home_arr, name="home")

    @classmethod
    def from_urdf(
        cls,
        path: str | PathLike[str],
        *,
        camera_frame: str,
        home: ArrayLike | None = None,
        velocity_limits: ArrayLike | None = None,
        acceleration_limits: ArrayLike | None = None,
        position_limits: tuple[ArrayLike, ArrayLike] | None = None,
        tool_frame: str | None = None,
        name: str | None = None,
    ) -> Robot:
        """Load an arm from a URDF file.

        Parameters
        ----------
        path
            The URDF file.
        camera_frame
            Name of the link (or fixed-joint frame) that is the camera's optical frame.
        home
            ``(n,)`` home configuration [rad].
        velocity_limits
            ``(n,)`` [rad/s], replacing the URDF's ``velocity`` attributes.
        acceleration_limits
            ``(n,)`` [rad/s²]; URDF has no field for them (default: none).
        position_limits
            ``((n,), (n,))`` lower and upper limits [rad], replacing the URDF's.
        tool_frame
            Name of the tool frame (default: the camera frame).
        name
            A name for messages; by default the URDF's robot name.
        """
        p = Path(path)
        if not p.is_file():
            raise FileNotFoundError(f"path: no URDF file at {p}")
        model = pin.buildModelFromUrdf(str(p))
        n = model.nv
        q_min = np.array(model.lowerPositionLimit, dtype=float)
        q_max = np.array(model.upperPositionLimit, dtype=float)
        if position_limits is not None:
            q_min = as_float_array(position_limits[0], "position_limits[0]", (n,), units="[rad]")
            q_max = as_float_array(position_limits[1], "position_limits[1]", (n,), units="[rad]")
        v_max = np.array(model.velocityLimit, dtype=float)
        if velocity_limits is not None:
            v_max = as_float_array(velocity_limits, "velocity_limits", (n,), units="[rad/s]")
        a_max = np.full(n, np.inf)
        if acceleration_limits is not None:
            a_max = as_float_array(acceleration_limits, "acceleration_limits", (n,), units="[rad/s²]")
        limits = JointLimits(q_min=q_min, q_max=q_max, v_max=v_max, a_max=a_max)
        log.debug("loaded %s from %s: %d joints, camera frame %r", model.name, p, n, camera_frame)
        return cls(model, camera_frame=camera_frame, limits=limits, home=home, tool_frame=tool_frame, name=name)

    @property
    def n(self) -> int:
        """Number of joints."""
        return int(self.model.nv)

    @property
    def q_min(self) -> FloatArray:
        """``(n,)`` lower position limits [rad]."""
        return self.limits.q_min

    @property
    def q_max(self) -> FloatArray:
        """``(n,)`` upper position limits [rad]."""
        return self.limits.q_max

    @property
    def v_max(self) -> FloatArray:
        """``(n,)`` velocity limits [rad/s]."""
        return self.limits.v_max

    @property
    def a_max(self) -> FloatArray:
        """``(n,)`` acceleration limits [rad/s²]."""
        return self.limits.a_max

    def check_q(self, q: ArrayLike, *, name: str = "q") -> FloatArray:
        """Return ``q`` as a finite ``(n,)`` float array, or raise ``ShapeError``/``NonFiniteError``."""
        return vector_fast(q, name, self.model.nv, units="[rad]")

    def within_limits(self, q: ArrayLike, *, tol: float = 0.0) -> bool:
        """Whether ``q`` lies within the position limits, widened by ``tol`` [rad]."""
        qa = self.check_q(q)
        return bool(((qa >= self.q_min - tol) & (qa <= self.q_max + tol)).all())

    def check_within_limits(self, q: ArrayLike, *, name: str = "q", tol: float = 0.0) -> FloatArray:
        """Return ``q`` checked, or raise `JointLimitError` naming the joints outside."""
        qa = self.check_q(q, name=name)
        out = np.flatnonzero((qa < self.q_min - tol) | (qa > self.q_max + tol))
        if out.size:
            details = ", ".join(
                f"{self.joint_names[i]}={qa[i]:.6g} not in [{self.q_min[i]:.6g}, {self.q_max[i]:.6g}]" for i in out
            )
            raise JointLimitError(f"{name}: expected a configuration within the position limits [rad]; {details}")
        return qa

    def frame_pose(self, q: ArrayLike, frame: str) -> FloatArray:
        """``(4, 4)`` world-from-frame transform of any named frame at ``q`` [m]."""
        qa = self.check_q(q)
        if not self.model.existFrame(frame):
            raise ShapeError(f"frame: no frame named {frame!r} in the model")
        fid = self.model.getFrameId(frame)
        pin.forwardKinematics(self.model, self.data, qa)
        return np.array(pin.updateFramePlacement(self.model, self.data, fid).homogeneous)

    def tool_pose(self, q: ArrayLike) -> FloatArray:
        """``(4, 4)`` world-from-tool transform at ``q`` [m]."""
        qa = self.check_q(q)
        pin.forwardKinematics(self.model, self.data, qa)
        return np.array(pin.updateFramePlacement(self.model, self.data, self._tool_fid).homogeneous)

    def camera_pose(self, q: ArrayLike) -> FloatArray:
        """``(4, 4)`` world-from-camera transform of the optical frame at ``q`` [m]."""
        qa = self.check_q(q)
        pin.forwardKinematics(self.model, self.data, qa)
        return np.array(pin.updateFramePlacement(self.model, self.data, self._fid).homogeneous)

    def camera_jacobian(self, q: ArrayLike) -> FloatArray:
        """``(6, n)`` Jacobian of the camera twist (v, ω) expressed in the camera frame.

        Rows 0-2 are the linear velocity of the optical centre [m/rad], rows 3-5 the
        angular velocity [rad/rad], both in the optical frame's axes (Pinocchio's ``LOCAL``).
        """
        qa = self.check_q(q)
        return np.array(pin.computeFrameJacobian(self.model, self.data, qa, self._fid, pin.LOCAL))

    def camera_kinematics(self, q: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Camera pose and Jacobian from one kinematics pass (the hot path of a control step).

        Returns
        -------
        rotation
            ``(3, 3)`` world-from-camera rotation.
        translation
            ``(3,)`` camera origin in the world [m].
        jacobian
            ``(6, n)`` camera Jacobian in the camera frame, as `camera_jacobian`.
        """
        qa = self.check_q(q)
        pin.computeJointJacobians(self.model, self.data, qa)
        M = pin.updateFramePlacement(self.model, self.data, self._fid)
        J = pin.getFrameJacobian(self.model, self.data, self._fid, pin.LOCAL)
        return M.rotation, M.translation, J

    def __repr__(self) -> str:
        return f"Robot({self.name!r}, n={self.n}, camera_frame={self.camera_frame!r})"
