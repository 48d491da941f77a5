"""Estimating what the servo cannot measure directly: the target's own image motion, and the depths.

Each period the servo knows its own motion: the camera twist ``Δx = J dq`` it commanded last period,
and hence the image motion it caused, ``L(s, Z) Δx``. What is left of the measured motion,

    w_k = (s_k − s_{k−1}) − L(s_{k−1}, Z) J_{k−1} dq_{k−1},

is the target's own motion seen in the image. A `TargetMotionEstimate` turns the ``w`` so far into a
prediction of the next period's, which the servo cancels (``ImageServo(feedforward=...)``):
`FiniteDifference` repeats the last one; `ConstantVelocityKalman` filters them with a
constant-velocity model per point and axis. Both restart after a period without a measurement and
after a jump.

`DepthEstimator` estimates each point's depth from the same quantities (``depth="estimated"``).
The translational part of the image motion scales with ``1/Z``: ``Δs − L_ω Δω = (1/Z) L_v¹ Δv + w``
(``L_v¹`` the translational columns of L at unit depth), so a Kalman filter per point on the state
``(1/Z, w_u, w_v)`` estimates the inverse depth together with the target's image velocity (a moving
target would otherwise bias a static-scene estimate, such as Corke's recursive least squares); the
depth is observable when the camera translates with some parallax (a correction, a jump).
"""

from __future__ import annotations

import math
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from ._validation import FixedSettings, FloatArray, as_finite_float, as_float_array, positive_float
from .errors import NonFiniteError, RangeError, ShapeError

__all__ = [
    "MAX_NOISE",
    "MIN_NOISE",
    "ConstantVelocityKalman",
    "DepthEstimator",
    "FiniteDifference",
    "TargetMotionEstimate",
    "unexplained_motion",
]


@runtime_checkable
class TargetMotionEstimate(Protocol):
    """Predicts the points' image motion over the next period that the robot does not cause."""

    def update(self, pixels: FloatArray | None, explained: FloatArray | None) -> None:
        """Take this period's measurement.

        Parameters
        ----------
        pixels
            ``(N, 2)`` measured pixels [px] (NaN rows: not found), or None when nothing was measured.
        explained
            ``(N, 2)`` the image motion the robot's last step caused [px], or None at the start.
        """
        ...

    def predict(self) -> FloatArray | None:
        """The target's predicted image motion over the next period.

        Returns
        -------
        motion : ndarray or None
            ``(N, 2)`` predicted target image motion over the next period [px], or None when unknown.
        """
        ...

    def reset(self) -> None:
        """Forget everything (between runs)."""
        ...


MAX_NOISE = 1e6
"""The largest noise a filter accepts [px, 1/m]: a million pixels is a thousand images; beyond, the
filters' variances and gains leave the range where their arithmetic holds."""

MIN_NOISE = 1e-150
"""The smallest noise `ConstantVelocityKalman` accepts [px]: below it the variances (its square)
underflow to 0, and with both noises there the filter's innovation variance is 0."""


def _check_noise_ceiling(noises: tuple[tuple[str, float], ...], units: str, *, floor: bool = False) -> None:
    """A `RangeError` naming the first of the ``(name, value)`` noises above `MAX_NOISE` (or, with
    ``floor``, below `MIN_NOISE`)."""
    for name, value in noises:
        if value > MAX_NOISE:
            raise RangeError(f"{name}: expected a standard deviation of at most {MAX_NOISE:g}{units}, got {value}")
        if floor and value < MIN_NOISE:
            raise RangeError(
                f"{name}: expected a standard deviation of at least {MIN_NOISE:g}{units} (its variance would "
                f"underflow to 0), got {value}"
            )


_GATE = 16.0  # χ² with 2 degrees of freedom: beyond 4σ an innovation is a change of the target's motion


def unexplained_motion(pixels: FloatArray, previous: FloatArray, explained: FloatArray) -> FloatArray:
    """The target's own image motion over a period: ``(s_k − s_{k−1}) − explained``.

    Parameters
    ----------
    pixels, previous
        ``(N, 2)`` this period's and last period's pixels [px].
    explained
        ``(N, 2)`` the image motion the robot caused [px].

    Returns
    -------
    motion : ndarray
        ``(N, 2)`` the unexplained image motion [px] (NaN where a point was not seen both times).
    """
    return np.asarray(pixels - previous - explained)


