"""A robot over a Pinocchio model, with joint limits and a camera frame.

All kinematics come from Pinocchio; nothing here is hand-written. A configuration ``q`` has ``nq``
coordinates and a motion ``dq`` (a step, a velocity) ``n = nv`` components: they differ for joints
such as a free flyer (a pose: 7 coordinates, 6 motions) or a continuous joint (cos, sin: 2, 1), and
``q`` moves by `Robot.integrate`, never by ``q + dq``.
"""

from __future__ import annotations

import logging
import math
import re
from dataclasses import dataclass
from os import PathLike
from pathlib import Path

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from ._validation import FloatArray, as_finite_float, as_float_array, fixed_attribute, vector_fast
from .errors import JointLimitError, MissingFileError, ModelError, NonFiniteError, RangeError, ShapeError

__all__ = ["JointLimits", "Robot"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class JointLimits:
    """Joint limits of a robot.

    Parameters
    ----------
    q_min, q_max
        ``(nq,)`` position limits [rad] (or [m] for prismatic joints); ``±inf`` where there is none.
    v_max
        ``(n,)`` velocity limits [rad/s], each > 0 (``inf``: no limit).
    a_max
        ``(n,)`` acceleration limits [rad/s²], each > 0 (``inf`` where unknown).

    Raises
    ------
    ShapeError
        If a limit is not a vector, or holds NaN.
    RangeError
        If ``q_min > q_max``, or a velocity or acceleration limit is not > 0.
    """

    q_min: FloatArray
    q_max: FloatArray
    v_max: FloatArray
    a_max: FloatArray

    def __post_init__(self) -> None:
        for name in ("q_min", "q_max", "v_max", "a_max"):
            arr = np.array(
                as_float_array(getattr(self, name), name, (None,), units="[rad, rad/s, rad/s²]", finite=False)
            )
            if np.isnan(arr).any():
                raise NonFiniteError(f"{name}: expected numbers, got NaN in {arr.tolist()}")
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)
        if self.q_min.shape != self.q_max.shape:
            raise ShapeError(f"q_min, q_max: expected the same length, got {self.q_min.shape} and {self.q_max.shape}")
        if self.v_max.shape != self.a_max.shape:
            raise ShapeError(f"v_max, a_max: expected the same length, got {self.v_max.shape} and {self.a_max.shape}")
        if (self.q_min > self.q_max).any():
            raise RangeError(
                f"q_min, q_max: expected q_min <= q_max, got {self.q_min.tolist()} and {self.q_max.tolist()}"
            )
        if not (self.v_max > 0).all():
            raise RangeError(f"v_max: expected velocity limits > 0 rad/s (inf: none), got {self.v_max.tolist()}")
        if not (self.a_max > 0).all():
            raise RangeError(f"a_max: expected acceleration limits > 0 rad/s² (inf: none), got {self.a_max.tolist()}")

    @property
    def n(self) -> int:
        """Number of motion components (velocity limits)."""
        return int(self.v_max.shape[0])

    @property
    def nq(self) -> int:
        """Number of configuration coordinates (position limits)."""
        return int(self.q_min.shape[0])


def _huge_to_inf(a: FloatArray) -> FloatArray:
    """Pinocchio writes "no limit" as ±1.8e308 (the largest double): make it ±inf."""
    out = np.array(a, dtype=float)
    out[out >= 1e300] = math.inf
    out[out <= -1e300] = -math.inf
    return out


def _tolerance(tol: float) -> float:
    """A widening of the position limits [rad]: a finite number >= 0."""
    t = as_finite_float(tol, "tol", units="rad")
    if t < 0.0:
        raise RangeError(f"tol: expected a widening of the limits >= 0 rad, got {t}")
    return t


