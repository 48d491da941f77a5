"""Bounds on one control step's joint motion.

A step ``dq`` [rad] taken over one control period ``dt`` with compute time ``tau`` must keep
every joint within its velocity limit over the time left for motion, ``|dq_i| <= v_max,i (dt - tau)``,
and within its position limits, ``q_min <= q + dq <= q_max``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from ._validation import FloatArray, as_finite_float, as_float_array
from .errors import BoundsError, TimingError
from .robot import Robot

__all__ = ["Bounds", "joint_step_bounds", "motion_time"]


@dataclass(frozen=True, slots=True)
class Bounds:
    """A box ``lb <= dq <= ub`` on one joint step, and the velocity-only box it came from.

    Parameters
    ----------
    lb, ub
        ``(n,)`` arrays [rad], ``lb <= ub``: the box every safe command stays in.
    velocity_lb, velocity_ub
        ``(n,)`` arrays [rad]: the velocity-only box ``±v_max (dt - tau)``, which is all the 2016
        baseline saturates against. By default the same as ``lb, ub``.

    Raises
    ------
    BoundsError
        If the shapes differ or ``lb > ub`` anywhere.
    """

    lb: FloatArray
    ub: FloatArray
    # None at construction means "the same as lb/ub"; __post_init__ always stores an array.
    velocity_lb: FloatArray = None  # type: ignore[assignment]
    velocity_ub: FloatArray = None  # type: ignore[assignment]

    def __post_init__(self) -> None:
        lb = as_float_array(self.lb, "lb", (None,), units="[rad]", finite=False)
        ub = as_float_array(self.ub, "ub", (lb.shape[0],), units="[rad]", finite=False)
        vlb = lb if self.velocity_lb is None else self.velocity_lb
        vub = ub if self.velocity_ub is None else self.velocity_ub
        vlb = as_float_array(vlb, "velocity_lb", (lb.shape[0],), units="[rad]", finite=False)
        vub = as_float_array(vub, "velocity_ub", (lb.shape[0],), units="[rad]", finite=False)
        for name, arr in (("lb", lb), ("ub", ub), ("velocity_lb", vlb), ("velocity_ub", vub)):
            if np.isnan(arr).any():
                raise BoundsError(f"{name}: expected numbers [rad], got NaN in {arr.tolist()}")
        for name, arr, bad_inf in (
            ("lb", lb, np.inf),
            ("ub", ub, -np.inf),
            ("velocity_lb", vlb, np.inf),
            ("velocity_ub", vub, -np.inf),
        ):
            if (arr == bad_inf).any():
                raise BoundsError(
                    f"{name}: expected a finite bound or {-bad_inf:+} [rad], got {bad_inf:+} (no step satisfies it)"
                )
        for lo_name, lo, hi_name, hi in (("lb", lb, "ub", ub), ("velocity_lb", vlb, "velocity_ub", vub)):
            bad = np.flatnonzero(lo > hi)
            if bad.size:
                raise BoundsError(
                    f"{lo_name}, {hi_name}: expected {lo_name} <= {hi_name} for every joint [rad]; "
                    f"joints {bad.tolist()} have {lo_name} = {lo[bad].tolist()} > {hi_name} = {hi[bad].tolist()}"
                )
        for name, arr in (("lb", lb), ("ub", ub), ("velocity_lb", vlb), ("velocity_ub", vub)):
            # A copy: the caller's arrays stay theirs, and changing them does not change the box.
            object.__setattr__(self, name, np.array(arr, dtype=np.float64))

    @property
    def n(self) -> int:
        """Number of joints."""
        return int(self.lb.shape[0])

    def contains(self, dq: ArrayLike, *, tol: float = 1e-9) -> bool:
        """Whether ``lb - tol <= dq <= ub + tol`` holds for every joint."""
        x = np.asarray(dq, dtype=float)
        return bool(((x >= self.lb - tol) & (x <= self.ub + tol)).all())

    def clip(self, dq: ArrayLike) -> FloatArray:
        """``dq`` clipped into ``[lb, ub]`` (non-finite entries become the point of the box nearest 0)."""
        x = np.asarray(dq, dtype=float)
        x = np.where(np.isfinite(x), x, 0.0)
        return np.minimum(np.maximum(x, self.lb), self.ub)


def _bounds_unchecked(lb: FloatArray, ub: FloatArray, vlb: FloatArray, vub: FloatArray) -> Bounds:
    """Build Bounds without validation (callers guarantee shapes and lb <= ub)."""
    b = object.__new__(Bounds)
    object.__setattr__(b, "lb", lb)
    object.__setattr__(b, "ub", ub)
    object.__setattr__(b, "velocity_lb", vlb)
    object.__setattr__(b, "velocity_ub", vub)
    return b


def motion_time(dt: float, tau: float = 0.0) -> float:
    """The time left for motion in one period, ``dt - tau`` [s], checked.

    Raises
    ------
    TimingError
        If ``dt <= 0``, ``tau < 0`` or ``dt <= tau``.
    """
    d = as_finite_float(dt, "dt", units="s")
    t = as_finite_float(tau, "tau", units="s")
    if d <= 0.0:
        raise TimingError(f"dt: expected a control period > 0 s, got {d}")
    if t < 0.0:
        raise TimingError(f"tau: expected a compute time >= 0 s, got {t}")
    if d <= t:
        raise TimingError(f"dt, tau: expected dt > tau (time left for motion), got dt = {d} s <= tau = {t} s")
    return d - t


def joint_step_bounds(robot: Robot, q: ArrayLike, *, dt: float, tau: float = 0.0) -> Bounds:
    """Bounds on the joint step ``dq`` for one control period.

    ``lb = max(-v_max (dt - tau), q_min - q)`` and ``ub = min(v_max (dt - tau), q_max - q)``.
    A joint already outside its position limits may move back in (or stay), never further out:
    its bound on the outward side is 0, so the box always contains ``dq = 0``.

    Parameters
    ----------
    robot
        The robot (limits ``q_min, q_max`` [rad], ``v_max`` [rad/s]).
    q
        ``(n,)`` current configuration [rad]; may lie outside the limits.
    dt
        Control period [s], > 0.
    tau
        Compute time [s], ``0 <= tau < dt``.

    Returns
    -------
    Bounds
        ``lb, ub`` ``(n,)`` [rad] and the velocity-only box ``±v_max (dt - tau)``.
    """
    span = motion_time(dt, tau)
    return _step_box(robot.check_q(q), robot.q_min, robot.q_max, robot.v_max, span)


def _step_box(q: FloatArray, q_min: FloatArray, q_max: FloatArray, v_max: FloatArray, span: float) -> Bounds:
    """`joint_step_bounds` on checked arguments (the hot path): ``span = dt - tau`` [s] > 0."""
    vel = v_max * span
    vlb = -vel
    lb = np.maximum(vlb, np.minimum(q_min - q, 0.0))
    ub = np.minimum(vel, np.maximum(q_max - q, 0.0))
    return _bounds_unchecked(lb, ub, vlb, vel)