def _measurement(
    pixels: ArrayLike | None, explained: ArrayLike | None, n: int | None
) -> tuple[FloatArray | None, FloatArray | None]:
    """An estimate's inputs checked: ``(pixels, explained)`` as (N, 2) arrays or None."""
    uv = _check_points(pixels, "pixels", n)
    if uv is None:
        return None, None
    return uv, _check_points(explained, "explained", uv.shape[0])


def _check_points(pixels: ArrayLike | None, name: str, n: int | None) -> FloatArray | None:
    if pixels is None:
        return None
    if (
        type(pixels) is np.ndarray
        and pixels.dtype == np.float64
        and pixels.ndim == 2
        and pixels.shape[1] == 2
        and (n is None or pixels.shape[0] == n)
    ):
        arr: FloatArray = pixels
    else:
        arr = as_float_array(pixels, name, (n, 2), units="[px]", finite=False)
    if not math.isfinite(arr.sum()) and np.isinf(arr).any():  # the sum first: one call when all is finite
        raise NonFiniteError(f"{name}: expected finite pixels [px] (NaN rows for points not found), got inf")
    return arr


class _JumpGate:
    """The jump threshold the two target-motion estimates share: a checked, assignable setting."""

    _jump: float

    @property
    def jump(self) -> float:
        """A change of motion (or an innovation) above this [px] restarts the estimate, > 0;
        assigning one checks it and takes effect at the next update."""
        return self._jump

    @jump.setter
    def jump(self, value: float) -> None:
        self._jump = positive_float(value, "jump", what="a jump threshold", units="px")


class FiniteDifference(_JumpGate):
    """The next period's target image motion is the last period's: ``ŵ_{k+1} = w_k``.

    Parameters
    ----------
    jump
        A motion that differs from the last one by more than this [px] (any point, any axis) restarts
        the estimate (a jump of the target, an outlier); > 0.
    """

    def __init__(self, *, jump: float = 50.0) -> None:
        self.jump = jump
        self.reset()

    def reset(self) -> None:
        """Forget the last measurement and motion."""
        self._last: FloatArray | None = None
        self._w: FloatArray | None = None
        self._n: int | None = None

    def update(self, pixels: ArrayLike | None, explained: ArrayLike | None) -> None:
        """Take this period's measurement.

        A period without a measurement (``pixels`` None) forgets everything; a point not seen twice,
        or a motion that changed by more than `jump`, restarts the estimate.

        Parameters
        ----------
        pixels
            ``(N, 2)`` measured pixels [px] (NaN rows: not found), or None when nothing was measured.
        explained
            ``(N, 2)`` the image motion the robot's last step caused [px], or None at the start.
        """
        uv, ex = _measurement(pixels, explained, self._n)
        if uv is None:
            self.reset()
            return
        self._n = uv.shape[0]
        if self._last is None or ex is None:
            self._last, self._w = uv.copy(), None
            return
        w = unexplained_motion(uv, self._last, ex)
        self._last = uv.copy()
        if np.isnan(w).any() or (self._w is not None and float(np.abs(w - self._w).max(initial=0.0)) > self.jump):
            # A point not seen twice, or the motion changed by more than a jump: start again.
            self._w = None
            return
        self._w = w

    def predict(self) -> FloatArray | None:
        """The next period's target image motion: the last period's.

        Returns
        -------
        motion : ndarray or None
            ``(N, 2)`` a copy of the last unexplained motion [px], or None before two measurements in a
            row (and after a restart).
        """
        return None if self._w is None else self._w.copy()

    def __repr__(self) -> str:
        return f"FiniteDifference(jump={self.jump!r})"


