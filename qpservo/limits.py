"""Limits computed every control period: each turns the period's `StepContext` into a box on the
joint step ``dq`` and/or inequality rows ``G dq <= h``.

A limit knows its formula and nothing else; `qpservo.ImageServo` composes them. Boxes are
intersected in priority order (`bounds_from_limits`): when they cannot all hold (a joint outside its
limits, or moving too fast to stop in time), a lower-priority box is relaxed to the value of the
higher-priority ones nearest to it, and the step says so (status ``relaxed``). The priorities:
acceleration (physics) 30, position 20, joint dampers 15, velocity 10.

Built-in limits
---------------
`VelocityLimit`
    ``|dq_i| <= v_max,i (dt − tau)``.
`PositionLimit`
    ``q_min <= q + dq <= q_max``; with ``braking=True`` also the discrete-time viability bound:
    every joint can still stop before its limit at its acceleration limit (docs/theory.md).
`AccelerationLimit`
    ``|v − v_prev| <= a_max dt`` for the commanded velocity ``v = dq / (dt − tau)``.
`JointDamper`
    A velocity damper in the style of NEO (Haviland and Corke, RA-L 2021): inside an influence
    distance of a limit the velocity toward it shrinks linearly to zero at a safety distance.
`FieldOfView`
    Rows keeping each tracked point's predicted pixel ``s + Z dq`` inside the image, less a margin:
    soft by default (a slack keeps the problem feasible).

Write your own by subclassing `Limit` and implementing ``compute(context) -> Constraint``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from ._validation import FixedSettings, FloatArray, as_finite_float, as_float_array, flag, positive_float
from .bounds import Bounds, intersect, motion_time
from .errors import BoundsError, NonFiniteError, RangeError, ShapeError
from .solvers.problem import DEFAULT_SOFT_WEIGHT, LinearInequality

__all__ = [
    "ACCELERATION_PRIORITY",
    "DAMPER_PRIORITY",
    "POSITION_PRIORITY",
    "VELOCITY_PRIORITY",
    "AccelerationLimit",
    "Constraint",
    "FieldOfView",
    "JointDamper",
    "Limit",
    "PositionLimit",
    "StepContext",
    "VelocityLimit",
    "bounds_from_limits",
    "braking_velocity",
    "check_braking",
    "make_context",
]

ACCELERATION_PRIORITY = 30
"""Priority of `AccelerationLimit`: it is physics, so it wins every conflict."""
POSITION_PRIORITY = 20
"""Priority of `PositionLimit`."""
DAMPER_PRIORITY = 15
"""Priority of `JointDamper`."""
VELOCITY_PRIORITY = 10
"""Priority of `VelocityLimit`."""


@dataclass(frozen=True)
class StepContext:
    """Everything a limit or term may use in one control period (one per period, never changed).

    Attributes
    ----------
    q
        ``(nq,)`` configuration at the start of the period [rad].
    v_prev
        ``(n,)`` joint velocity commanded in the previous period [rad/s] (zeros at the start of a run).
    dt
        Control period [s].
    tau
        Compute time [s]; the step moves for ``span = dt − tau``.
    pixels
        ``(N, 2)`` measured pixels [px] of the points servoed on, or None (no measurement: braking).
    depths
        ``(N,)`` depths used in the interaction matrix [m], or None.
    Z
        ``(2N, n)`` image Jacobian [px/rad], or None.
    robot
        The robot (`qpservo.Robot`: limits, kinematics).
    camera
        The camera (`qpservo.Camera`), or None.
    target
        ``(N, 2)`` target pixels [px], or None.
    feedforward
        ``(N, 2)`` predicted pixel motion of the target over the period [px], or None.
    jacobian
        ``(6, n)`` camera Jacobian at ``q`` the period's ``Z`` was formed with [m/rad, rad/rad]
        (the robot model's, or the one given to `qpservo.ImageServo.step`), or None.
    """

    q: FloatArray
    v_prev: FloatArray
    dt: float
    tau: float
    pixels: FloatArray | None
    depths: FloatArray | None
    Z: FloatArray | None
    robot: Any
    camera: Any
    target: FloatArray | None
    feedforward: FloatArray | None = None
    jacobian: FloatArray | None = None

    @property
    def span(self) -> float:
        """Time left for motion, ``dt − tau`` [s]."""
        return self.dt - self.tau

    @classmethod
    def trusted(
        cls,
        q: FloatArray,
        v_prev: FloatArray,
        dt: float,
        tau: float,
        pixels: FloatArray | None,
        depths: FloatArray | None,
        Z: FloatArray | None,
        robot: Any,
        camera: Any,
        target: FloatArray | None,
        feedforward: FloatArray | None,
        jacobian: FloatArray | None = None,
    ) -> StepContext:
        """A context from values the caller guarantees, built without the dataclass machinery.

        The servo builds one every period: this costs a tenth of the generated ``__init__`` of a frozen
        dataclass. The result is an ordinary, frozen `StepContext`. Nothing is checked or copied: the
        arrays must be float64 of the shapes below, and must not change afterwards.

        Parameters
        ----------
        q
            ``(nq,)`` configuration at the start of the period [rad].
        v_prev
            ``(n,)`` joint velocity commanded in the previous period [rad/s].
        dt
            Control period [s].
        tau
            Compute time [s], ``0 <= tau < dt``.
        pixels
            ``(N, 2)`` measured pixels [px], or None.
        depths
            ``(N,)`` depths [m], or None.
        Z
            ``(2N, n)`` image Jacobian [px/rad], or None.
        robot
            The robot (`qpservo.Robot`).
        camera
            The camera (`qpservo.Camera`), or None.
        target
            ``(N, 2)`` target pixels [px], or None.
        feedforward
            ``(N, 2)`` predicted pixel motion of the target over the period [px], or None.
        jacobian
            ``(6, n)`` camera Jacobian at ``q`` [m/rad, rad/rad], or None.

        Returns
        -------
        context : StepContext
            The frozen context holding exactly these values.
        """
        ctx = _new(cls)
        _set(
            ctx,
            "__dict__",
            {
                "q": q,
                "v_prev": v_prev,
                "dt": dt,
                "tau": tau,
                "pixels": pixels,
                "depths": depths,
                "Z": Z,
                "robot": robot,
                "camera": camera,
                "target": target,
                "feedforward": feedforward,
                "jacobian": jacobian,
            },
        )
        return ctx


_new = object.__new__
_set = object.__setattr__


def make_context(
    robot: Any,
    q: ArrayLike,
    *,
    dt: float,
    tau: float = 0.0,
    v_prev: ArrayLike | None = None,
    camera: Any = None,
    pixels: ArrayLike | None = None,
    depths: ArrayLike | None = None,
    Z: ArrayLike | None = None,
    target: ArrayLike | None = None,
    feedforward: ArrayLike | None = None,
    jacobian: ArrayLike | None = None,
) -> StepContext:
    """A checked `StepContext`, for calling limits and terms outside a servo (tests, your own loop).

    Parameters
    ----------
    robot
        The robot.
    q
        ``(nq,)`` configuration [rad].
    dt, tau
        Control period and compute time [s], ``0 <= tau < dt``.
    v_prev
        ``(n,)`` previous joint velocity [rad/s]; default zeros.
    camera
        The camera (`qpservo.Camera`), or None.
    pixels
        ``(N, 2)`` measured pixels [px], or None.
    depths
        ``(N,)`` depths [m], or None.
    Z
        ``(2N, n)`` image Jacobian [px/rad], or None.
    target
        ``(N, 2)`` target pixels [px], or None.
    feedforward
        ``(N, 2)`` predicted pixel motion of the target over the period [px], or None.
    jacobian
        ``(6, n)`` camera Jacobian at ``q`` [m/rad, rad/rad], or None (a term that needs one then
        takes the robot model's).

    Returns
    -------
    StepContext

    Raises
    ------
    ShapeError, NonFiniteError, TimingError
        Naming the argument.
    """
    if not callable(getattr(robot, "check_q", None)):
        raise ShapeError(f"robot: expected a qpservo.Robot, got {type(robot).__name__}")
    motion_time(dt, tau)
    qa = robot.check_q(q).copy()
    n = robot.n
    vp = np.zeros(n) if v_prev is None else as_float_array(v_prev, "v_prev", (n,), units="[rad/s]").copy()
    uv = None if pixels is None else as_float_array(pixels, "pixels", (None, 2), units="[px]").copy()
    npts = None if uv is None else uv.shape[0]
    z = None if depths is None else as_float_array(depths, "depths", (npts,), units="[m]").copy()
    Za = None if Z is None else as_float_array(Z, "Z", (None if npts is None else 2 * npts, n), units="[px/rad]").copy()
    tg = None if target is None else as_float_array(target, "target", (npts, 2), units="[px]").copy()
    ff = None if feedforward is None else as_float_array(feedforward, "feedforward", (npts, 2), units="[px]").copy()
    Ja = None if jacobian is None else as_float_array(jacobian, "jacobian", (6, n), units="[m/rad, rad/rad]").copy()
    return StepContext(qa, vp, float(dt), float(tau), uv, z, Za, robot, camera, tg, ff, Ja)


class Constraint(NamedTuple):
    """What a limit asks of one step.

    Attributes
    ----------
    lb, ub
        ``(n,)`` box on ``dq`` [rad] (``±inf`` for no bound on a side), or None for no box.
    rows
        Inequality rows on ``dq``, or None.
    """

    lb: FloatArray | None = None
    ub: FloatArray | None = None
    rows: LinearInequality | None = None


def _constraint(fields: tuple[FloatArray | None, FloatArray | None, LinearInequality | None]) -> Constraint:
    """A `Constraint` from its three fields, without the named tuple's Python-level ``__new__``."""
    return tuple.__new__(Constraint, fields)


class Limit(FixedSettings):
    """Base of the limits: ``compute(context) -> Constraint`` each period.

    Subclasses set ``name`` and ``priority`` (the higher wins a conflict between boxes) and implement
    `compute`; `check` validates a limit against the robot and camera once, when a servo is built.
    Set ``needs_image = True`` if the limit uses the image (``context.Z``, ``context.pixels``): it is
    then skipped on periods without a measurement (braking steps).

    A user's limit's output is checked every period (shapes, finite values); the built-in limits
    are trusted (``trusted = True``): set it only if your limit guarantees both. A built-in limit's
    settings (its constructor's arguments) are fixed once built: they are checked there, and a servo
    checks them together (`check_braking`).
    """

    name: str = "limit"
    priority: int = 0
    needs_image: bool = False
    trusted: bool = False

    def check(self, robot: Any, camera: Any) -> None:
        """Raise a typed error if this limit cannot be used with ``robot`` and ``camera``.

        Parameters
        ----------
        robot
            The servo's robot.
        camera
            The servo's camera.
        """

    def compute(self, context: StepContext) -> Constraint:
        """The box and/or rows for this period.

        Parameters
        ----------
        context
            The period's context.

        Returns
        -------
        Constraint
        """
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"{type(self).__name__}()"


class VelocityLimit(Limit):
    """``|dq_i| <= v_max,i (dt − tau)``: the robot's velocity limits over the time left for motion.

    Parameters
    ----------
    scale
        Fraction of the robot's velocity limits to allow, in (0, 1].
    """

    name = "velocity"
    priority = VELOCITY_PRIORITY
    trusted = True

    _settings = ("scale",)

    def __init__(self, *, scale: float = 1.0) -> None:
        s = positive_float(scale, "scale", what="a fraction of the velocity limits")
        if s > 1.0:
            raise RangeError(f"scale: expected a fraction of the velocity limits in (0, 1], got {s}")
        self.scale = s
        # (span, robot.limits, box, scale): the box of the last period's timing, robot and scale
        # (read-only arrays).
        self._box: tuple[float, Any, Constraint, float] | None = None

    def compute(self, context: StepContext) -> Constraint:
        """The velocity box ``±scale · v_max (dt − tau)``.

        Parameters
        ----------
        context
            The period's context (uses ``robot.limits.v_max``, ``dt`` and ``tau``).

        Returns
        -------
        constraint : Constraint
            ``lb, ub``: ``(n,)`` box on ``dq`` [rad], symmetric about 0; no rows.
        """
        span = context.dt - context.tau
        limits = context.robot.limits
        cached = self._box
        if cached is None or cached[0] != span or cached[1] is not limits or cached[3] != self.scale:
            vel = limits.v_max * (self.scale * span)
            neg = -vel
            vel.flags.writeable = False
            neg.flags.writeable = False
            cached = self._box = (span, limits, _constraint((neg, vel, None)), self.scale)
        return cached[2]

    def __repr__(self) -> str:
        return f"VelocityLimit(scale={self.scale!r})"


def braking_velocity(distance: float, accel: float, dt: float, span: float) -> float:
    """The largest velocity [rad/s] from which a joint ``distance`` [rad] short of its limit can still stop.

    The discrete-time viability bound of `PositionLimit` (``braking=True``). Over this period the
    joint moves ``v · span``; afterwards its velocity can fall by at most ``A = accel · dt`` a period,
    each later period lasting at most ``dt`` (τ >= 0). Stopping from ``v`` then takes the distance
    ``g(v) = v·span + dt·Σ_{j>=1} max(v − jA, 0)``, which is continuous, increasing and piecewise
    linear; the bound is the largest ``v`` with ``g(v) <= distance``.

    Parameters
    ----------
    distance
        Distance to the limit [rad] (<= 0: the joint is at or past it; the bound is 0).
    accel
        Acceleration limit [rad/s²], > 0 and finite.
    dt
        Control period [s].
    span
        Time left for motion this period, ``dt − tau`` [s].

    Returns
    -------
    float
        The velocity bound [rad/s], >= 0.
    """
    if distance <= 0.0:
        return 0.0
    A = accel * dt
    # Breakpoints v = mA: g(mA) = m A span + dt A m(m − 1)/2. The largest m with g(mA) <= distance:
    half = 0.5 * dt * A
    beta = A * span - half
    return _braking_bound(distance, accel, dt, span, A, half, beta)


#: Beyond this many periods of braking the discrete sum is replaced by its integral (a safe bound).
_BRAKING_PERIODS = 1e6


def _braking_bound(d: float, a: float, dt: float, span: float, A: float, half: float, beta: float) -> float:
    """`braking_velocity` for ``d > 0`` given ``A = a dt``, ``half = dt A / 2`` and ``beta = A span −
    half``: the largest ``v`` with ``g(v) <= d``, or a lower bound of it (always safe).

    The estimate of the breakpoint ``m`` is corrected by at most a few steps: rounding moves it by one
    at most. Where the stop would take more than `_BRAKING_PERIODS` periods (an absurd speed, a joint
    far outside its limits) the bound solves ``v span + v²/(2a) = d`` instead: the integral is above
    the discrete sum, so that ``v`` can stop in time too, and it costs no loop."""
    if half <= 0.0:  # no deceleration to count on (a dt or a_max so small it underflows): stand still
        return 0.0
    x = (math.sqrt(beta * beta + 4.0 * half * d) - beta) / (2.0 * half)
    if not x < _BRAKING_PERIODS:  # also NaN or inf
        # v = a (√(span² + 2d/a) − span), written without the cancellation that form suffers when
        # 2d/a is small beside span² (it put v 2e-6 above the bound, d = 1e141, a = 1e143, dt = 6e5).
        v = 2.0 * d / (math.sqrt(span * span + 2.0 * d / a) + span)
        return v if math.isfinite(v) else 0.0
    m = max(math.floor(x), 0)
    for _ in range(4):
        if m > 0 and m * A * span + half * m * (m - 1) > d:
            m -= 1
        else:
            break
    else:
        m = 0  # not settled: the first segment's bound, min(d / span, A), is safe whatever m is
    for _ in range(4):
        if (m + 1) * A * span + half * (m + 1) * m <= d:
            m += 1
        else:
            break  # (stopping early only lowers the bound: a segment below its breakpoint is safe)
    # On [mA, (m + 1)A]: g(v) = v (span + m dt) − dt A m (m + 1)/2.
    v = (d + half * m * (m + 1)) / (span + m * dt)
    return min(v, (m + 1) * A)


def _deceleration(value: float) -> float:
    """A fraction of the acceleration limits that braking counts on, in (0, 1]."""
    r = positive_float(value, "deceleration", what="a fraction of the acceleration limits")
    if r > 1.0:
        raise RangeError(f"deceleration: expected a fraction of the acceleration limits in (0, 1], got {r}")
    return r


def check_braking(limits: Sequence[Limit]) -> None:
    """Raise if a braking limit counts on a harder deceleration than the acceleration limit allows.

    `PositionLimit` and `FieldOfView` with ``braking=True`` leave room to stop at ``deceleration ×
    a_max``; an `AccelerationLimit` lets the velocity change by ``scale × a_max`` a second. With
    ``deceleration > scale`` the room they leave is too short: the arm could not stop in it.

    Parameters
    ----------
    limits
        A servo's limits.

    Raises
    ------
    RangeError
        Naming both limits, if some braking limit's ``deceleration`` exceeds the ``scale`` of an
        `AccelerationLimit` among ``limits``.
    """
    scales = [lim.scale for lim in limits if isinstance(lim, AccelerationLimit)]
    if not scales:
        return
    allowed = min(scales)
    for lim in limits:
        if isinstance(lim, (PositionLimit, FieldOfView)) and lim.braking and lim.deceleration > allowed:
            raise RangeError(
                f"limits: {lim!r} brakes at deceleration = {lim.deceleration} × a_max, but "
                f"AccelerationLimit(scale={allowed}) allows only {allowed} × a_max: give it deceleration <= {allowed}"
            )


class PositionLimit(Limit):
    """``q_min <= q + dq <= q_max``, and with ``braking`` the viability bound.

    A joint already outside its limits may move back in (or stay), never further out: its bound on
    the outward side is 0. With ``braking=True`` (which needs finite acceleration limits) each joint's
    velocity toward a limit is also bounded by `braking_velocity`, so that it can still stop before the
    limit at its acceleration limit: the position box alone is not safe when decelerations are bounded.

    Parameters
    ----------
    braking
        Also bound each joint's velocity toward a limit so that it can still stop before it
        (`braking_velocity`); needs finite acceleration limits (``robot.a_max``).
    deceleration
        With braking, the fraction of ``robot.a_max`` the stop counts on, in (0, 1]; no more than the
        servo's `AccelerationLimit` ``scale`` (`check_braking`, run when a servo is built).
    """

    name = "position"
    priority = POSITION_PRIORITY
    trusted = True

    _settings = ("braking", "deceleration")

    def __init__(self, *, braking: bool = False, deceleration: float = 1.0) -> None:
        self.braking = flag(braking, "braking")
        self.deceleration = _deceleration(deceleration)
        # (dt, span, robot.limits, [(reach, v_max)] per joint, deceleration): a bound on the stopping
        # distance of a joint whose previous velocity is within its velocity limit (see `compute`),
        # for the last period's timing, robot and deceleration.
        self._reach: tuple[float, float, Any, list[tuple[float, float]], float] | None = None

    def check(self, robot: Any, camera: Any) -> None:
        """With braking, the robot needs finite acceleration limits.

        Parameters
        ----------
        robot
            The servo's robot (`qpservo.Robot`).
        camera
            The servo's camera (`qpservo.Camera`), or None.

        Raises
        ------
        RangeError
            If ``braking`` and some of ``robot.a_max`` is not finite.
        """
        if self.braking and not np.isfinite(robot.a_max).all():
            raise RangeError(
                "limits: PositionLimit(braking=True) needs finite acceleration limits (robot.a_max); "
                "give acceleration_limits= to Robot.from_urdf"
            )

    def compute(self, context: StepContext) -> Constraint:
        """The position box, with braking the viability bound too.

        Parameters
        ----------
        context
            The period's context (uses ``q``, the robot's limits and, with braking, ``v_prev``, ``dt``
            and ``tau``).

        Returns
        -------
        constraint : Constraint
            ``lb, ub``: ``(n,)`` box on ``dq`` [rad], ``lb <= 0 <= ub`` (0 on the outward side of a joint
            at or past its limit); no rows.
        """
        robot = context.robot
        if robot.simple:
            q = context.q
            lb = np.minimum(robot.limits.q_min - q, 0.0)
            ub = np.maximum(robot.limits.q_max - q, 0.0)
        else:
            below, above = robot.position_margins(context.q)
            lb = np.minimum(-below, 0.0)
            ub = np.maximum(above, 0.0)
        if not self.braking:
            return _constraint((lb, ub, None))
        dt = context.dt
        span = dt - context.tau
        limits = robot.limits
        vp_all = context.v_prev
        # A joint whose previous velocity is within its velocity limit goes at most v_max + a_max dt
        # this period; farther from both its limits than it can travel and then brake from there
        # (the bound below), it needs no braking bound: the common case, checked in one pass.
        reach = self._reach
        if (
            reach is None
            or reach[0] != dt
            or reach[1] != span
            or reach[2] is not limits
            or reach[4] != self.deceleration
        ):
            cap = limits.v_max + limits.a_max * dt
            # inf / inf (NaN) for a joint without an acceleration limit: it compares false below, so
            # that joint never asks for the braking bound (it stops at once).
            with np.errstate(invalid="ignore"):
                far = cap * span + cap * cap / (2.0 * self.deceleration * limits.a_max)
            reach = self._reach = (
                dt,
                span,
                limits,
                list(zip(far.tolist(), limits.v_max.tolist(), strict=True)),
                self.deceleration,
            )
        lo = lb.tolist()
        hi = ub.tolist()
        for below, above, vp, (far_enough, vmax) in zip(lo, hi, vp_all.tolist(), reach[3], strict=True):
            if above < far_enough or -below < far_enough or not abs(vp) <= vmax:  # NaN: not skipped
                break
        else:
            return _constraint((lb, ub, None))
        # braking_velocity inlined for both sides of every joint (a loop on floats: numpy's per-call
        # overhead would cost more for 2n values).
        sqrt, floor = math.sqrt, math.floor
        r = self.deceleration
        for i, (a_full, vmax, vp) in enumerate(
            zip(limits.a_max.tolist(), limits.v_max.tolist(), vp_all.tolist(), strict=True)
        ):
            a = a_full * r  # the deceleration the stop counts on
            A = a * dt
            half = 0.5 * dt * A
            beta = A * span - half
            # The fastest the joint can go this period (under the velocity or the acceleration limit),
            # and a bound on its stopping distance from there (the discrete sum is below the integral):
            # farther from the limit than that, the braking bound cannot bind.
            v_cap = max(vmax, abs(vp) + a_full * dt)
            reach = v_cap * span + v_cap * v_cap / (2.0 * a)
            for side in (1, -1):
                d = hi[i] if side > 0 else -lo[i]
                if d >= reach:
                    continue
                if d <= 0.0:
                    v = 0.0
                elif half > 0.0 and (x := (sqrt(beta * beta + 4.0 * half * d) - beta) / (2.0 * half)) < 8.0:
                    # The common case, inlined: a stop within a few periods (rounding moves m by one).
                    m = max(floor(x), 0)
                    if m > 0 and m * A * span + half * m * (m - 1) > d:
                        m -= 1
                    elif (m + 1) * A * span + half * (m + 1) * m <= d:
                        m += 1
                    if (m > 0 and m * A * span + half * m * (m - 1) > d) or (
                        (m + 1) * A * span + half * (m + 1) * m <= d
                    ):
                        v = _braking_bound(d, a, dt, span, A, half, beta)  # not settled by one step
                    else:
                        v = min((d + half * m * (m + 1)) / (span + m * dt), (m + 1) * A)
                else:  # a long stop, an underflowing deceleration, or numbers past float range
                    v = _braking_bound(d, a, dt, span, A, half, beta)
                if side > 0:
                    hi[i] = min(d, v * span)
                else:
                    lo[i] = max(-d, -v * span)
        return _constraint((np.array(lo), np.array(hi), None))

    def __repr__(self) -> str:
        if self.deceleration != 1.0:
            return f"PositionLimit(braking={self.braking!r}, deceleration={self.deceleration!r})"
        return f"PositionLimit(braking={self.braking!r})"


class AccelerationLimit(Limit):
    """``|v − v_prev| <= a_max dt``: the commanded velocity ``v = dq / (dt − tau)`` changes by at
    most the acceleration limit over one period (``v_prev = 0`` at the start of a run).

    Needs finite acceleration limits (``robot.a_max``).

    Parameters
    ----------
    scale
        Fraction of the robot's acceleration limits to allow, in (0, 1].
    """

    name = "acceleration"
    priority = ACCELERATION_PRIORITY
    trusted = True

    _settings = ("scale",)

    def __init__(self, *, scale: float = 1.0) -> None:
        s = positive_float(scale, "scale", what="a fraction of the acceleration limits")
        if s > 1.0:
            raise RangeError(f"scale: expected a fraction of the acceleration limits in (0, 1], got {s}")
        self.scale = s
        # (dt, span, robot.limits, a_max · scale · dt · span, scale): the last period's allowed change [rad].
        self._change: tuple[float, float, Any, FloatArray, float] | None = None

    def check(self, robot: Any, camera: Any) -> None:
        """The robot needs finite acceleration limits.

        Parameters
        ----------
        robot
            The servo's robot (`qpservo.Robot`).
        camera
            The servo's camera (`qpservo.Camera`), or None.

        Raises
        ------
        RangeError
            If some of ``robot.a_max`` is not finite.
        """
        if not np.isfinite(robot.a_max).all():
            raise RangeError(
                "limits: AccelerationLimit needs finite acceleration limits (robot.a_max); "
                "give acceleration_limits= to Robot.from_urdf"
            )

    def compute(self, context: StepContext) -> Constraint:
        """The acceleration box ``(v_prev ± scale · a_max dt)(dt − tau)``.

        Parameters
        ----------
        context
            The period's context (uses ``v_prev``, ``robot.a_max``, ``dt`` and ``tau``).

        Returns
        -------
        constraint : Constraint
            ``lb, ub``: ``(n,)`` box on ``dq`` [rad] centred on ``v_prev (dt − tau)``; no rows.
        """
        dt = context.dt
        span = dt - context.tau
        limits = context.robot.limits
        cached = self._change
        if cached is None or cached[0] != dt or cached[1] != span or cached[2] is not limits or cached[4] != self.scale:
            cached = self._change = (dt, span, limits, limits.a_max * (self.scale * dt * span), self.scale)
        change = cached[3]
        centre = context.v_prev * span
        return Constraint(centre - change, centre + change)

    def __repr__(self) -> str:
        return f"AccelerationLimit(scale={self.scale!r})"


class JointDamper(Limit):
    """A velocity damper on each joint limit, after NEO (Haviland and Corke, RA-L 2021).

    With ``ρ`` the distance from a joint to a limit, inside the influence distance ``ρ_i`` the joint's
    velocity toward that limit is bounded by ``ξ (ρ − ρ_s) / (ρ_i − ρ_s)``, which falls linearly to
    zero at the safety distance ``ρ_s`` (and inside it, turns into a push away). The rate
    ``ξ / (ρ_i − ρ_s)`` is capped at ``1 / (dt − tau)``, so one period never crosses ``ρ_s``: with
    bounded accelerations the approach is monotone, without chatter.

    Parameters
    ----------
    influence
        ``ρ_i`` [rad] (a number, or one per joint), > ``safety``.
    safety
        ``ρ_s`` [rad], >= 0.
    gain
        ``ξ`` [rad/s], > 0: the velocity bound at the influence distance.
    """

    name = "damper"
    priority = DAMPER_PRIORITY
    trusted = True

    _settings = ("influence", "safety", "gain")

    def __init__(
        self, *, influence: float | ArrayLike = 0.3, safety: float | ArrayLike = 0.05, gain: float = 1.0
    ) -> None:
        infl = np.asarray(
            as_float_array(influence, "influence", (None,) * np.ndim(influence), units="[rad]"), dtype=float
        )
        safe = np.asarray(as_float_array(safety, "safety", (None,) * np.ndim(safety), units="[rad]"), dtype=float)
        for name, arr in (("influence", infl), ("safety", safe)):
            if arr.ndim > 1:
                raise ShapeError(f"{name}: expected a distance [rad] or one per joint (n,), got shape {arr.shape}")
        if (safe < 0.0).any():
            raise RangeError(f"safety: expected a safety distance >= 0 rad, got {safe.tolist()}")
        try:
            too_small = bool((infl <= safe).any())
        except ValueError:
            raise ShapeError(
                f"influence, safety: expected numbers or matching (n,) arrays, got {infl.shape} and {safe.shape}"
            ) from None
        if too_small:
            raise RangeError(
                f"influence: expected an influence distance > the safety distance {safe.tolist()} rad, "
                f"got {infl.tolist()}"
            )
        self.influence = infl
        self.safety = safe
        self.gain = positive_float(gain, "gain", what="a damper gain", units="rad/s")

    def check(self, robot: Any, camera: Any) -> None:
        """Per-joint distances must have one value per joint.

        Parameters
        ----------
        robot
            The servo's robot (`qpservo.Robot`).
        camera
            The servo's camera (`qpservo.Camera`), or None.

        Raises
        ------
        ShapeError
            If ``influence`` or ``safety`` is an array whose length is not ``robot.n``.
        """
        for name, arr in (("influence", self.influence), ("safety", self.safety)):
            if arr.ndim == 1 and arr.shape[0] != robot.n:
                raise ShapeError(f"{name}: expected a number or ({robot.n},) [rad], got {arr.shape}")

    def compute(self, context: StepContext) -> Constraint:
        """The damped box: ``dq >= −k (ρ_low − ρ_s) span`` near q_min, ``dq <= k (ρ_up − ρ_s) span`` near q_max.

        ``k`` is the capped rate ``min(ξ / (ρ_i − ρ_s), 1 / span)`` [1/s], ``span = dt − tau``.

        Parameters
        ----------
        context
            The period's context (uses ``q``, the robot's position margins, ``dt`` and ``tau``).

        Returns
        -------
        constraint : Constraint
            ``lb, ub``: ``(n,)`` box on ``dq`` [rad], ``∓inf`` on a side whose limit is farther than the
            influence distance; no rows.
        """
        robot = context.robot
        span = context.dt - context.tau
        rate = np.minimum(self.gain / (self.influence - self.safety), 1.0 / span)
        low, up = robot.position_margins(context.q)
        lb = np.where(low < self.influence, -rate * (low - self.safety) * span, -np.inf)
        ub = np.where(up < self.influence, rate * (up - self.safety) * span, np.inf)
        return Constraint(np.asarray(lb, dtype=np.float64), np.asarray(ub, dtype=np.float64))

    def __repr__(self) -> str:
        return f"JointDamper(influence={self.influence.tolist()}, safety={self.safety.tolist()}, gain={self.gain!r})"


class FieldOfView(Limit):
    """Rows keeping each tracked point's predicted pixel inside the image, ``margin`` px from the border.

    The prediction is ``s + Z dq`` (plus the target's predicted motion when a feed-forward is given):
    ``4N`` rows ``[Z; −Z] dq <= [hi − s; s − lo]``, rebuilt every period, with the image spanning
    ``[−0.5, width − 0.5] × [−0.5, height − 0.5]`` px. Soft by default: a slack (largest violation,
    penalised by ``weight``) keeps the problem feasible when the points cannot all be kept in, and
    the step reports it (`Step.slack`, px).

    With ``braking=True`` (for robots with acceleration limits) the rows also leave room to stop: if
    every joint then brakes along its current direction, all reaching zero together, the joints move
    on a straight line, and the points by ``Z v T / 2`` with ``v = dq / (dt − tau)`` and the stopping
    time ``T``. The acceleration box bounds the velocity after this step, so
    ``T <= T_max = max_i (|v_prev,i| + a_max,i dt) / a_max,i`` is known before the solve and the rows
    stay linear: ``(1 + T_max / (2 (dt − tau))) Z dq <= hi − s`` (and the same toward ``lo``).

    Parameters
    ----------
    margin
        Distance from the border [px], >= 0 and less than half the image's smaller side.
    soft
        Allow a penalised slack (True) or make the rows hard.
    weight
        Weight of the squared slack relative to the squared pixel error, > 0.
    braking
        Leave room to stop before the border (needs finite acceleration limits).
    deceleration
        With braking, the fraction of ``robot.a_max`` the stop counts on, in (0, 1] (``T_max`` then
        divides by ``deceleration × a_max``); no more than the servo's `AccelerationLimit` ``scale``.
    """

    name = "field of view"
    priority = 0
    needs_image = True
    trusted = True

    _settings = ("margin", "soft", "weight", "braking", "deceleration")

    def __init__(
        self,
        *,
        margin: float = 10.0,
        soft: bool = True,
        weight: float = DEFAULT_SOFT_WEIGHT,
        braking: bool = False,
        deceleration: float = 1.0,
    ) -> None:
        m = as_finite_float(margin, "margin", units="px")
        if m < 0.0:
            raise RangeError(f"margin: expected a distance from the image border >= 0 px, got {m}")
        self.margin = m
        self.soft = flag(soft, "soft")
        self.braking = flag(braking, "braking")
        self.deceleration = _deceleration(deceleration)
        self.weight = positive_float(weight, "weight", what="a slack weight")
        # The image box as the rows' constant part, ``[hi; −lo]`` (4N,), and 1/a_max (n,), cached.
        self._box: FloatArray | None = None
        self._shape: tuple[int, int, int, float] = (0, 0, 0, 0.0)
        self._lo: FloatArray | None = None
        self._camera: Any = None  # the camera the box was last checked for
        # (dt, a_max, [(a_max,i dt, deceleration · a_max,i)], deceleration): the braking rows' constants, kept
        self._accel_step: tuple[float, FloatArray, list[tuple[float, float]], float] | None = None

    def check(self, robot: Any, camera: Any) -> None:
        """The camera needs an image size, and the margin must leave room inside it.

        Parameters
        ----------
        robot
            The servo's robot (`qpservo.Robot`).
        camera
            The servo's camera (`qpservo.Camera`), or None.

        Raises
        ------
        RangeError
            If the camera has no image size, the margin is not less than half its smaller side, or
            ``braking`` and some of ``robot.a_max`` is not finite.
        """
        width = getattr(camera, "width", None)
        height = getattr(camera, "height", None)
        if width is None or height is None:
            raise RangeError("limits: FieldOfView needs a camera with an image size (width, height) [px]")
        if self.margin >= 0.5 * min(width, height):
            raise RangeError(
                f"margin: expected a margin less than half the image's smaller side ({0.5 * min(width, height)} px), "
                f"got {self.margin}"
            )
        if self.braking and not np.isfinite(robot.a_max).all():
            raise RangeError("limits: FieldOfView(braking=True) needs finite acceleration limits (robot.a_max)")

    def image_box(self, camera: Any, n_points: int) -> tuple[FloatArray, FloatArray]:
        """Where the points' pixels may go: ``hi`` and ``lo``, ``(2N,)`` [px] as ``u1, v1, u2, ...``.

        Parameters
        ----------
        camera
            The camera (its ``width`` and ``height`` [px]).
        n_points
            Number of points N.

        Returns
        -------
        hi, lo
            ``(2N,)`` [px], read-only: ``width − 0.5 − margin`` (u) or ``height − 0.5 − margin`` (v),
            and ``−0.5 + margin``.

        Raises
        ------
        RangeError
            If ``n_points`` is not a whole number >= 1 or the camera has no image size.
        """
        if isinstance(n_points, bool) or not isinstance(n_points, (int, np.integer)) or n_points < 1:
            raise RangeError(f"n_points: expected a number of points >= 1, got {n_points!r}")
        width, height = getattr(camera, "width", None), getattr(camera, "height", None)
        if not (isinstance(width, (int, float)) and isinstance(height, (int, float))):
            raise RangeError("camera: FieldOfView needs a camera with an image size (width, height) [px]")
        self._cache(camera, int(n_points))
        assert self._box is not None and self._lo is not None
        return self._box[: 2 * n_points], self._lo

    def _cache(self, camera: Any, n_points: int) -> FloatArray:
        """``[hi; −lo]`` (4N,) [px], the rows' right-hand side with every point at 0 (cached)."""
        if (
            self._box is not None
            and self._camera is camera
            and self._shape[2] == n_points
            and self._shape[3] == self.margin
        ):
            return self._box
        key = (int(camera.width), int(camera.height), n_points, self.margin)
        self._camera = camera
        if self._box is None or self._shape != key:
            hi = np.tile([camera.width - 0.5 - self.margin, camera.height - 0.5 - self.margin], n_points)
            lo = np.full(2 * n_points, -0.5 + self.margin)
            box = np.concatenate((hi, -lo))
            box.flags.writeable = False
            lo.flags.writeable = False
            self._box, self._lo = box, lo
            self._shape = key
        return self._box

    def compute(self, context: StepContext) -> Constraint:
        """The ``4N`` rows, or nothing on a period without a measurement.

        Parameters
        ----------
        context
            The period's context (uses ``Z``, ``pixels``, ``camera``, ``feedforward`` and, with braking,
            ``v_prev``, ``robot.a_max``, ``dt`` and ``tau``).

        Returns
        -------
        constraint : Constraint
            No box; ``rows``: a `LinearInequality` ``G dq <= h`` with ``G`` ``(4N, n)`` [px/rad] and ``h``
            ``(4N,)`` [px], soft or hard as configured; an empty `Constraint` if ``Z`` or ``pixels`` is None.
        """
        Z, pixels = context.Z, context.pixels
        if Z is None or pixels is None:
            return Constraint()
        box = self._cache(context.camera, pixels.shape[0])
        s = pixels.ravel()
        if context.feedforward is not None:
            s = s + context.feedforward.ravel()
        G = np.concatenate((Z, -Z))
        if self.braking:
            a = context.robot.a_max
            dt = context.dt
            # T_max = max_i (|v_prev,i| + a_max,i dt) / a_max,i, on Python floats (the same IEEE
            # operations as numpy's, without its per-call cost); a_max dt kept for the timing and robot.
            kept = self._accel_step
            if kept is None or kept[0] != dt or kept[1] is not a or kept[3] != self.deceleration:
                stopping = (a * self.deceleration).tolist()  # the deceleration the stop counts on
                kept = self._accel_step = (
                    dt,
                    a,
                    list(zip((a * dt).tolist(), stopping, strict=True)),
                    self.deceleration,
                )
            vp = context.v_prev.tolist()
            if math.isfinite(sum(vp)):
                stop = max([(abs(v) + step) / accel for v, (step, accel) in zip(vp, kept[2], strict=True)])
            else:
                stop = math.nan  # as numpy's max: the rows become NaN, which the solvers refuse
            G *= 1.0 + stop / (2.0 * (dt - context.tau))
        h = np.concatenate((-s, s))
        h += box
        return Constraint(rows=LinearInequality(G, h, self.soft, self.weight, self.name))

    def __repr__(self) -> str:
        extra = f", deceleration={self.deceleration!r}" if self.deceleration != 1.0 else ""
        return (
            f"FieldOfView(margin={self.margin!r}, soft={self.soft!r}, weight={self.weight!r}, "
            f"braking={self.braking!r}{extra})"
        )


def _check_box(limit: Limit, c: Constraint, n: int) -> None:
    """Check a user's limit's box (shapes, no NaN, lb <= ub)."""
    name = f"limit {limit.name!r}"
    for side, arr in (("lb", c.lb), ("ub", c.ub)):
        if arr is None:
            continue
        if type(arr) is not np.ndarray or arr.dtype != np.float64 or arr.shape != (n,):
            raise ShapeError(f"{name}: expected its {side} as a float64 ({n},) array [rad], got {arr!r}")
        if np.isnan(arr).any():
            raise NonFiniteError(f"{name}: its {side} has NaN: {arr.tolist()}")
    if c.lb is not None and c.ub is not None and (c.lb > c.ub).any():
        raise BoundsError(f"{name}: expected lb <= ub, got lb = {c.lb.tolist()}, ub = {c.ub.tolist()}")


def bounds_from_limits(
    limits: Sequence[Limit], context: StepContext
) -> tuple[Bounds, list[LinearInequality], list[str]]:
    """The period's box, rows and relaxations from ``limits`` (highest priority first).

    Boxes are intersected in priority order. Where a box cannot be met together with the
    higher-priority ones, it is relaxed on that joint to the nearest value they allow.

    Parameters
    ----------
    limits
        The limits, sorted by descending ``priority``.
    context
        The period's context (``context.Z is None`` on a braking step: image limits are skipped).

    Returns
    -------
    bounds
        The intersected box, with the velocity and acceleration boxes the baselines use and
        ``previous = v_prev (dt − tau)``.
    rows
        The limits' inequality rows.
    relaxed
        What was relaxed, one text per limit and joint set (empty when everything held).
    """
    n = context.v_prev.shape[0]
    lb: FloatArray | None = None
    ub: FloatArray | None = None
    vlb = vub = alb = aub = None
    rows: list[LinearInequality] = []
    relaxed: list[str] = []
    braking = context.Z is None
    for limit in limits:
        if braking and limit.needs_image:
            continue
        c = limit.compute(context)
        if not limit.trusted:
            _check_box(limit, c, n)
        if c.rows is not None:
            rows.append(c.rows)
        lo, hi = c.lb, c.ub
        if lo is None and hi is None:
            continue
        if lo is None or hi is None:
            neg, pos = _infinite(n)
            lo = neg if lo is None else lo
            hi = pos if hi is None else hi
        name = limit.name
        if name == "velocity":
            vlb, vub = lo, hi
        elif name == "acceleration":
            alb, aub = lo, hi
        if lb is None or ub is None:
            lb, ub = lo, hi
            continue
        lb, ub, conflict = intersect(lb, ub, lo, hi)
        if conflict is not None:
            relaxed.append(f"{name} limit relaxed on joints {np.flatnonzero(conflict).tolist()}")
    neg, pos = _infinite(n)
    if lb is None or ub is None:
        lb, ub = neg, pos
    if alb is None or aub is None:
        # Without acceleration limits the acceleration-aware baseline has nothing to keep: zeros.
        alb, aub, previous = neg, pos, _zeros(n)
    else:
        previous = context.v_prev * (context.dt - context.tau)
    bounds = Bounds.trusted(lb, ub, neg if vlb is None else vlb, pos if vub is None else vub, alb, aub, previous)
    return bounds, rows, relaxed


_CONSTANTS: dict[int, tuple[FloatArray, FloatArray, FloatArray]] = {}


def _constants(n: int) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Shared read-only ``-inf``, ``+inf`` and zero vectors of length ``n``."""
    c = _CONSTANTS.get(n)
    if c is None:
        neg, pos, zero = np.full(n, -math.inf), np.full(n, math.inf), np.zeros(n)
        for a in (neg, pos, zero):
            a.flags.writeable = False
        c = _CONSTANTS[n] = (neg, pos, zero)
    return c


def _infinite(n: int) -> tuple[FloatArray, FloatArray]:
    c = _constants(n)
    return c[0], c[1]


def _zeros(n: int) -> FloatArray:
    return _constants(n)[2]
