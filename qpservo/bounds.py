"""Bounds on one control step's joint motion, and the time left for motion in a period.

A step ``dq`` [rad] taken over one control period ``dt`` with compute time ``tau`` moves for
``dt − tau`` (`motion_time`). The limits of `qpservo.limits` each give a box on ``dq``; their
intersection (by priority) is a `Bounds`: the box every safe command stays in, together with the
parts of it the 2016 baselines know (the velocity box, and with acceleration limits the
acceleration box around the previous velocity).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ._validation import FloatArray, as_finite_float, as_float_array
from .errors import BoundsError, TimingError

__all__ = ["MIN_SPAN", "RELAX_TOL", "Bounds", "intersect", "joint_step_bounds", "motion_time"]

_FIELDS = ("lb", "ub", "velocity_lb", "velocity_ub", "acceleration_lb", "acceleration_ub", "previous")
RELAX_TOL = 1e-12
"""Gap [rad] between two boxes below which resolving their conflict is not reported as a relaxation."""
_new = object.__new__
_set = object.__setattr__


class Bounds:
    """A box ``lb <= dq <= ub`` on one joint step, and the boxes it was made of.

    Parameters
    ----------
    lb, ub
        ``(n,)`` [rad], ``lb <= ub``: the box every safe command stays in. ``-inf``/``+inf`` mean no
        bound on that side.
    velocity_lb, velocity_ub
        ``(n,)`` [rad]: the velocity-only box ``±v_max (dt − tau)``, all the 2016 baseline
        saturates against. By default ``lb, ub``.
    acceleration_lb, acceleration_ub
        ``(n,)`` [rad]: the steps whose velocity differs from the previous one by at most
        ``a_max dt``. By default unbounded.
    previous
        ``(n,)`` [rad]: the step that keeps the previous period's velocity, ``v_prev (dt − tau)``;
        an acceleration-aware baseline saturates toward it. By default zeros.

    Raises
    ------
    ShapeError
        If a box is not a vector of the same length as ``lb``.
    BoundsError
        If a bound is NaN, ``lb > ub`` somewhere, or a bound is infinite on the wrong side.

    Notes
    -----
    Immutable: the arrays are copies of what was given, and read-only.
    """

    lb: FloatArray
    ub: FloatArray
    velocity_lb: FloatArray
    velocity_ub: FloatArray
    acceleration_lb: FloatArray
    acceleration_ub: FloatArray
    previous: FloatArray

    def __init__(
        self,
        lb: ArrayLike,
        ub: ArrayLike,
        *,
        velocity_lb: ArrayLike | None = None,
        velocity_ub: ArrayLike | None = None,
        acceleration_lb: ArrayLike | None = None,
        acceleration_ub: ArrayLike | None = None,
        previous: ArrayLike | None = None,
    ) -> None:
        lo = as_float_array(lb, "lb", (None,), units="[rad]", finite=False)
        n = lo.shape[0]
        values: dict[str, FloatArray] = {"lb": lo, "ub": as_float_array(ub, "ub", (n,), units="[rad]", finite=False)}
        given = {
            "velocity_lb": velocity_lb,
            "velocity_ub": velocity_ub,
            "acceleration_lb": acceleration_lb,
            "acceleration_ub": acceleration_ub,
        }
        defaults = {
            "velocity_lb": values["lb"],
            "velocity_ub": values["ub"],
            "acceleration_lb": np.full(n, -math.inf),
            "acceleration_ub": np.full(n, math.inf),
        }
        for name, value in given.items():
            values[name] = (
                defaults[name] if value is None else as_float_array(value, name, (n,), units="[rad]", finite=False)
            )
        values["previous"] = (
            np.zeros(n) if previous is None else as_float_array(previous, "previous", (n,), units="[rad]")
        )
        for name in _FIELDS:
            if np.isnan(values[name]).any():
                raise BoundsError(f"{name}: expected numbers [rad], got NaN in {values[name].tolist()}")
        for lo_name, hi_name in (("lb", "ub"), ("velocity_lb", "velocity_ub"), ("acceleration_lb", "acceleration_ub")):
            low, high = values[lo_name], values[hi_name]
            if (low == math.inf).any():
                raise BoundsError(f"{lo_name}: expected a finite bound or -inf [rad], got +inf (no step satisfies it)")
            if (high == -math.inf).any():
                raise BoundsError(f"{hi_name}: expected a finite bound or +inf [rad], got -inf (no step satisfies it)")
            bad = np.flatnonzero(low > high)
            if bad.size:
                raise BoundsError(
                    f"{lo_name}, {hi_name}: expected {lo_name} <= {hi_name} for every joint [rad]; "
                    f"joints {bad.tolist()} have {lo_name} = {low[bad].tolist()} > {hi_name} = {high[bad].tolist()}"
                )
        for name in _FIELDS:
            arr = np.array(values[name], dtype=np.float64)  # a copy: the caller's arrays stay theirs
            arr.flags.writeable = False
            object.__setattr__(self, name, arr)

    @classmethod
    def trusted(
        cls,
        lb: FloatArray,
        ub: FloatArray,
        velocity_lb: FloatArray,
        velocity_ub: FloatArray,
        acceleration_lb: FloatArray,
        acceleration_ub: FloatArray,
        previous: FloatArray,
    ) -> Bounds:
        """Bounds from arrays the caller guarantees (shapes, ``lb <= ub``, no NaN), without checks or copies.

        For the hot path of `qpservo.ImageServo`, which builds fresh arrays every period.

        Parameters
        ----------
        lb, ub, velocity_lb, velocity_ub, acceleration_lb, acceleration_ub, previous
            ``(n,)`` float64 arrays [rad], as the constructor's.

        Returns
        -------
        Bounds
        """
        b = _new(cls)
        _set(
            b,
            "__dict__",
            {
                "lb": lb,
                "ub": ub,
                "velocity_lb": velocity_lb,
                "velocity_ub": velocity_ub,
                "acceleration_lb": acceleration_lb,
                "acceleration_ub": acceleration_ub,
                "previous": previous,
            },
        )
        return b

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"Bounds are immutable: cannot set {name!r}")

    def __repr__(self) -> str:
        return f"Bounds(lb={self.lb.tolist()}, ub={self.ub.tolist()})"

    @property
    def n(self) -> int:
        """Number of joints."""
        return int(self.lb.shape[0])

    def contains(self, dq: ArrayLike, *, tol: float = 1e-9) -> bool:
        """Whether a step lies in the box.

        Parameters
        ----------
        dq
            ``(n,)`` step [rad].
        tol
            Allowed excess [rad].

        Returns
        -------
        bool
            ``lb − tol <= dq <= ub + tol`` for every joint (NaN is never inside).
        """
        x = as_float_array(dq, "dq", (self.n,), units="[rad]", finite=False)
        t = as_finite_float(tol, "tol", units="rad")
        return bool(((x >= self.lb - t) & (x <= self.ub + t)).all())

    def clip(self, dq: ArrayLike) -> FloatArray:
        """A step clipped into the box.

        Parameters
        ----------
        dq
            ``(n,)`` step [rad]; non-finite entries count as 0.

        Returns
        -------
        dq : ndarray
            ``(n,)`` the step clipped into ``[lb, ub]`` [rad]: with ``dq = 0``, the point of the box
            nearest zero (the hardest braking the box allows).
        """
        x = as_float_array(dq, "dq", (self.n,), units="[rad]", finite=False)
        x = np.where(np.isfinite(x), x, 0.0)
        return np.minimum(np.maximum(x, self.lb), self.ub)


def intersect(
    lb: FloatArray, ub: FloatArray, lo: FloatArray, hi: FloatArray
) -> tuple[FloatArray, FloatArray, np.ndarray | None]:
    """Intersect the box ``[lb, ub]`` with a lower-priority box ``[lo, hi]`` (unchecked arrays).

    Where the two do not meet on a joint, the lower-priority box is relaxed there to the value of
    ``[lb, ub]`` nearest to it.

    Parameters
    ----------
    lb, ub
        ``(n,)`` the higher-priority box [rad].
    lo, hi
        ``(n,)`` the lower-priority box [rad].

    Returns
    -------
    lb, ub
        ``(n,)`` the intersection.
    conflict
        ``(n,)`` bool, the joints where ``[lo, hi]`` was relaxed by more than `RELAX_TOL`, or None.
    """
    new_lb = np.maximum(lb, lo)
    new_ub = np.minimum(ub, hi)
    conflict = new_lb > new_ub
    if True not in conflict.tolist():  # cheaper than conflict.any() for a handful of joints
        return new_lb, new_ub, None
    above = conflict & (lo > ub)
    gap = np.where(above, lo - ub, lb - hi)
    new_lb = np.where(above, ub, new_lb)
    new_ub = np.where(conflict & ~above, lb, new_ub)
    # Boxes that miss each other by rounding only (a viable braking box meets the acceleration box
    # exactly at its edge) are resolved the same way but not reported.
    reported = conflict & (gap > RELAX_TOL)
    return new_lb, new_ub, (reported if True in reported.tolist() else None)


MIN_SPAN = 1e-9
"""The least time left for motion in a period, ``dt − tau`` [s]: below it a step's velocity,
``dq / (dt − tau)``, and the acceleration box, ``a_max dt (dt − tau)``, leave float range."""


def motion_time(dt: float, tau: float = 0.0) -> float:
    """The time left for motion in one period, checked.

    Parameters
    ----------
    dt
        Control period [s], > 0.
    tau
        Compute time [s], ``0 <= tau < dt``, with at least `MIN_SPAN` (1 ns) left for motion.

    Returns
    -------
    float
        ``dt − tau`` [s].

    Raises
    ------
    TimingError
        If ``dt <= 0``, ``tau < 0`` or ``dt − tau < MIN_SPAN`` (or either is not a finite number).
    """
    if type(dt) is float and type(tau) is float and tau >= 0.0 and dt - tau >= MIN_SPAN and dt < math.inf:
        return dt - tau
    d = as_finite_float(dt, "dt", units="s")
    t = as_finite_float(tau, "tau", units="s")
    if d <= 0.0:
        raise TimingError(f"dt: expected a control period > 0 s, got {d}")
    if t < 0.0:
        raise TimingError(f"tau: expected a compute time >= 0 s, got {t}")
    if d <= t:
        raise TimingError(f"dt, tau: expected dt > tau (time left for motion), got dt = {d} s <= tau = {t} s")
    if d - t < MIN_SPAN:
        raise TimingError(
            f"dt, tau: expected at least {MIN_SPAN:g} s left for motion (dt − tau), got {d - t:.3g} s "
            f"(dt = {d} s, tau = {t} s)"
        )
    return d - t


def joint_step_bounds(robot: Any, q: ArrayLike, *, dt: float, tau: float = 0.0) -> Bounds:
    """The 2016 box on the joint step ``dq`` for one period: velocity and position limits.

    ``lb = max(-v_max (dt - tau), q_min - q)`` and ``ub = min(v_max (dt - tau), q_max - q)``.
    A joint already outside its position limits may move back in (or stay), never further out:
    its bound on the outward side is 0, so the box always contains ``dq = 0``. This is what
    ``ImageServo`` builds from its default limits (`qpservo.limits.VelocityLimit`,
    `qpservo.limits.PositionLimit`).

    Parameters
    ----------
    robot
        The robot (`qpservo.Robot`: limits ``q_min, q_max`` [rad], ``v_max`` [rad/s]).
    q
        ``(nq,)`` current configuration [rad]; may lie outside the limits.
    dt
        Control period [s], > 0.
    tau
        Compute time [s], ``0 <= tau < dt``.

    Returns
    -------
    Bounds
        ``lb, ub`` ``(n,)`` [rad] and the velocity-only box ``±v_max (dt - tau)``.
    """
    from .limits import PositionLimit, VelocityLimit, bounds_from_limits, make_context

    context = make_context(robot, q, dt=dt, tau=tau)
    bounds, _, _ = bounds_from_limits((PositionLimit(), VelocityLimit()), context)
    return bounds