class ConstantVelocityKalman(_JumpGate):
    """A Kalman filter of the target's image motion, per point and axis, at constant velocity.

    Each channel's state is the pixel ``m`` and the target's image velocity ``u`` [px/period]: a period
    moves the pixel by ``u`` plus the robot's own (known) motion, ``m_{k+1} = m_k + u_k + explained``;
    ``m`` is measured with noise ``measurement_noise``, and ``u`` changes by a white acceleration of
    standard deviation ``process_noise`` per period (``Q = q² [[1/4, 1/2], [1/2, 1]]``). Every channel
    shares the same model, so one 2×2 covariance serves them all. The prediction is ``u``.

    Parameters
    ----------
    process_noise
        Standard deviation of the target's image acceleration [px/period²], in [`MIN_NOISE`, `MAX_NOISE`].
    measurement_noise
        Standard deviation of a pixel measurement [px], in [`MIN_NOISE`, `MAX_NOISE`].
    jump
        An innovation larger than this [px] restarts the filter (a jump, an outlier); > 0. The first
        update after a start is not gated: it is what sets the velocity.
    """

    def __init__(self, *, process_noise: float = 1.0, measurement_noise: float = 0.5, jump: float = 50.0) -> None:
        self.process_noise = process_noise
        self.measurement_noise = measurement_noise
        self.jump = jump
        self.reset()

    @property
    def process_noise(self) -> float:
        """Standard deviation of the target's image acceleration [px/period²]; assigning one checks it
        and takes effect at the next update."""
        return self._process_noise

    @process_noise.setter
    def process_noise(self, value: float) -> None:
        q = positive_float(value, "process_noise", what="a standard deviation", units="px")
        _check_noise_ceiling((("process_noise", q),), " px", floor=True)
        self._process_noise = q
        q2 = q**2
        self._Q = (0.25 * q2, 0.5 * q2, q2)  # the white-acceleration process noise, [[¼, ½], [½, 1]] q²

    @property
    def measurement_noise(self) -> float:
        """Standard deviation of a pixel measurement [px]; assigning one checks it and takes effect
        at the next update."""
        return self._measurement_noise

    @measurement_noise.setter
    def measurement_noise(self, value: float) -> None:
        r = positive_float(value, "measurement_noise", what="a standard deviation", units="px")
        _check_noise_ceiling((("measurement_noise", r),), " px", floor=True)
        self._measurement_noise = r
        self._R = r**2

    def reset(self) -> None:
        """Forget the state."""
        self._m: FloatArray | None = None  # (2N,) target-induced positions
        self._u: FloatArray | None = None  # (2N,) velocities [px/period]
        self._P = (0.0, 0.0, 0.0)  # the shared covariance (p_mm, p_mu, p_uu)
        self._updates = 0
        self._n: int | None = None

    def update(self, pixels: ArrayLike | None, explained: ArrayLike | None) -> None:
        """Take this period's measurement.

        A period without a measurement (``pixels`` None) or with a point not found restarts the filter;
        so does an innovation larger than `jump` after the first update.

        Parameters
        ----------
        pixels
            ``(N, 2)`` measured pixels [px] (NaN rows: not found), or None when nothing was measured.
        explained
            ``(N, 2)`` the image motion the robot's last step caused [px], or None at the start.
        """
        uv, ex = _measurement(pixels, explained, self._n)
        if uv is None:
            self.reset()
            return
        self._n = uv.shape[0]
        z = uv.ravel()
        if not math.isfinite(z.sum()):
            # A point not found: the filter restarts from the next full measurement.
            self.reset()
            self._n = uv.shape[0]
            return
        if self._m is None or self._u is None or ex is None or not math.isfinite(ex.sum()):
            self._start(z)
            return
        # The target-induced position moves by u; the robot's own motion moved the pixels by ex.
        m_pred = self._m + self._u + ex.ravel()
        innovation = z - m_pred
        if self._updates > 0 and float(np.abs(innovation).max(initial=0.0)) > self.jump:
            # The first update sets the velocity (any size); after that, a large surprise is a jump.
            self._start(z)
            return
        # Predict P ← F P Fᵀ + Q with F = [[1, 1], [0, 1]], then the scalar measurement update (scalars:
        # every channel shares P, and 2×2 numpy products would cost more than the arithmetic).
        p00, p01, p11 = self._P
        q00, q01, q11 = self._Q
        a = p00 + 2.0 * p01 + p11 + q00
        b = p01 + p11 + q01
        c = p11 + q11
        S = a + self._R
        k0, k1 = a / S, b / S
        self._m = m_pred + k0 * innovation
        self._u = self._u + k1 * innovation
        self._P = (a - k0 * a, b - k0 * b, c - k1 * b)
        self._updates += 1

    def _start(self, z: FloatArray) -> None:
        self._m = z.copy()
        self._u = np.zeros_like(z)
        # Position known to the measurement noise; velocity unknown (up to ~100 px/period).
        self._P = (self._R, 0.0, 1e4)
        self._updates = 0

    def predict(self) -> FloatArray | None:
        """The next period's target image motion: the filter's velocity estimate.

        Returns
        -------
        motion : ndarray or None
            ``(N, 2)`` the estimated target image velocity [px/period], or None before the second
            measurement since the last start.
        """
        if self._u is None or self._updates == 0 or self._n is None:
            return None
        return self._u.reshape(self._n, 2).copy()

    @property
    def velocity_variance(self) -> float:
        """The filter's variance of the velocity estimate [px²/period²]."""
        return float(self._P[2])

    def __repr__(self) -> str:
        return (
            f"ConstantVelocityKalman(process_noise={self.process_noise!r}, "
            f"measurement_noise={self.measurement_noise!r}, jump={self.jump!r})"
        )