class Robot:
    """A robot over a Pinocchio model, with limits, a home configuration and a camera frame.

    Parameters
    ----------
    model
        A Pinocchio model.
    camera_frame
        Name of the Pinocchio frame that is the camera's optical frame (x right, y down, z forward).
    limits
        Joint limits; by default taken from the model (position and velocity) with no
        acceleration limit.
    home
        ``(nq,)`` home configuration [rad]; by default the middle of the position limits (the model's
        neutral configuration where a joint has none, and for a continuous or planar joint).
    tool_frame
        Name of the tool frame whose pose runs record; by default the camera frame.
    name
        A name for messages and records.

    Raises
    ------
    ShapeError
        If a frame does not exist or the limits do not match the model.
    JointLimitError
        If ``home`` lies outside the position limits.

    Notes
    -----
    A ``Robot`` owns one ``pinocchio.Data`` workspace and is therefore not safe to share between threads.
    Position limits apply to joints with one coordinate per motion (revolute, prismatic); a free flyer
    or a continuous joint has none. ``limits`` and ``home`` may be reassigned (checked as here);
    ``model``, ``data``, ``camera_frame`` and ``tool_frame`` are fixed. A servo reads the robot's
    limits when it is built: build a new one after changing them.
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
        if not isinstance(model, pin.Model):
            raise ShapeError(f"model: expected a pinocchio.Model, got {type(model).__name__}")
        if not isinstance(camera_frame, str) or not model.existFrame(camera_frame):
            names = [f.name for f in model.frames]
            raise ShapeError(f"camera_frame: no frame named {camera_frame!r} in the model; frames are {names}")
        self._model = model
        self._data = model.createData()
        self.name = name or model.name
        self._camera_frame = camera_frame
        self._fid = model.getFrameId(camera_frame)
        tool = camera_frame if tool_frame is None else tool_frame
        if not isinstance(tool, str) or not tool or not model.existFrame(tool):
            raise ShapeError(f"tool_frame: no frame named {tool!r} in the model")
        self._tool_frame = tool
        self._tool_fid = model.getFrameId(tool)
        n = model.nv
        self._n = int(n)
        self._nq = int(model.nq)
        # Velocity index -> configuration index of joints with one coordinate per motion; -1 elsewhere.
        index = np.full(n, -1, dtype=np.int64)
        for joint in model.joints[1:]:
            if joint.nq == joint.nv:
                for k in range(joint.nv):
                    index[joint.idx_v + k] = joint.idx_q + k
        self._q_of_v = index
        self._simple = model.nq == n and bool((index == np.arange(n)).all())
        if limits is None:
            limits = JointLimits(
                q_min=_huge_to_inf(model.lowerPositionLimit),
                q_max=_huge_to_inf(model.upperPositionLimit),
                v_max=_huge_to_inf(model.velocityLimit),
                a_max=np.full(n, np.inf),
            )
        self._limits: JointLimits
        self._v_lo: FloatArray  # position limits in motion coordinates [rad] (±inf where none)
        self._v_hi: FloatArray
        self._set_limits(limits)
        if home is None:
            neutral = np.array(pin.neutral(model), dtype=float)
            finite = np.isfinite(limits.q_min) & np.isfinite(limits.q_max)
            for joint in model.joints[1:]:
                if joint.nq != joint.nv:  # a continuous or planar joint's (cos, sin): its neutral, not a midpoint
                    finite[joint.idx_q : joint.idx_q + joint.nq] = False
            home_arr = np.where(finite, 0.5 * (limits.q_min + limits.q_max), neutral)
        else:
            home_arr = as_float_array(home, "home", (model.nq,), units="[rad]")
        home_arr = np.array(home_arr, dtype=float)
        home_arr.flags.writeable = False
        self._home: FloatArray = home_arr
        self.joint_names: tuple[str, ...] = tuple(model.names[1:])
        # A name per configuration coordinate, for messages: the joint's, with the coordinate's index
        # when the joint has several (a free flyer's x, y, z, qx, ...).
        coordinate_names = [f"q[{i}]" for i in range(model.nq)]
        for joint, jname in zip(model.joints[1:], self.joint_names, strict=True):
            for k in range(joint.nq):
                coordinate_names[joint.idx_q + k] = jname if joint.nq == 1 else f"{jname}[{k}]"
        self._coordinate_names = tuple(coordinate_names)
        self.check_within_limits(home_arr, name="home")

    # -- what the robot is built on: fixed -------------------------------------------------------
    @property
    def model(self) -> pin.Model:
        """The Pinocchio model; fixed (the frames' ids and the motion layout are read from it)."""
        return self._model

    @model.setter
    def model(self, value: pin.Model) -> None:
        raise fixed_attribute("model", self, "robot")

    @property
    def data(self) -> pin.Data:
        """The robot's one Pinocchio workspace (``model.createData()``); fixed."""
        return self._data

    @data.setter
    def data(self, value: pin.Data) -> None:
        raise fixed_attribute("data", self, "robot", "the robot's own Pinocchio workspace")

    @property
    def camera_frame(self) -> str:
        """The camera's optical frame; fixed (its frame id is read when the robot is built)."""
        return self._camera_frame

    @camera_frame.setter
    def camera_frame(self, value: str) -> None:
        raise fixed_attribute("camera_frame", self, "robot", "its frame id is read then")

    @property
    def tool_frame(self) -> str:
        """The tool frame whose pose runs record; fixed."""
        return self._tool_frame

    @tool_frame.setter
    def tool_frame(self, value: str) -> None:
        raise fixed_attribute("tool_frame", self, "robot", "its frame id is read then")

    # -- limits and home: may change, checked on assignment ----------------------------------------
    @property
    def limits(self) -> JointLimits:
        """The joint limits; assigning new ones checks them against the model and the home
        configuration, and updates the position margins every step is bounded by."""
        return self._limits

    @limits.setter
    def limits(self, limits: JointLimits) -> None:
        previous = self._limits, self._v_lo, self._v_hi
        self._set_limits(limits)
        try:
            self.check_within_limits(self._home, name="home")
        except JointLimitError:
            self._limits, self._v_lo, self._v_hi = previous
            raise

    def _set_limits(self, limits: JointLimits) -> None:
        """Check ``limits`` against the model, and keep them with the position limits in motion
        coordinates (what a step is bounded by: ±inf where a joint has none)."""
        if not isinstance(limits, JointLimits):
            raise ShapeError(f"limits: expected a qpservo.JointLimits, got {type(limits).__name__}")
        n, index = self._n, self._q_of_v
        if limits.n != n or limits.nq != self._nq:
            raise ShapeError(
                f"limits: expected position limits for {self._nq} coordinates and velocity limits for {n} motions, "
                f"got {limits.nq} and {limits.n}"
            )
        lo = np.full(n, -math.inf)
        hi = np.full(n, math.inf)
        has = index >= 0
        lo[has] = limits.q_min[index[has]]
        hi[has] = limits.q_max[index[has]]
        lo.flags.writeable = False
        hi.flags.writeable = False
        self._limits, self._v_lo, self._v_hi = limits, lo, hi

    @property
    def home(self) -> FloatArray:
        """``(nq,)`` home configuration [rad] (read-only array); assigning one checks it lies within
        the position limits."""
        return self._home

    @home.setter
    def home(self, value: ArrayLike) -> None:
        home = np.array(as_float_array(value, "home", (self._nq,), units="[rad]"), dtype=float)
        self.check_within_limits(home, name="home")
        home.flags.writeable = False
        self._home = home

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
            Name of the link (or fixed-joint frame) that is the camera's optical frame (x right,
            y down, z forward: not ROS's x-forward ``camera_link``; see the how-to).
        home
            ``(nq,)`` home configuration [rad].
        velocity_limits
            ``(n,)`` [rad/s], replacing the URDF's ``velocity`` attributes (needed when it has none).
        acceleration_limits
            ``(n,)`` [rad/s²]; URDF has no field for them (default: none).
        position_limits
            ``((nq,), (nq,))`` lower and upper limits [rad], replacing the URDF's.
        tool_frame
            Name of the tool frame (default: the camera frame).
        name
            A name for messages; by default the URDF's robot name.

        Returns
        -------
        Robot
            The arm, with its own Pinocchio model and data.

        Raises
        ------
        MissingFileError
            If there is no file at ``path``.
        ModelError
            If Pinocchio cannot read the URDF, or a joint has no velocity limit and
            ``velocity_limits`` is not given.
        ShapeError
            If ``camera_frame`` or ``tool_frame`` is not a frame of the model.
        """
        if not isinstance(path, (str, PathLike)):
            raise ShapeError(f"path: expected the path of a URDF file, got {path!r}")
        p = Path(path)
        if not p.is_file():
            raise MissingFileError(f"path: no URDF file at {p}")
        text = p.read_text(encoding="utf-8", errors="replace")
        missing_velocity = _limits_without_velocity(text)
        if missing_velocity and velocity_limits is None:
            raise ModelError(
                f"path: joints {missing_velocity} of {p.name} have no velocity limit (<limit velocity=...>); "
                "pass velocity_limits= [rad/s], one per joint"
            )
        if missing_velocity:
            text = _with_placeholder_velocity(text)
        try:
            model = pin.buildModelFromXML(text)
        except (RuntimeError, ValueError) as exc:
            raise ModelError(f"path: Pinocchio could not read {p}: {exc}") from exc
        n = model.nv
        q_min = _huge_to_inf(model.lowerPositionLimit)
        q_max = _huge_to_inf(model.upperPositionLimit)
        if position_limits is not None:
            if not isinstance(position_limits, (tuple, list)) or len(position_limits) != 2:
                raise ShapeError(
                    f"position_limits: expected a pair (q_min, q_max) of (nq,) arrays [rad], got {position_limits!r}"
                )
            q_min = as_float_array(position_limits[0], "position_limits[0]", (model.nq,), units="[rad]", finite=False)
            q_max = as_float_array(position_limits[1], "position_limits[1]", (model.nq,), units="[rad]", finite=False)
        v_max = _huge_to_inf(model.velocityLimit)
        if velocity_limits is not None:
            v_max = as_float_array(velocity_limits, "velocity_limits", (n,), units="[rad/s]", finite=False)
        a_max = np.full(n, np.inf)
        if acceleration_limits is not None:
            a_max = as_float_array(acceleration_limits, "acceleration_limits", (n,), units="[rad/s²]", finite=False)
            if np.isnan(a_max).any() or not (a_max > 0).all():
                raise RangeError(
                    f"acceleration_limits: expected limits > 0 rad/s² (inf: none), got {np.asarray(a_max).tolist()}"
                )
        limits = JointLimits(q_min=q_min, q_max=q_max, v_max=v_max, a_max=a_max)
        log.debug("loaded %s from %s: %d joints, camera frame %r", model.name, p, n, camera_frame)
        return cls(model, camera_frame=camera_frame, limits=limits, home=home, tool_frame=tool_frame, name=name)

    @property
    def n(self) -> int:
        """Number of motion components (joint velocities), ``nv``."""
        return self._n

    @property
    def nq(self) -> int:
        """Number of configuration coordinates."""
        return self._nq

    @property
    def simple(self) -> bool:
        """Whether configurations and motions have the same coordinates (revolute and prismatic joints
        only, ``nq == n``): then ``integrate(q, dq) == q + dq`` and position limits apply to every joint."""
        return self._simple

    @property
    def q_min(self) -> FloatArray:
        """``(nq,)`` lower position limits [rad]."""
        return self._limits.q_min

    @property
    def q_max(self) -> FloatArray:
        """``(nq,)`` upper position limits [rad]."""
        return self._limits.q_max

    @property
    def v_max(self) -> FloatArray:
        """``(n,)`` velocity limits [rad/s]."""
        return self._limits.v_max

    @property
    def a_max(self) -> FloatArray:
        """``(n,)`` acceleration limits [rad/s²]."""
        return self._limits.a_max

    def check_q(self, q: ArrayLike, *, name: str = "q") -> FloatArray:
        """A configuration, checked.

        Parameters
        ----------
        q
            ``(nq,)`` configuration [rad].
        name
            The argument's name for messages.

        Returns
        -------
        q : ndarray
            ``(nq,)`` the configuration as a float64 array [rad] (``q`` itself if it already is one).

        Raises
        ------
        ShapeError, NonFiniteError
            For a wrong shape, a complex or non-numeric value, NaN or inf.
        """
        return vector_fast(q, name, self._nq, units="[rad]")

    def position_margins(self, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Distances to the position limits, in motion coordinates (trusted ``q``).

        Parameters
        ----------
        q
            ``(nq,)`` configuration [rad].

        Returns
        -------
        below, above
            ``(n,)`` ``q − q_min`` and ``q_max − q`` [rad] per motion component (``inf`` where the
            joint has no position limit).
        """
        if self._simple:
            return q - self._v_lo, self._v_hi - q
        qv = np.zeros(self._n)
        has = self._q_of_v >= 0
        qv[has] = q[self._q_of_v[has]]
        return qv - self._v_lo, self._v_hi - qv

    def within_limits(self, q: ArrayLike, *, tol: float = 0.0) -> bool:
        """Whether a configuration lies within the position limits.

        Parameters
        ----------
        q
            ``(nq,)`` configuration [rad].
        tol
            Widening of the limits [rad], >= 0.

        Returns
        -------
        bool
            True if every coordinate is within ``[q_min − tol, q_max + tol]``.
        """
        qa = self.check_q(q)
        t = _tolerance(tol)
        return bool(((qa >= self.q_min - t) & (qa <= self.q_max + t)).all())

    def check_within_limits(self, q: ArrayLike, *, name: str = "q", tol: float = 0.0) -> FloatArray:
        """A configuration, checked to lie within the position limits.

        Parameters
        ----------
        q
            ``(nq,)`` configuration [rad].
        name
            The argument's name for messages.
        tol
            Widening of the limits [rad], >= 0.

        Returns
        -------
        q : ndarray
            ``(nq,)`` the configuration as a float64 array [rad].

        Raises
        ------
        JointLimitError
            Naming the joints outside.
        """
        qa = self.check_q(q, name=name)
        t = _tolerance(tol)
        out = np.flatnonzero((qa < self.q_min - t) | (qa > self.q_max + t))
        if out.size:
            names = self._coordinate_names
            details = ", ".join(
                f"{names[i]}={qa[i]:.6g} not in [{self.q_min[i]:.6g}, {self.q_max[i]:.6g}]" for i in out
            )
            raise JointLimitError(f"{name}: expected a configuration within the position limits [rad]; {details}")
        return qa

    def integrate(self, q: ArrayLike, dq: ArrayLike) -> FloatArray:
        """The configuration reached from ``q`` by the motion ``dq`` (Pinocchio's ``integrate``).

        For revolute and prismatic joints this is ``q + dq``; for a free flyer, the SE(3)
        exponential of the twist ``dq`` in the body frame.

        Parameters
        ----------
        q
            ``(nq,)`` configuration [rad].
        dq
            ``(n,)`` motion [rad].

        Returns
        -------
        q : ndarray
            ``(nq,)`` the configuration reached [rad].
        """
        qa = self.check_q(q)
        d = vector_fast(dq, "dq", self._n, units="[rad]")
        return pin.integrate(self._model, qa, d)

    def difference(self, q0: ArrayLike, q1: ArrayLike) -> FloatArray:
        """The motion that takes ``q0`` to ``q1`` (Pinocchio's ``difference``).

        Parameters
        ----------
        q0, q1
            ``(nq,)`` configurations [rad].

        Returns
        -------
        dq : ndarray
            ``(n,)`` the motion [rad]: ``integrate(q0, difference(q0, q1)) == q1``.

        Raises
        ------
        ShapeError, NonFiniteError
            Naming ``q0`` or ``q1`` if it is not a finite ``(nq,)`` configuration.
        """
        a, b = self.check_q(q0, name="q0"), self.check_q(q1, name="q1")
        if self._simple:
            return b - a
        return np.array(pin.difference(self._model, a, b))

    def frame_pose(self, q: ArrayLike, frame: str) -> FloatArray:
        """The pose of a named frame.

        Parameters
        ----------
        q
            ``(nq,)`` configuration [rad].
        frame
            A frame of the model.

        Returns
        -------
        T : ndarray
            ``(4, 4)`` world-from-frame homogeneous transform [m].
        """
        qa = self.check_q(q)
        if not isinstance(frame, str) or not self._model.existFrame(frame):
            raise ShapeError(f"frame: no frame named {frame!r} in the model")
        fid = self._model.getFrameId(frame)
        pin.forwardKinematics(self._model, self._data, qa)
        return np.array(pin.updateFramePlacement(self._model, self._data, fid).homogeneous)

    def tool_pose(self, q: ArrayLike) -> FloatArray:
        """The tool frame's pose.

        Parameters
        ----------
        q
            ``(nq,)`` configuration [rad].

        Returns
        -------
        T : ndarray
            ``(4, 4)`` world-from-tool homogeneous transform [m].
        """
        qa = self.check_q(q)
        pin.forwardKinematics(self._model, self._data, qa)
        return np.array(pin.updateFramePlacement(self._model, self._data, self._tool_fid).homogeneous)

    def camera_pose(self, q: ArrayLike) -> FloatArray:
        """The optical frame's pose.

        Parameters
        ----------
        q
            ``(nq,)`` configuration [rad].

        Returns
        -------
        T : ndarray
            ``(4, 4)`` world-from-camera (optical frame) homogeneous transform [m].
        """
        qa = self.check_q(q)
        pin.forwardKinematics(self._model, self._data, qa)
        return np.array(pin.updateFramePlacement(self._model, self._data, self._fid).homogeneous)

    def camera_jacobian(self, q: ArrayLike) -> FloatArray:
        """The camera Jacobian.

        Parameters
        ----------
        q
            ``(nq,)`` configuration [rad].

        Returns
        -------
        J : ndarray
            ``(6, n)`` the camera twist (v, ω) per unit motion: rows 0-2 the linear velocity of the optical
            centre [m/rad], rows 3-5 the angular velocity [rad/rad], both in the optical frame's axes
            (Pinocchio's ``LOCAL``).
        """
        return self.camera_jacobian_unchecked(self.check_q(q))

    def camera_jacobian_unchecked(self, q: FloatArray) -> FloatArray:
        """`camera_jacobian` for a ``q`` the caller has checked (a float64 ``(nq,)`` array): the hot path.

        Parameters
        ----------
        q
            ``(nq,)`` configuration [rad], finite.

        Returns
        -------
        J : ndarray
            ``(6, n)`` the camera Jacobian, as `camera_jacobian` returns it [m/rad, rad/rad].
        """
        return pin.computeFrameJacobian(self._model, self._data, q, self._fid, pin.LOCAL)

    def camera_kinematics(self, q: ArrayLike) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Camera pose and Jacobian from one kinematics pass (the hot path of a simulated step).

        Parameters
        ----------
        q
            ``(nq,)`` configuration [rad].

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
        pin.computeJointJacobians(self._model, self._data, qa)
        M = pin.updateFramePlacement(self._model, self._data, self._fid)
        J = pin.getFrameJacobian(self._model, self._data, self._fid, pin.LOCAL)
        return M.rotation, M.translation, J

    def __repr__(self) -> str:
        dims = f"n={self.n}" if self.nq == self.n else f"nq={self.nq}, n={self.n}"
        return f"Robot({self.name!r}, {dims}, camera_frame={self.camera_frame!r})"


_COMMENT = re.compile(r"<!--.*?-->", re.DOTALL)
_LIMIT_TAG = re.compile(r"<joint\b[^>]*\bname\s*=\s*\"([^\"]*)\"[^>]*>(.*?)</joint>", re.DOTALL)


def _limits_without_velocity(text: str) -> list[str]:
    """Names of the URDF's joints whose ``<limit>`` tag has no ``velocity`` attribute (comments ignored)."""
    out = []
    for name, body in _LIMIT_TAG.findall(_COMMENT.sub("", text)):
        for tag in re.findall(r"<limit\b[^>]*>", body):
            if "velocity" not in tag:
                out.append(name)
    return out


def _with_placeholder_velocity(text: str) -> str:
    """The URDF with ``velocity="1"`` added to limit tags without one (velocity_limits= replaces them)."""
    return re.sub(r"<limit\b(?![^>]*velocity)", '<limit velocity="1"', _COMMENT.sub("", text))