def _moved_on(theta: float, turn: float, vz: float, lo: float, hi: float) -> tuple[float, float] | None:
    """A still point's inverse depth after the camera's displacement, ``θ' = θ / (1 − turn − θ Δv_z)``
    with ``turn = Δω_x y − Δω_y x`` (kept within ``[lo, hi]``), and ``dθ'/dθ``; None for a motion
    that halves the depth or more in a period (not a small step: θ is kept)."""
    den = 1.0 - turn - theta * vz
    if den <= 0.5:
        return None
    return min(max(theta / den, lo), hi), (1.0 - turn) / (den * den)


def _checked_motion(
    previous: ArrayLike, pixels: ArrayLike, twist: ArrayLike
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """`DepthEstimator.update`'s arguments, checked (pixels may hold NaN rows: points not found)."""
    uv = as_float_array(pixels, "pixels", (None, 2), units="[px]", finite=False)
    last = as_float_array(previous, "previous", (uv.shape[0], 2), units="[px]", finite=False)
    tw = as_float_array(twist, "twist", (6,), units="[m, rad]", finite=False)
    return last, uv, tw


class DepthEstimator(FixedSettings):
    """Each point's depth from its image motion and the camera's own motion (``depth="estimated"``).

    Per point, a Kalman filter on ``x = (θ, w_u, w_v)``: the inverse depth ``θ = 1/Z`` [1/m] and the
    target's image velocity [px/period]. With the camera's twist over the last period ``Δx = (Δv, Δω)``
    and the point's interaction matrix at the last pixels, ``L = [θ L_v¹, L_ω]``, the measurement is
    ``y = Δs − L_ω Δω = θ (L_v¹ Δv) + w + noise``: linear in the state with a known, time-varying
    matrix ``H = [L_v¹ Δv, I]``. The update gives ``θ`` at the last pixels; the camera's own motion
    then moves it on, as it moves a still point: ``Z' = Z − Δv_z − (Δω_x Y − Δω_y X)``, so
    ``θ' = θ / (1 − θ Δv_z − (Δω_x y − Δω_y x))`` with ``(x, y)`` the last pixels' normalised
    coordinates (the covariance scaled by its derivative). Beyond that, ``θ`` follows a random walk
    (``depth_noise``: the target's own motion in depth), ``w`` another (``motion_noise``).

    Parameters
    ----------
    initial
        Start depth [m], > 0 (a number, or one per point).
    depth_noise
        Random walk of ``θ`` per period [1/m], in [0, `MAX_NOISE`].
    motion_noise
        Random walk of the target's image velocity per period [px], in (0, `MAX_NOISE`].
    measurement_noise
        Pixel noise [px], in (0, `MAX_NOISE`].
    min_depth, max_depth
        The estimates are kept within these [m]; ``initial`` must be too.

    Notes
    -----
    The settings are checked together when the estimator is built (the depths against each other)
    and fixed then: assigning one raises `AttributeError`, and ``initial`` is a read-only copy.
    Build a new estimator instead.
    """

    _settings = (
        "initial",
        "depth_noise",
        "motion_noise",
        "measurement_noise",
        "jump_variance",
        "min_depth",
        "max_depth",
    )

    def __init__(
        self,
        initial: float | ArrayLike = 0.5,
        *,
        depth_noise: float = 0.005,
        motion_noise: float = 2.0,
        measurement_noise: float = 0.5,
        min_depth: float = 0.05,
        max_depth: float = 20.0,
    ) -> None:
        try:
            init = np.array(initial, dtype=float)  # a copy: the caller's array stays theirs
        except (TypeError, ValueError) as exc:
            raise ShapeError(f"initial: expected a depth [m] or one per point, got {initial!r}") from exc
        if init.ndim > 1:
            raise ShapeError(f"initial: expected a depth [m] or one per point (N,), got shape {init.shape}")
        if not np.isfinite(init).all() or (init <= 0.0).any():
            raise RangeError(f"initial: expected depths > 0 m, got {init.tolist()}")
        init.setflags(write=False)
        self.initial = init
        self.depth_noise = as_finite_float(depth_noise, "depth_noise", units="1/m")
        if self.depth_noise < 0.0:
            raise RangeError(f"depth_noise: expected a standard deviation >= 0 [1/m], got {self.depth_noise}")
        self.motion_noise = positive_float(motion_noise, "motion_noise", what="a standard deviation", units="px")
        self.measurement_noise = positive_float(
            measurement_noise, "measurement_noise", what="a standard deviation", units="px"
        )
        _check_noise_ceiling(
            (
                ("depth_noise", self.depth_noise),
                ("motion_noise", self.motion_noise),
                ("measurement_noise", self.measurement_noise),
            ),
            "",
        )
        self.jump_variance = 1e4  # [px²]: the target's motion after a surprise is unknown (±100 px/period)
        self.min_depth = positive_float(min_depth, "min_depth", what="a depth", units="m")
        self.max_depth = positive_float(max_depth, "max_depth", what="a depth", units="m")
        if self.max_depth <= self.min_depth:
            raise RangeError(f"max_depth: expected more than min_depth = {self.min_depth} m, got {self.max_depth}")
        if (init < self.min_depth).any() or (init > self.max_depth).any():
            raise RangeError(
                f"initial: expected depths within [min_depth, max_depth] = [{self.min_depth}, {self.max_depth}] m, "
                f"got {init.tolist()}"
            )
        self._n: int | None = None
        self.reset()

    def reset(self) -> None:
        """Back to the initial depths; target motion unknown."""
        self._x: FloatArray | None = None  # (N, 3)
        self._P: FloatArray | None = None  # (N, 3, 3)
        self._last_px: FloatArray | None = None  # (N, 2) each point's last seen pixels [px]

    def _init(self, n: int) -> None:
        z0 = np.broadcast_to(self.initial, (n,)).astype(float)
        self._n = n
        self._x = np.zeros((n, 3))
        self._x[:, 0] = 1.0 / z0
        # The start guess is a guess: an inverse depth uncertain by about half its value.
        self._P = np.zeros((n, 3, 3))
        self._P[:, 0, 0] = (0.5 / z0) ** 2
        self._P[:, 1, 1] = self._P[:, 2, 2] = 100.0

    @property
    def depths(self) -> FloatArray | None:
        """``(N,)`` the current depth estimates [m] (None before the first measurement)."""
        if self._x is None:
            return None
        return np.asarray(np.clip(1.0 / np.maximum(self._x[:, 0], 1e-12), self.min_depth, self.max_depth))

    def depths_for(self, n: int) -> FloatArray:
        """The current depth estimates for ``n`` points, starting the filter if needed.

        Parameters
        ----------
        n
            The number of points; a filter not started yet, or started for another number of points,
            starts again at `initial`.

        Returns
        -------
        depths : ndarray
            ``(n,)`` the current depth estimates [m], within ``[min_depth, max_depth]``.

        Raises
        ------
        RangeError
            If ``n`` is not a whole number >= 0.
        """
        if isinstance(n, (bool, np.bool_)) or not isinstance(n, (int, np.integer)) or n < 0:
            raise RangeError(f"n: expected a whole number of points >= 0, got {n!r}")
        if self._x is None or self._n != n:
            self._init(n)
        d = self.depths
        assert d is not None
        return d

    def update(self, previous: FloatArray, pixels: FloatArray, twist: FloatArray, camera: object) -> None:
        """Take a period's image motion and the camera's own motion.

        Parameters
        ----------
        previous, pixels
            ``(N, 2)`` last period's and this period's pixels [px] (NaN rows are skipped).
        twist
            ``(6,)`` the camera's displacement over the period ``J dq`` (v [m], ω [rad]), optical frame.
        camera
            The camera (`qpservo.Camera`) whose intrinsics map the motion to pixels.
        """
        from .camera import point_interaction

        if not (
            type(twist) is np.ndarray
            and twist.shape == (6,)
            and type(pixels) is np.ndarray
            and type(previous) is np.ndarray
            and pixels.ndim == 2
            and previous.shape == pixels.shape
        ):
            previous, pixels, twist = _checked_motion(previous, pixels, twist)
        if not math.isfinite(twist.dot(twist)):
            raise NonFiniteError(f"twist: expected the camera's finite displacement (v [m], ω [rad]), got {twist}")
        if not all(hasattr(camera, k) for k in ("fx", "fy", "cx", "cy")):
            raise ShapeError(f"camera: expected a qpservo.Camera, got {type(camera).__name__}")
        n = pixels.shape[0]
        if self._n is None and self.initial.ndim == 1 and self.initial.shape[0] != n:
            raise ShapeError(f"initial: {self.initial.shape[0]} depths for {n} points")
        if self._x is None or self._n != n:
            self._init(n)
        assert self._x is not None and self._P is not None
        fx, fy, cx, cy = camera.fx, camera.fy, camera.cx, camera.cy  # type: ignore[attr-defined]
        seen = np.isfinite(pixels).all(axis=1)
        ok = np.isfinite(previous).all(axis=1) & seen
        if self._last_px is None or self._last_px.shape[0] != n:
            self._last_px = np.array(previous, dtype=np.float64)  # NaN rows: never seen yet
        if not ok.all():
            # Points without a measured motion this period (not seen now, or seen again after a
            # miss) are moved on by the camera's motion from their last seen pixels, before those
            # are replaced.
            self._carry(np.flatnonzero(~ok & np.isfinite(self._last_px).all(axis=1)), twist, (fx, fy, cx, cy))
        self._last_px[seen] = pixels[seen]
        if not ok.any():
            return
        L1 = point_interaction(fx, fy, cx, cy, previous[ok], np.ones(int(ok.sum())))  # at unit depth
        Lv = L1[:, :3].dot(twist[:3]).reshape(-1, 2)  # θ's coefficient per axis
        Lw = L1[:, 3:].dot(twist[3:]).reshape(-1, 2)  # the rotation's motion
        y = ((pixels[ok] - previous[ok]) - Lw).tolist()
        coef = Lv.tolist()
        last = previous[ok]
        xn = ((last[:, 0] - cx) / fx).tolist()  # the last pixels' normalised coordinates
        yn = ((last[:, 1] - cy) / fy).tolist()
        vz, wx, wy = float(twist[2]), float(twist[3]), float(twist[4])
        # Per point, in Python floats (a 3-state filter: numpy's per-call cost would dominate).
        # H = [[a, 1, 0], [b, 0, 1]]; P symmetric; S = H P Hᵀ + R is 2 × 2, solved in closed form.
        qz, qw = self.depth_noise**2, self.motion_noise**2
        r_var = 2.0 * self.measurement_noise**2  # a difference of two noisy pixels
        lo, hi = 1.0 / self.max_depth, 1.0 / self.min_depth
        X, PP = self._x, self._P
        for j, i in enumerate(np.flatnonzero(ok).tolist()):
            x0, x1, x2 = X[i].tolist()
            (p00, p01, p02), (_, p11, p12), (_, _, p22) = PP[i].tolist()
            p00 += qz
            p11 += qw
            p22 += qw
            a, b = coef[j]
            r1 = y[j][0] - (a * x0 + x1)
            r2 = y[j][1] - (b * x0 + x2)
            for attempt in (0, 1):
                c10, c11, c12 = a * p00 + p01, a * p01 + p11, a * p02 + p12  # P h1
                c20, c21, c22 = b * p00 + p02, b * p01 + p12, b * p02 + p22  # P h2
                s11 = a * c10 + c11 + r_var
                s12 = a * c20 + c21
                s22 = b * c20 + c22 + r_var
                det = s11 * s22 - s12 * s12
                if attempt or (s22 * r1 * r1 - 2.0 * s12 * r1 * r2 + s11 * r2 * r2) <= _GATE * det:
                    break
                # A surprise this large is the target changing its motion (a corner, a stop), not its
                # depth: let the motion take it (its variance reopened), so the depth is not dragged.
                p11 += self.jump_variance
                p22 += self.jump_variance
            # K = P Hᵀ S⁻¹ (3 × 2), then x += K r and P −= K (H P), with H P = [c1; c2].
            k0 = ((c10 * s22 - c20 * s12) / det, (c20 * s11 - c10 * s12) / det)
            k1 = ((c11 * s22 - c21 * s12) / det, (c21 * s11 - c11 * s12) / det)
            k2 = ((c12 * s22 - c22 * s12) / det, (c22 * s11 - c12 * s12) / det)
            x0 = min(max(x0 + k0[0] * r1 + k0[1] * r2, lo), hi)
            n00 = p00 - (k0[0] * c10 + k0[1] * c20)
            n01 = p01 - (k0[0] * c11 + k0[1] * c21)
            n02 = p02 - (k0[0] * c12 + k0[1] * c22)
            n11 = p11 - (k1[0] * c11 + k1[1] * c21)
            n12 = p12 - (k1[0] * c12 + k1[1] * c22)
            n22 = p22 - (k2[0] * c12 + k2[1] * c22)
            # θ at the last pixels, moved on by the camera's own motion (a still point's new depth).
            moved = _moved_on(x0, wx * yn[j] - wy * xn[j], vz, lo, hi)
            if moved is not None:
                x0, g = moved
                n00 *= g * g
                n01 *= g
                n02 *= g
            X[i] = (x0, x1 + k1[0] * r1 + k1[1] * r2, x2 + k2[0] * r1 + k2[1] * r2)
            PP[i] = ((n00, n01, n02), (n01, n11, n12), (n02, n12, n22))

    def _carry(self, lost: np.ndarray, twist: FloatArray, k: tuple[float, ...]) -> None:
        """Move the inverse depth of points without a measured motion this period (not seen now, or
        seen again after a miss) on by the camera's motion (from their last seen pixels), as the
        update does for the points measured: a point lost while the camera closes in then comes back
        with its depth near where it is, not where it was."""
        if not lost.size:
            return
        assert self._x is not None and self._P is not None and self._last_px is not None
        previous = self._last_px
        fx, fy, cx, cy = k
        vz, wx, wy = float(twist[2]), float(twist[3]), float(twist[4])
        lo, hi = 1.0 / self.max_depth, 1.0 / self.min_depth
        for i in lost.tolist():
            u, v = previous[i].tolist()
            moved = _moved_on(float(self._x[i, 0]), wx * ((v - cy) / fy) - wy * ((u - cx) / fx), vz, lo, hi)
            if moved is not None:
                self._x[i, 0], g = moved
                self._P[i, 0, :] *= g
                self._P[i, :, 0] *= g

    def __repr__(self) -> str:
        return f"DepthEstimator(initial={self.initial.tolist()!r}, depth_noise={self.depth_noise!r})"
