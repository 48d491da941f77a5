"""Discrete-time analysis of the linearised visual-servoing loop (python-control).

The model
---------
At each sampling instant ``t_k = k·ΔT`` the controller measures the pixel error
``e_k = s*_k − s_k`` of one feature coordinate (target minus current, px) and
commands a step that moves the feature by ``λ·e_k`` in the image (gain ``λ``;
``λ = 1`` in the 2016 report).  Between two samples the target (the marker)
moves by ``w_k`` px in the image.  Every coordinate of every feature obeys the
same scalar loop, as long as the step is unconstrained (no active QP bound) and
the interaction matrix used by the controller is exact (linearisation).

**Actuation with latency (fractional delay / modified z-transform).**  The
command computed from ``e_k`` becomes available after the compute time ``τ``
and the robot executes it as a velocity ``λ·e_k/ΔT`` held for one period,
over ``[t_k + τ, t_{k+1} + τ]``.  With ``δ = τ/ΔT ∈ [0, 1)``, the part of
command ``k`` executed before the next sample is ``(1 − δ)·λ·e_k``; the rest,
``δ·λ·e_k``, lands during the following period.  Over ``[t_k, t_{k+1}]`` the
feature therefore moves by ``λ(1 − δ)·e_k + λδ·e_{k−1}``, the target by
``w_{k+1}``, and

    e_{k+1} = e_k − λ(1 − δ)·e_k − λδ·e_{k−1} + w_{k+1}.

With ``δ = 0`` this is ``e_{k+1} = (1 − λ)·e_k + w_{k+1}``, which is also the
sampled loop of qpservo's simulation *for any* ``τ < ΔT``: there the commanded
step is completed inside the period (in ``ΔT − τ``), so nothing is carried
over to the next period.  Compare that simulation with ``tau=0``.

**Which arm this is.**  The servo's step ``dq`` is made for ``ΔT − τ``.  How an
arm's velocity interface executes it decides the loop:

- a timed command, ``dq/(ΔT − τ)`` for ``ΔT − τ`` and then a stop, completes the
  step in its period: the ``δ = 0`` loop, at any ``τ`` (qpservo's simulation);
- ``dq/ΔT`` held until the next command moves ``dq`` a time ``τ`` late: the loop
  above with ``δ = τ/ΔT`` (velocities then stay within ``(1 − δ)`` of the box's);
- ``dq/(ΔT − τ)`` held until the next command moves ``dq/(1 − δ)`` per command:
  the loop above with the gain ``λ/(1 − δ)``, so without a target-motion
  estimate it is stable for ``λ < (1 − δ)·λ_max(δ)``; with one, the servo also
  misreads its own motion by that factor, which this module does not model.
  Each step then overshoots the box it was chosen in by ``δ/(1 − δ)``.

**Transfer function** (from ``w`` to ``e``)::

    H(z) = z² / (z² − (1 − λ + λδ)·z + λδ)          (δ > 0)
    H(z) = z / (z − (1 − λ))                         (δ = 0)

Equivalently the plant (command ``λe`` → feature position) is
``P(z) = ((1 − δ)z + δ) / (z(z − 1))`` (an integrator discretised with a
fractional delay), the target position ``r`` enters as ``w = (1 − z⁻¹)·r``,
and ``E = R / (1 + λP)``.

**Characteristic polynomial** ``z² − (1 − λ + λδ)·z + λδ``.  The Jury
conditions for ``z² + a₁z + a₀`` (``P(1) > 0``, ``P(−1) > 0``, ``|a₀| < 1``)
read ``λ > 0``, ``λ(1 − 2δ) < 2`` and ``λδ < 1``, hence the loop is stable
exactly for ``0 < λ < λ_max(δ)`` with

    λ_max(δ) = 2 / (1 − 2δ)   for 0 ≤ δ ≤ 1/4  (a real pole leaves through z = −1)
    λ_max(δ) = 1 / δ          for 1/4 ≤ δ < 1  (a complex pair leaves through |z| = 1)

(``λ_max(0) = 2``, maximum ``λ_max(1/4) = 4`` with a double pole at ``−1``,
``λ_max → 1`` as ``δ → 1``.)

**Steady state.**  ``H(1) = 1/λ`` for every ``δ``: a marker moving at a
constant ``w`` px per period (``v`` px/s, ``w = v·ΔT``) leaves a constant error
``e_ss = w/λ = v·ΔT/λ`` in a stable loop; the latency only changes the transient.

Index convention
----------------
``w[k]`` is the change of ``e`` that the marker's motion alone causes over the
period that *ends* at sample ``k`` (``w[k] = s*_k − s*_{k−1}`` with ``e = s* − s``;
if ``s`` is the marker's measured pixel position and ``s*`` a fixed desired
position, ``w[k]`` is *minus* the marker's image displacement).  ``e[k]`` is the
error measured at sample ``k``, before the correction of step ``k``.  The loop
starts at rest (``e[−1] = 0``, nothing pending), so an initial error ``E``
enters as ``w[0] = E``.

With a target-motion estimate (feed-forward)
--------------------------------------------
``ImageServo(feedforward=estimate)`` commands ``u_k = λ·e_k + ŵ_k``, where ``ŵ_k`` is the
estimate's prediction, made at sample ``k``, of the marker's motion ``w_{k+1}`` over the next
period (``ŵ = −ŝ``: the servo's ``ŝ`` is a change of the pixels ``s``, ``w`` a change of
``e = s* − s``).  The estimate is fed the motion the servo's own last step does not explain,
and the servo takes that step's image motion to be the whole command, ``Z·dq_{k−1} = u_{k−1}``
(`ImageServo._remember`).  With latency the robot moved by ``(1 − δ)·u_{k−1} + δ·u_{k−2}``
over the period, so the estimate sees

    w̃_k = w_k + δ·(u_{k−1} − u_{k−2}).

Both estimators are, once started, an α–β filter of the cumulated ``w̃`` whose velocity is the
prediction (``r`` its position estimate minus the cumulated measurement):

    ν_k = w̃_k − r_{k−1} − ŵ_{k−1},   r_k = −(1 − α)·ν_k,   ŵ_k = ŵ_{k−1} + β·ν_k,

i.e. ``Ŵ = G(z)·W̃`` with ``G(z) = βz² / D(z)``, ``D(z) = z² + (α + β − 2)·z + (1 − α)``,
``G(1) = 1``.  `FiniteDifference` (``ŵ_k = w̃_k``) is ``α = β = 1``; `ConstantVelocityKalman`
has time-varying gains that converge to the steady-state Kalman gains of its model
(`kalman_gains`).  With ``e_{k+1} = e_k − (1 − δ)·u_k − δ·u_{k−1} + w_{k+1}`` as above, the loop
from ``w`` to ``e`` is

    H(z) = z²·(D(z) − βz) / χ(z),
    χ(z) = z(z − 1)·(D(z) − δβ·(z − 1)) + λ·((1 − δ)·z + δ)·D(z)

(common factors ``z`` removed).  With ``δ = 0`` (qpservo's simulation), ``χ = z³·(z − 1 + λ)``
for the finite difference and ``z·D(z)·(z − 1 + λ)`` for the filter: the estimate does not move
the loop's pole, and ``0 < λ < 2`` stays the stable range.  With ``δ > 0`` the mistaken motion
``δ·(u_{k−1} − u_{k−2})`` closes a second loop through the estimate, which narrows the range
(`feedforward_max_stable_gain`).  ``H(1) = 0``: a marker at constant image velocity leaves no
steady error.  A ramp ``w_k = w_0 + a·k`` (constant image acceleration ``a`` px/period²) leaves

    e_ss = (α/β)·a/λ

for every stable ``δ`` (``a/λ`` with the finite difference; `feedforward_steady_state_error`).
The model is linear: it leaves out the estimators' restarts after a jump, a lost point or a
large innovation.

``import control`` happens inside the functions that need it, so importing
this module stays cheap.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Literal, NamedTuple, TypeAlias

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._validation import FloatArray, as_finite_float, as_float_array, positive_float
from .bounds import motion_time
from .errors import NonFiniteError, RangeError, ShapeError, TimingError
from .estimation import ConstantVelocityKalman, FiniteDifference

if TYPE_CHECKING:
    import control

__all__ = [
    "EstimatorGains",
    "TrackingPrediction",
    "VelocitySegments",
    "characteristic_polynomial",
    "constant_velocity_segments",
    "delay_fraction",
    "estimator_gains",
    "estimator_system",
    "feedforward_characteristic_polynomial",
    "feedforward_loop_poles",
    "feedforward_loop_system",
    "feedforward_max_stable_gain",
    "feedforward_stable_gain_table",
    "feedforward_steady_state_error",
    "kalman_gains",
    "loop_poles",
    "loop_system",
    "max_stable_gain",
    "predicted_feedforward_error",
    "predicted_tracking_error",
    "stable_gain_table",
    "steady_state_error",
]

ComplexArray = NDArray[np.complex128]

#: Upper end of the gain scan used by ``max_stable_gain(..., method="numeric")``.
_SCAN_GAIN_CEILING = 10.0
_SCAN_POINTS = 1001


# ----------------------------------------------------------------------------- checks


def _check_gain(gain: float) -> float:
    lam = positive_float(gain, "gain", what="a loop gain λ (dimensionless)")
    return lam


def _check_timing(dt: float, tau: float) -> tuple[float, float]:
    span = motion_time(dt, tau)  # the one dt/tau check
    period = float(dt)
    return period, period - span


def _check_delta(delta: float) -> float:
    d = as_finite_float(delta, "delta")
    if not 0.0 <= d < 1.0:
        raise TimingError(f"delta: expected a delay fraction tau/dt in [0, 1), got {d}")
    return d


def delay_fraction(dt: float, *, tau: float = 0.0) -> float:
    """Return the delay fraction ``δ = τ/ΔT`` after checking ``dt`` and ``tau``.

    Parameters
    ----------
    dt
        Control period ``ΔT`` [s], > 0.
    tau
        Compute time ``τ`` [s], ``0 <= tau < dt``.

    Returns
    -------
    float
        ``δ`` in ``[0, 1)`` (dimensionless).

    Raises
    ------
    TimingError
        If ``dt <= 0``, ``tau < 0`` or ``tau >= dt``.
    NonFiniteError
        If ``dt`` or ``tau`` is NaN or inf.
    """
    period, latency = _check_timing(dt, tau)
    return latency / period


# ----------------------------------------------------------------------------- model


def _a_matrices(gains: FloatArray, delta: float) -> FloatArray:
    """State matrices ``A`` for a stack of gains, shape (G, n, n), n = 1 if δ = 0 else 2."""
    if delta == 0.0:
        return (1.0 - gains).reshape(-1, 1, 1)
    A = np.zeros((gains.size, 2, 2))
    A[:, 0, 0] = 1.0 - gains * (1.0 - delta)
    A[:, 0, 1] = -1.0
    A[:, 1, 0] = gains * delta
    return A


def _state_matrices(gain: float, delta: float) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """``(A, B, C, D)`` of the loop; see `loop_system` for the state."""
    A = _a_matrices(np.array([gain]), delta)[0]
    n = A.shape[0]
    B = np.zeros((n, 1))
    B[0, 0] = 1.0
    C = A[:1, :].copy()  # e_k = (first row of A) · x_k + w_k
    D = np.ones((1, 1))
    return A, B, C, D


def characteristic_polynomial(gain: float, dt: float, *, tau: float = 0.0) -> FloatArray:
    """Coefficients of the loop's characteristic polynomial in ``z``, highest power first.

    Parameters
    ----------
    gain
        Loop gain ``λ`` > 0 (dimensionless).
    dt
        Control period ``ΔT`` [s], > 0.
    tau
        Compute time ``τ`` [s], ``0 <= tau < dt``.

    Returns
    -------
    coefficients : ndarray
        ``(3,)`` ``[1, −(1 − λ + λδ), λδ]`` for ``δ = τ/ΔT > 0``, ``(2,)`` ``[1, −(1 − λ)]`` for
        ``δ = 0``, highest power first.
    """
    lam = _check_gain(gain)
    delta = delay_fraction(dt, tau=tau)
    if delta == 0.0:
        return np.array([1.0, -(1.0 - lam)])
    return np.array([1.0, -(1.0 - lam + lam * delta), lam * delta])


def loop_system(
    gain: float,
    dt: float,
    *,
    tau: float = 0.0,
    form: Literal["ss", "tf"] = "ss",
) -> control.StateSpace | control.TransferFunction:
    """The closed loop from marker image motion ``w`` to pixel error ``e`` as a discrete-time system.

    Realises ``e_k = (1 − λ(1 − δ))·e_{k−1} − λδ·e_{k−2} + w_k`` with ``δ = τ/ΔT``
    (see the module docstring for the derivation and the index convention).

    Parameters
    ----------
    gain
        Loop gain ``λ`` > 0 (dimensionless).
    dt
        Control period ``ΔT`` [s], > 0; the system's sampling time.
    tau
        Compute time ``τ`` [s], ``0 <= tau < dt``.
    form
        ``"ss"`` for a `control.StateSpace`, ``"tf"`` for a
        `control.TransferFunction` (built from the closed-form coefficients).

    Returns
    -------
    control.StateSpace or control.TransferFunction
        SISO, ``dt=ΔT``, input ``w`` [px per period], output ``e`` [px].
        State space (``δ > 0``): ``x_k = [e_{k−1}, λδ·e_{k−2}]`` [px], the previous
        error and the actuation of the older command still pending in the period
        ending at sample ``k``::

            A = [[1 − λ(1 − δ), −1], [λδ, 0]],  B = [[1], [0]],
            C = [[1 − λ(1 − δ), −1]],            D = [[1]].

        For ``δ = 0`` the pending state is identically zero and is dropped:
        ``A = [[1 − λ]]``, ``B = [[1]]``, ``C = [[1 − λ]]``, ``D = [[1]]``.
        Transfer function: ``z² / (z² − (1 − λ + λδ)z + λδ)``, or ``z / (z − (1 − λ))``.

    Raises
    ------
    TimingError
        If ``dt <= 0``, ``tau < 0`` or ``tau >= dt``.
    RangeError
        If ``gain <= 0`` or ``form`` is unknown.
    NonFiniteError
        If an argument is NaN or inf.
    """
    import control

    lam = _check_gain(gain)
    period, latency = _check_timing(dt, tau)
    delta = latency / period
    if form == "ss":
        A, B, C, D = _state_matrices(lam, delta)
        return control.ss(A, B, C, D, dt=period, inputs="w", outputs="e")
    if form == "tf":
        den = characteristic_polynomial(lam, period, tau=latency)
        num = np.zeros_like(den)
        num[0] = 1.0
        return control.tf(num, den, dt=period, inputs="w", outputs="e")
    raise RangeError(f"form: expected 'ss' or 'tf', got {form!r}")


def loop_poles(gain: float, dt: float, *, tau: float = 0.0) -> ComplexArray:
    """Closed-loop poles in the z-plane, computed by python-control from `loop_system`.

    Parameters
    ----------
    gain
        Loop gain ``λ`` > 0 (dimensionless).
    dt
        Control period ``ΔT`` [s], > 0.
    tau
        Compute time ``τ`` [s], ``0 <= tau < dt``.

    Returns
    -------
    poles : ndarray of complex
        ``(1,)`` for ``tau = 0``, else ``(2,)``: the poles sorted by decreasing modulus; the loop is
        stable iff all ``|z| < 1``.
    """
    import control

    return _by_modulus(control.poles(loop_system(gain, dt, tau=tau)))


def _by_modulus(poles: ArrayLike) -> ComplexArray:
    """Poles as a complex array sorted by decreasing modulus."""
    z = np.asarray(poles, dtype=np.complex128)
    return z[np.argsort(-np.abs(z), kind="stable")]


# ----------------------------------------------------------------------------- stability


def _spectral_radius(gains: FloatArray, delta: float) -> FloatArray:
    """Largest pole modulus for each gain, from the eigenvalues of ``A``, shape (G,)."""
    return np.abs(np.linalg.eigvals(_a_matrices(gains, delta))).max(axis=-1)


#: Bisection steps at most: from a scan step of 0.01 to below one ulp of a gain up to 10.
_BISECTIONS = 64


def _check_tol(tol: float) -> float:
    """A bisection tolerance on the gain: a finite number > 0."""
    return positive_float(tol, "tol", what="a tolerance on the gain")


def _first_unstable_gain(radius: Callable[[FloatArray], FloatArray], tol: float, points: int = _SCAN_POINTS) -> float:
    """The smallest gain whose largest pole modulus ``radius(gains)`` (G,) is ``>= 1``.

    Scans ``(0, 10]`` on ``points − 1`` steps, then bisects the first unstable step to ``tol``;
    inf if no gain of the scan is unstable, 0 if even the smallest gains are.
    """
    gains = np.linspace(0.0, _SCAN_GAIN_CEILING, points)[1:]
    unstable = np.flatnonzero(radius(gains) >= 1.0)
    if unstable.size == 0:
        return float("inf")
    i = int(unstable[0])
    lo = 0.0 if i == 0 else float(gains[i - 1])
    hi = float(gains[i])
    for _ in range(_BISECTIONS):  # a tolerance below one ulp of the gain would never be met
        if not hi - lo > tol:
            break
        mid = 0.5 * (lo + hi)
        if radius(np.array([mid]))[0] < 1.0:
            lo = mid
        else:
            hi = mid
    if lo == 0.0:
        return 0.0  # no gain the bisection tried was stable
    return 0.5 * (lo + hi)


def max_stable_gain(delta: float, *, method: Literal["closed", "numeric"] = "closed", tol: float = 1e-12) -> float:
    """Largest loop gain ``λ`` for which the loop is stable, as a function of ``δ = τ/ΔT``.

    The loop is stable exactly for ``0 < λ < λ_max(δ)`` (Jury conditions on
    ``z² − (1 − λ + λδ)z + λδ``):

    * ``λ_max = 2 / (1 − 2δ)`` for ``0 <= δ <= 1/4`` (pole through ``z = −1``);
    * ``λ_max = 1 / δ`` for ``1/4 <= δ < 1`` (complex pair through ``|z| = 1``).

    Parameters
    ----------
    delta
        Delay fraction ``τ/ΔT`` in ``[0, 1)`` (dimensionless).
    method
        ``"closed"``: the closed form above.  ``"numeric"``: scan ``λ`` over
        ``(0, 10]`` on a grid of step 0.01 for the first gain whose largest pole
        modulus (eigenvalues of the state matrix) is ``>= 1``, then bisect to ``tol``.
    tol
        Bisection tolerance on ``λ`` for ``method="numeric"``, > 0 (the bisection stops at one ulp).

    Returns
    -------
    float
        ``λ_max`` (dimensionless); the loop is marginally stable at ``λ = λ_max``.

    Raises
    ------
    TimingError
        If ``delta`` is outside ``[0, 1)``.
    NonFiniteError
        If ``delta`` is NaN or inf.
    """
    d = _check_delta(delta)
    if method == "numeric":
        return _first_unstable_gain(lambda gains: _spectral_radius(gains, d), _check_tol(tol))
    if method != "closed":
        raise RangeError(f"method: expected 'closed' or 'numeric', got {method!r}")
    if d <= 0.25:
        return 2.0 / (1.0 - 2.0 * d)
    return 1.0 / d


def stable_gain_table(
    delta: ArrayLike | None = None,
    *,
    num: int = 101,
    method: Literal["closed", "numeric"] = "closed",
) -> tuple[FloatArray, FloatArray]:
    """Tabulate `max_stable_gain` against the delay fraction ``τ/ΔT``.

    Parameters
    ----------
    delta
        Delay fractions, shape (M,), each in ``[0, 1)``.  Default:
        ``num`` evenly spaced values ``0, 1/num, ..., (num − 1)/num``.
    num
        Number of default delay fractions (ignored if ``delta`` is given), >= 1.
    method
        Passed to `max_stable_gain`.

    Returns
    -------
    delta : ndarray
        ``(M,)`` delay fractions ``τ/ΔT`` (dimensionless).
    gain_max : ndarray
        ``(M,)`` ``λ_max`` for each (dimensionless).
    """
    deltas = _delta_grid(delta, num)
    gains = np.array([max_stable_gain(float(d), method=method) for d in deltas])
    return deltas, gains


def _delta_grid(delta: ArrayLike | None, num: int) -> FloatArray:
    """The delay fractions of a gain table: ``delta`` checked, or ``num`` evenly spaced in [0, 1)."""
    if delta is None:
        rows = _whole_number(num, "num", "a whole number of table rows")
        return np.arange(rows) / float(rows)
    return as_float_array(delta, "delta", (None,))


# ----------------------------------------------------------------------------- tracking error


def _is_stable(gain: float, delta: float) -> bool:
    return gain < max_stable_gain(delta)


def steady_state_error(
    image_speed: ArrayLike,
    gain: float,
    dt: float,
    *,
    tau: float = 0.0,
    units: Literal["px/s", "px/period"] = "px/s",
) -> FloatArray:
    """Steady-state error while the marker moves at a constant image speed: ``e_ss = w/λ``.

    ``w/λ`` is the DC gain ``H(1) = 1/λ`` of the transfer from ``w`` to ``e``,
    the same for every delay fraction ``δ``.

    Parameters
    ----------
    image_speed
        Constant image motion of the marker, any shape: px/s (``units="px/s"``,
        converted with ``w = v·ΔT``) or px per period.  Same sign convention as ``w``.
    gain
        Loop gain ``λ`` > 0 (dimensionless).
    dt
        Control period ``ΔT`` [s], > 0.
    tau
        Compute time ``τ`` [s], ``0 <= tau < dt``; only decides stability.
    units
        Units of ``image_speed``.

    Returns
    -------
    e_ss : ndarray
        The steady-state error [px], shaped like ``image_speed``; NaN everywhere if the loop is not
        asymptotically stable (``λ >= λ_max(τ/ΔT)``), which has no steady state.

    Raises
    ------
    NonFiniteError
        If an argument is NaN or inf, or the speed per period or the error is beyond float range.
    """
    lam = _check_gain(gain)
    period, latency = _check_timing(dt, tau)
    w = _per_period(image_speed, "image_speed", units, ("px/s", "px/period"), period)
    if not _is_stable(lam, latency / period):
        return np.full_like(w, np.nan)
    with np.errstate(over="ignore"):
        e = np.asarray(w / lam)
    return _finite_error(e, "image_speed, gain")


def _scaled(factor: float, x: FloatArray, names: str) -> FloatArray:
    """``factor · x`` for a finite ``x`` (0 where ``x`` is 0, even for an infinite factor), or a
    `NonFiniteError` naming ``names`` if it leaves float range."""
    with np.errstate(over="ignore", invalid="ignore"):
        out = np.where(x == 0.0, 0.0, factor * x)
    return _finite_error(np.asarray(out, dtype=np.float64), names)


def _finite_error(e: FloatArray, names: str) -> FloatArray:
    """``e``, or a `NonFiniteError` naming ``names`` if finite inputs took it beyond float range."""
    if not np.isfinite(e).all():
        raise NonFiniteError(
            f"{names}: the error they give is beyond float range (a motion too large or a gain too small)"
        )
    return e


def _whole_number(value: object, name: str, what: str) -> int:
    """``value`` as an int >= 1 (a whole number, not a bool), or a `RangeError` naming it."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer, float, np.floating)):
        raise RangeError(f"{name}: expected {what} >= 1, got {value!r}")
    if not math.isfinite(float(value)) or int(value) != value or value < 1:
        raise RangeError(f"{name}: expected {what} >= 1, got {value!r}")
    return int(value)


def _ndim(value: ArrayLike, name: str) -> int:
    """The number of dimensions of an array-like, or a `ShapeError` naming it (a ragged list)."""
    try:
        return int(np.ndim(value))
    except (TypeError, ValueError) as exc:
        raise ShapeError(f"{name}: expected a rectangular array of numbers, got {value!r}") from exc


def _per_period(value: ArrayLike, name: str, units: str, choices: tuple[str, str], period: float) -> FloatArray:
    """``value`` (any shape) in px per period (``choices[1]``) from per second (``choices[0]``)."""
    try:
        raw = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError) as exc:
        raise ShapeError(f"{name}: expected a number or an array of numbers [{units}], got {value!r}") from exc
    arr = as_float_array(raw, name, raw.shape, units=units)
    if units == choices[0]:
        try:
            factor = period ** (1 + choices[0].count("²"))
        except OverflowError as exc:
            raise NonFiniteError(f"dt: a period of {period} s takes {name} [{units}] beyond float range") from exc
        with np.errstate(over="ignore"):
            out = np.asarray(arr * factor)
        if not np.isfinite(out).all():
            raise NonFiniteError(f"{name}: {name} [{units}] times a period of {period} s is beyond float range")
        return out
    if units == choices[1]:
        return arr
    raise RangeError(f"units: expected {choices[0]!r} or {choices[1]!r}, got {units!r}")


class TrackingPrediction(NamedTuple):
    """Predicted error trace, from `predicted_tracking_error`.

    Attributes
    ----------
    t : ndarray
        ``(N,)`` sampling instants ``k·ΔT`` [s].
    e : ndarray
        ``(N,)`` or ``(N, m)`` predicted error ``e[k]`` at each sample [px].
    e_ss : ndarray
        ``(N,)`` or ``(N, m)`` quasi-static prediction ``w[k]/λ`` [px]: the error the loop would settle
        to if the marker kept the motion of period ``k``; NaN if the loop is unstable.
    """

    t: FloatArray
    e: FloatArray
    e_ss: FloatArray


def _motion(w: ArrayLike) -> FloatArray:
    """``w`` checked: (N,) or (N, m) finite px per period, N >= 1."""
    ndim = _ndim(w, "w")
    if ndim not in (1, 2):
        raise ShapeError(f"w: expected (N,) or (N, m) image motions [px per period], got {ndim} dimensions")
    shape: tuple[None, ...] = (None,) if ndim == 1 else (None, None)
    motion = as_float_array(w, "w", shape, units="px per period")
    if motion.shape[0] == 0:
        raise ShapeError("w: expected at least one period of motion, got shape (0, ...)")
    return motion


def predicted_tracking_error(w: ArrayLike, gain: float, dt: float, *, tau: float = 0.0) -> TrackingPrediction:
    """Simulate the linear loop's error for a per-period marker image motion ``w``.

    Runs `control.forced_response` of `loop_system` from rest, one
    column of ``w`` at a time, so the result can be compared step by step with a
    simulated or measured error trace.

    Parameters
    ----------
    w
        Marker image motion per period [px], shape (N,) or (N, m) for m feature
        coordinates, N >= 1.  ``w[k]`` is the change of ``e`` caused by the marker
        over the period ending at sample ``k``; put an initial error into ``w[0]``.
    gain
        Loop gain ``λ`` > 0 (dimensionless).
    dt
        Control period ``ΔT`` [s], > 0.
    tau
        Compute time ``τ`` [s], ``0 <= tau < dt``.  Use ``tau=0`` to model
        qpservo's simulation, which completes each step within the period.

    Returns
    -------
    TrackingPrediction
        ``t`` (N,) [s], ``e`` and ``e_ss`` shaped like ``w`` [px].

    Raises
    ------
    ShapeError
        If ``w`` is not 1-D or 2-D, or is empty.
    RangeError
        If ``gain <= 0``.
    NonFiniteError
        If ``w`` or a scalar argument holds NaN or inf.
    TimingError
        If ``dt <= 0``, ``tau < 0`` or ``tau >= dt``.
    """
    import control

    motion = _motion(w)
    loop = loop_system(gain, dt, tau=tau)
    lam = _check_gain(gain)
    period, latency = _check_timing(dt, tau)
    n = motion.shape[0]
    t = period * np.arange(n, dtype=np.float64)
    columns = motion.reshape(n, -1)
    e = np.empty_like(columns)
    for j in range(columns.shape[1]):
        if n == 1:  # forced_response needs two time points; e[0] = D·w[0] = w[0] from rest
            e[0, j] = columns[0, j]
            continue
        response = control.forced_response(loop, timepts=t, inputs=columns[:, j])
        e[:, j] = np.asarray(response.outputs, dtype=np.float64).reshape(n)
    trace: FloatArray = e.reshape(motion.shape)
    e_ss = motion / lam if _is_stable(lam, latency / period) else np.full_like(motion, np.nan)
    return TrackingPrediction(t=t, e=trace, e_ss=e_ss)


# ----------------------------------------------------------------------------- segments


class VelocitySegments(NamedTuple):
    """Runs of constant per-step displacement, from `constant_velocity_segments`.

    Attributes
    ----------
    start : ndarray of int
        ``(S,)`` first step index of each run (inclusive).
    stop : ndarray of int
        ``(S,)`` one past the last step index of each run.
    displacement : ndarray
        ``(S,)`` or ``(S, m)`` mean per-step displacement over each run [px per step].
    """

    start: NDArray[np.intp]
    stop: NDArray[np.intp]
    displacement: FloatArray


def constant_velocity_segments(
    displacement: ArrayLike,
    *,
    atol: float = 1e-6,
    rtol: float = 0.0,
    min_length: int = 1,
) -> VelocitySegments:
    """Split a per-step image motion sequence into runs where it is constant to a tolerance.

    Step ``j`` extends the current run (started at step ``i``) while every
    component satisfies ``|d[j] − d[i]| <= atol + rtol·|d[i]|``, so the values in
    a run stay within that tolerance of its first value (no slow drift chaining).
    With ``λ = 1`` and ``τ = 0`` the predicted error equals ``w`` itself, so each
    run is one flat side of the "rectangular" error trace of the 2016 report.

    Parameters
    ----------
    displacement
        Per-step image displacement [px], shape (N,) or (N, m).
    atol
        Absolute tolerance [px].  A marker that also moves in depth changes its
        image speed slowly: raise ``atol`` or set ``rtol`` for such runs.
    rtol
        Relative tolerance (dimensionless).
    min_length
        Runs shorter than this many steps are dropped (``1`` keeps a full partition).

    Returns
    -------
    VelocitySegments
        ``start``, ``stop`` (S,) and the mean ``displacement`` of each run.

    Raises
    ------
    ShapeError
        If ``displacement`` is not 1-D or 2-D, a tolerance is negative or
        ``min_length < 1``.
    NonFiniteError
        If ``displacement`` or a tolerance holds NaN or inf.
    """
    shape: tuple[None, ...] = (None,) if _ndim(displacement, "displacement") == 1 else (None, None)
    d = as_float_array(displacement, "displacement", shape, units="px per step")
    a_tol = as_finite_float(atol, "atol", units="px")
    r_tol = as_finite_float(rtol, "rtol")
    if a_tol < 0.0 or r_tol < 0.0:
        raise RangeError(f"atol, rtol: expected tolerances >= 0, got atol={a_tol}, rtol={r_tol}")
    _whole_number(min_length, "min_length", "a whole number of steps")
    rows = d if d.ndim == 2 else d[:, None]
    starts: list[int] = []
    stops: list[int] = []
    i = 0
    n = rows.shape[0]
    while i < n:
        anchor = rows[i]
        bound = a_tol + r_tol * np.abs(anchor)
        j = i + 1
        while j < n and bool(np.all(np.abs(rows[j] - anchor) <= bound)):
            j += 1
        if j - i >= min_length:
            starts.append(i)
            stops.append(j)
        i = j
    means = [d[s:e].mean(axis=0) for s, e in zip(starts, stops, strict=True)]
    value_shape = (0, *d.shape[1:])
    values = np.array(means, dtype=np.float64) if means else np.zeros(value_shape)
    return VelocitySegments(
        start=np.array(starts, dtype=np.intp),
        stop=np.array(stops, dtype=np.intp),
        displacement=values,
    )


# ----------------------------------------------------------------------------- feed-forward

#: A target-motion estimate of `qpservo.estimation`, or its name (with the default noises).
EstimatorLike: TypeAlias = Literal["finite_difference", "kalman"] | FiniteDifference | ConstantVelocityKalman

#: `ConstantVelocityKalman`'s start covariance of the velocity [px²/period²] (its ``_start``).
_KALMAN_START_VELOCITY_VARIANCE = 1e4
#: Scan points of the feed-forward gain scan over (0, 10] (step 0.005: the ranges are narrower).
_FF_SCAN_POINTS = 2001


class EstimatorGains(NamedTuple):
    """Steady-state gains of a target-motion estimate written as an α–β filter (per period).

    Attributes
    ----------
    alpha : float
        Position gain ``α`` (dimensionless): the share of an innovation added to the position.
    beta : float
        Velocity gain ``β`` [1/period]: the share of an innovation added to the predicted motion.
    """

    alpha: float
    beta: float


class _Loop(NamedTuple):
    """The checked parameters of a loop with feed-forward."""

    gain: float
    delta: float
    alpha: float
    beta: float
    noise: tuple[float, float] | None  # the Kalman filter's (q, r); None for the finite difference


def kalman_gains(
    process_noise: float = 1.0,
    measurement_noise: float = 0.5,
    *,
    method: Literal["closed", "riccati"] = "closed",
) -> EstimatorGains:
    """Steady-state gains of `ConstantVelocityKalman` (its constant-velocity model per channel).

    The model, per point and axis, in periods: ``x = (m, u)`` (pixel, image velocity),
    ``x_{k+1} = F x_k + Γ a_k`` with ``F = [[1, 1], [0, 1]]``, ``Γ = [1/2, 1]``, a white
    acceleration of standard deviation ``q`` (``Q = q²ΓΓᵀ``), and ``m`` measured with noise ``r``.
    The gains depend on the tracking index ``Λ = q/r`` only (Kalata 1984):

        α = −(Λ² + 8Λ − (Λ + 4)·√(Λ² + 8Λ)) / 8,     β = (Λ² + 4Λ − Λ·√(Λ² + 8Λ)) / 4,

    with ``β²/(1 − α) = Λ²``; ``α → 1``, ``β → 2`` as ``Λ → ∞``.  The defaults are the
    estimator's (``Λ = 2``: ``α ≈ 0.854``, ``β ≈ 0.764``). They are evaluated as
    ``α = 2s/(Λ + 4 + s)``, ``β = 4Λ/(Λ + 4 + s)`` with ``s = √Λ·√(Λ + 8)`` (the same values, without
    the cancellation that made the formulas above lose every digit from ``Λ ≈ 1e7`` on).

    Parameters
    ----------
    process_noise
        ``q``, standard deviation of the target's image acceleration [px/period²], > 0.
    measurement_noise
        ``r``, standard deviation of a pixel measurement [px], > 0.
    method
        ``"closed"``: the formulas above.  ``"riccati"``: ``K = P Hᵀ/(H P Hᵀ + r²)`` from the prior
        covariance ``P`` of the discrete Riccati equation, solved by `control.dlqe`.

    Returns
    -------
    EstimatorGains
        ``(α, β)`` (dimensionless, 1/period).

    Raises
    ------
    RangeError
        If a noise is not > 0, their ratio ``q/r`` underflows to 0, or ``method`` is unknown.
    NonFiniteError
        If a noise is NaN or inf.
    """
    q = positive_float(process_noise, "process_noise", what="a standard deviation", units="px/period²")
    r = positive_float(measurement_noise, "measurement_noise", what="a standard deviation", units="px")
    index = q / r
    if index == 0.0:
        raise RangeError(
            f"process_noise, measurement_noise: q/r = {q:g}/{r:g} underflows to 0, gains α = β = 0 "
            "(a filter that never corrects its estimate)"
        )
    if method == "closed":
        if index == math.inf:  # q/r beyond float range: the limit
            return EstimatorGains(1.0, 2.0)
        root = math.sqrt(index) * math.sqrt(index + 8.0)
        den = index + 4.0 + root
        return EstimatorGains(2.0 * root / den, 4.0 * index / den)
    if method != "riccati":
        raise RangeError(f"method: expected 'closed' or 'riccati', got {method!r}")
    import control

    F = np.array([[1.0, 1.0], [0.0, 1.0]])
    G = np.array([[0.5], [1.0]])
    H = np.array([[1.0, 0.0]])
    try:
        _, P, _ = control.dlqe(F, G, H, np.array([[q * q]]), np.array([[r * r]]))
    except (np.linalg.LinAlgError, ValueError, ArithmeticError) as exc:
        raise RangeError(
            f"process_noise, measurement_noise: the Riccati solve failed for q/r = {q / r:.3g} "
            f"({type(exc).__name__}); method='closed' gives the gains at any ratio"
        ) from exc
    prior = np.asarray(P, dtype=np.float64)
    K = prior[:, 0] / (prior[0, 0] + r * r)
    return EstimatorGains(float(K[0]), float(K[1]))


def _noise(estimator: EstimatorLike) -> tuple[float, float] | None:
    """The Kalman filter's ``(q, r)``, or None for the finite difference."""
    if isinstance(estimator, FiniteDifference) or (isinstance(estimator, str) and estimator == "finite_difference"):
        return None
    if isinstance(estimator, ConstantVelocityKalman):
        return estimator.process_noise, estimator.measurement_noise
    if isinstance(estimator, str) and estimator == "kalman":
        default = ConstantVelocityKalman()
        return default.process_noise, default.measurement_noise
    raise RangeError(
        "estimator: expected 'finite_difference', 'kalman', a FiniteDifference or a ConstantVelocityKalman, "
        f"got {estimator!r}"
    )


def estimator_gains(estimator: EstimatorLike = "kalman") -> EstimatorGains:
    """The steady-state α–β gains of a target-motion estimate.

    Parameters
    ----------
    estimator
        ``"finite_difference"`` or a `FiniteDifference` (``α = β = 1``), ``"kalman"`` (a
        `ConstantVelocityKalman` with its default noises) or a `ConstantVelocityKalman`, whose
        noises give the gains (`kalman_gains`).

    Returns
    -------
    EstimatorGains
        ``(α, β)`` (dimensionless, 1/period).

    Raises
    ------
    RangeError
        If ``estimator`` is none of these.
    """
    noise = _noise(estimator)
    return EstimatorGains(1.0, 1.0) if noise is None else kalman_gains(*noise)


def _loop(gain: float, dt: float, tau: float, estimator: EstimatorLike) -> tuple[_Loop, float]:
    """The checked loop and the period [s]."""
    lam = _check_gain(gain)
    period, latency = _check_timing(dt, tau)
    noise = _noise(estimator)
    alpha, beta = (1.0, 1.0) if noise is None else kalman_gains(*noise)
    return _Loop(lam, latency / period, alpha, beta, noise), period


def estimator_system(dt: float, *, estimator: EstimatorLike = "kalman") -> control.TransferFunction:
    """The steady-state estimate as a filter: unexplained motion ``w̃`` in, predicted motion ``ŵ`` out.

    ``G(z) = βz² / (z² + (α + β − 2)·z + (1 − α))``, ``G(1) = 1`` (a constant motion is predicted
    exactly); ``ŵ_k``, computed at sample ``k``, predicts the motion over the next period.
    ``G = 1`` for the finite difference.

    Parameters
    ----------
    dt
        Control period ``ΔT`` [s], > 0; the system's sampling time.
    estimator
        The estimate (`estimator_gains`).

    Returns
    -------
    control.TransferFunction
        SISO, ``dt=ΔT``, input ``w̃`` [px per period], output ``ŵ`` [px per period].

    Raises
    ------
    TimingError
        If ``dt <= 0``.
    RangeError
        If ``estimator`` is unknown.
    """
    import control

    loop, period = _loop(1.0, dt, 0.0, estimator)
    return control.tf([loop.beta, 0.0, 0.0], _ff_d(loop), dt=period, inputs="w_unexplained", outputs="w_predicted")


def _ff_d(loop: _Loop) -> FloatArray:
    """``D(z) = z² + (α + β − 2)z + (1 − α)``, highest power first."""
    return np.array([1.0, loop.alpha + loop.beta - 2.0, 1.0 - loop.alpha])


def _ff_polynomials(loop: _Loop) -> tuple[FloatArray, FloatArray, FloatArray]:
    """``(A, B, N)``, highest power first, with ``χ = A + λB`` and ``H = N/χ``, common factors z removed."""
    d, beta = loop.delta, loop.beta
    D = _ff_d(loop)
    c = np.array([1.0 - d, d])
    inner = D - d * beta * np.array([0.0, 1.0, -1.0])  # D(z) − δβ(z − 1)
    A = np.asarray(np.polymul([1.0, -1.0, 0.0], inner), dtype=np.float64)  # z(z − 1)·inner, degree 4
    B: FloatArray = np.concatenate([[0.0], np.polymul(c, D)])  # c(z)·D(z), degree 3, padded to 5 coefficients
    N: FloatArray = np.concatenate([D - np.array([0.0, beta, 0.0]), [0.0, 0.0]])  # z²·(D(z) − βz)
    strip = min(_trailing_zeros(A), _trailing_zeros(B), _trailing_zeros(N))
    end = A.size - strip
    return A[:end], B[:end], N[:end]


def _trailing_zeros(p: FloatArray) -> int:
    nonzero = np.flatnonzero(p)
    return int(p.size - 1 - nonzero[-1]) if nonzero.size else int(p.size)


def feedforward_characteristic_polynomial(
    gain: float, dt: float, *, tau: float = 0.0, estimator: EstimatorLike = "kalman"
) -> FloatArray:
    """Coefficients of the characteristic polynomial of the loop with feed-forward, highest power first.

    ``χ(z) = z(z − 1)·(D(z) − δβ·(z − 1)) + λ·((1 − δ)·z + δ)·D(z)`` with
    ``D(z) = z² + (α + β − 2)·z + (1 − α)`` (module docstring), divided by the highest power of
    ``z`` that divides it for every ``λ``.  For the finite difference it is the cubic
    ``z³ − (1 + δ − λ(1 − δ))·z² + δ(2 + λ)·z − δ`` (``z − (1 − λ)`` for ``δ = 0``).

    Parameters
    ----------
    gain
        Loop gain ``λ`` > 0 (dimensionless).
    dt
        Control period ``ΔT`` [s], > 0.
    tau
        Compute time ``τ`` [s], ``0 <= tau < dt`` (``δ = τ/ΔT``; ``tau=0`` for qpservo's simulation).
    estimator
        The estimate (`estimator_gains`).

    Returns
    -------
    coefficients : ndarray
        ``(n + 1,)`` monic: ``n = 4`` for the Kalman filter (3 for ``δ = 0``), 3 for the finite
        difference (1 for ``δ = 0``).
    """
    loop, _ = _loop(gain, dt, tau, estimator)
    A, B, _ = _ff_polynomials(loop)
    return np.asarray(A + loop.gain * B)


def _ff_matrices(loop: _Loop, gains: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """``(A, B, C, D)`` of the 5-state loop for each gain: A (G, 5, 5), B (G, 5, 1), C (1, 5), D (1, 1).

    State ``x_k = [e_{k−1}, u_{k−1}, u_{k−2}, r_{k−1}, ŵ_{k−1}]``; input ``w_k``; output ``e_k``.
    """
    d, alpha, beta = loop.delta, loop.alpha, loop.beta
    # Each quantity of period k as a row over [x_k, w_k].
    e = np.array([1.0, -(1.0 - d), -d, 0.0, 0.0, 1.0])  # e_k = e_{k−1} − (1 − δ)u_{k−1} − δu_{k−2} + w_k
    nu = np.array([0.0, d, -d, -1.0, -1.0, 1.0])  # ν_k = w_k + δ(u_{k−1} − u_{k−2}) − r_{k−1} − ŵ_{k−1}
    w_hat = np.array([0.0, 0.0, 0.0, 0.0, 1.0, 0.0]) + beta * nu  # ŵ_k = ŵ_{k−1} + βν_k
    u_prev = np.array([0.0, 1.0, 0.0, 0.0, 0.0, 0.0])
    rows = np.stack([e, w_hat, u_prev, -(1.0 - alpha) * nu, w_hat])  # u_k = λe_k + ŵ_k: λ added below
    M = np.repeat(rows[None], gains.size, axis=0)
    M[:, 1, :] += gains[:, None] * e
    return M[:, :, :5], M[:, :, 5:], e[None, :5].copy(), np.ones((1, 1))


def feedforward_loop_system(
    gain: float,
    dt: float,
    *,
    tau: float = 0.0,
    estimator: EstimatorLike = "kalman",
    form: Literal["ss", "tf"] = "ss",
) -> control.StateSpace | control.TransferFunction:
    """The closed loop with a target-motion estimate, from marker image motion ``w`` to error ``e``.

    The servo commands ``u_k = λ·e_k + ŵ_k``; the estimate, with its steady-state gains (an α–β
    filter, `estimator_gains`), predicts ``ŵ_k`` from the motion the servo's last command does not
    explain (module docstring).  `predicted_feedforward_error` models the estimators' start.

    Parameters
    ----------
    gain
        Loop gain ``λ`` > 0 (dimensionless).
    dt
        Control period ``ΔT`` [s], > 0; the system's sampling time.
    tau
        Compute time ``τ`` [s], ``0 <= tau < dt`` (``tau=0`` for qpservo's simulation).
    estimator
        The estimate (`estimator_gains`).
    form
        ``"ss"`` for a `control.StateSpace`, ``"tf"`` for a `control.TransferFunction` (from the
        closed-form polynomials).

    Returns
    -------
    control.StateSpace or control.TransferFunction
        SISO, ``dt=ΔT``, input ``w`` [px per period], output ``e`` [px].  State space: 5 states
        ``x_k = [e_{k−1}, u_{k−1}, u_{k−2}, r_{k−1}, ŵ_{k−1}]`` [px] (the last error, the last two
        commands, the filter's position offset and prediction); ``det(zI − A) = z^j·χ(z)``: states
        that play no part (``u_{k−2}`` for ``δ = 0``, ``r`` for the finite difference) add poles at
        0.  Transfer function: ``z²·(D(z) − βz) / χ(z)`` (common factors ``z`` removed).

    Raises
    ------
    TimingError
        If ``dt <= 0``, ``tau < 0`` or ``tau >= dt``.
    RangeError
        If ``gain <= 0``, or ``estimator`` or ``form`` is unknown.
    NonFiniteError
        If an argument is NaN or inf.
    """
    import control

    loop, period = _loop(gain, dt, tau, estimator)
    if form == "ss":
        A, B, C, D = _ff_matrices(loop, np.array([loop.gain]))
        return control.ss(A[0], B[0], C, D, dt=period, inputs="w", outputs="e")
    if form == "tf":
        a, b, num = _ff_polynomials(loop)
        return control.tf(num, a + loop.gain * b, dt=period, inputs="w", outputs="e")
    raise RangeError(f"form: expected 'ss' or 'tf', got {form!r}")


def feedforward_loop_poles(
    gain: float, dt: float, *, tau: float = 0.0, estimator: EstimatorLike = "kalman"
) -> ComplexArray:
    """Poles of the loop with feed-forward (the roots of its characteristic polynomial), by python-control.

    Parameters
    ----------
    gain
        Loop gain ``λ`` > 0 (dimensionless).
    dt
        Control period ``ΔT`` [s], > 0.
    tau
        Compute time ``τ`` [s], ``0 <= tau < dt``.
    estimator
        The estimate (`estimator_gains`).

    Returns
    -------
    poles : ndarray of complex
        ``(n,)`` the roots of `feedforward_characteristic_polynomial`, by decreasing modulus; the loop
        is stable iff all ``|z| < 1``.
    """
    import control

    return _by_modulus(control.poles(feedforward_loop_system(gain, dt, tau=tau, estimator=estimator, form="tf")))


# ----------------------------------------------------------------------------- feed-forward stability


def _ff_max_gain(loop: _Loop, tol: float = 1e-12) -> float:
    d = loop.delta
    if d == 0.0:
        return 2.0  # χ = z^j·D(z)·(z − 1 + λ), D's roots inside the unit circle
    if loop.noise is None:
        return min((2.0 + 4.0 * d) / (1.0 - 2.0 * d) if d < 0.5 else float("inf"), (1.0 - d) / (d * (2.0 - d)))

    def radius(gains: FloatArray) -> FloatArray:
        return np.abs(np.linalg.eigvals(_ff_matrices(loop, gains)[0])).max(axis=-1)

    return _first_unstable_gain(radius, tol, _FF_SCAN_POINTS)


def feedforward_max_stable_gain(delta: float, *, estimator: EstimatorLike = "kalman", tol: float = 1e-12) -> float:
    """Largest loop gain ``λ`` for which the loop with feed-forward is stable, against ``δ = τ/ΔT``.

    With ``δ = 0`` (qpservo's simulation) the estimate leaves the range unchanged: ``λ_max = 2``.
    With ``δ > 0``:

    * finite difference (Jury conditions on the cubic
      ``z³ − (1 + δ − λ(1 − δ))·z² + δ(2 + λ)·z − δ``)::

          λ_max = min((2 + 4δ)/(1 − 2δ), (1 − δ)/(δ(2 − δ)))

      (the first only for ``δ < 1/2``: a real pole through ``z = −1``; the second a complex pair
      through ``|z| = 1``).  They cross at ``δ ≈ 0.135``, ``λ_max ≈ 3.47``; ``λ = 1`` is unstable
      from ``δ = (3 − √5)/2 ≈ 0.38``, and ``λ_max → 0`` as ``δ → 1``;
    * Kalman filter: no closed form; the smallest gain at which a root of the quartic ``χ`` leaves
      the unit circle, found by a scan of ``λ`` over ``(0, 10]`` in steps of 0.005 (the largest
      pole modulus, eigenvalues of the state matrix) and a bisection to ``tol``.  No gain is stable
      (``λ_max = 0``) when ``δ >= α/β``: the filter's own loop through the mistaken motion
      ``δ·(u_{k−1} − u_{k−2})`` is then unstable.  With the default noises ``α/β ≈ 1.12``.

    Without the mismatch (a servo that took ``(1 − δ)·u_{k−1} + δ·u_{k−2}`` as its own motion) the
    estimate would stay outside the loop and ``λ_max`` would be `max_stable_gain`.

    Parameters
    ----------
    delta
        Delay fraction ``τ/ΔT`` in ``[0, 1)`` (dimensionless).
    estimator
        The estimate (`estimator_gains`).
    tol
        Bisection tolerance on ``λ`` (Kalman filter, ``δ > 0``).

    Returns
    -------
    float
        ``λ_max`` (dimensionless): stable for ``0 < λ < λ_max``; 0 if no gain is stable.

    Raises
    ------
    TimingError
        If ``delta`` is outside ``[0, 1)``.
    RangeError
        If ``estimator`` is unknown.
    NonFiniteError
        If ``delta`` is NaN or inf.
    """
    d = _check_delta(delta)
    loop, _ = _loop(1.0, 1.0, d, estimator)
    return _ff_max_gain(loop, _check_tol(tol))


def feedforward_stable_gain_table(
    delta: ArrayLike | None = None, *, num: int = 101, estimator: EstimatorLike = "kalman"
) -> tuple[FloatArray, FloatArray]:
    """Tabulate `feedforward_max_stable_gain` against the delay fraction ``τ/ΔT``.

    Parameters
    ----------
    delta
        Delay fractions, shape (M,), each in ``[0, 1)``.  Default: ``num`` evenly spaced values
        ``0, 1/num, ..., (num − 1)/num``.
    num
        Number of default delay fractions (ignored if ``delta`` is given), >= 1.
    estimator
        The estimate (`estimator_gains`).

    Returns
    -------
    delta : ndarray
        ``(M,)`` delay fractions ``τ/ΔT`` (dimensionless).
    gain_max : ndarray
        ``(M,)`` ``λ_max`` for each (dimensionless; 0 where no gain is stable).
    """
    deltas = _delta_grid(delta, num)
    return deltas, np.array([feedforward_max_stable_gain(float(d), estimator=estimator) for d in deltas])


# ----------------------------------------------------------------------------- feed-forward errors


def feedforward_steady_state_error(
    image_acceleration: ArrayLike,
    gain: float,
    dt: float,
    *,
    tau: float = 0.0,
    estimator: EstimatorLike = "kalman",
    units: Literal["px/s²", "px/period²"] = "px/s²",
) -> FloatArray:
    """Steady error of the loop with feed-forward while the marker's image motion ramps: ``(α/β)·a/λ``.

    A marker at constant image velocity (``w`` constant) leaves no steady error (``H(1) = 0``),
    where the loop without feed-forward keeps ``w/λ`` (`steady_state_error`).  A ramp of ``w``
    (``w_k = w_0 + a·k``: a constant image acceleration ``a`` [px/period²], the position a
    parabola) leaves, by the final value theorem, ``e_ss = (α/β)·a/λ`` for every stable ``δ``:
    ``a/λ`` with the finite difference (its prediction is one period old), ``≈ 1.12·a/λ`` with the
    default Kalman filter (its velocity lags more).  Without feed-forward the error grows without
    bound under a ramp.

    Parameters
    ----------
    image_acceleration
        Constant change of ``w`` per period (``w_k − w_{k−1}``), any shape: px/s²
        (``units="px/s²"``, converted with ``a = acceleration·ΔT²``) or px/period².  Same sign
        convention as ``w``.
    gain
        Loop gain ``λ`` > 0 (dimensionless).
    dt
        Control period ``ΔT`` [s], > 0.
    tau
        Compute time ``τ`` [s], ``0 <= tau < dt``; only decides stability.
    estimator
        The estimate (`estimator_gains`).
    units
        Units of ``image_acceleration``.

    Returns
    -------
    e_ss : ndarray
        The steady error [px], shaped like ``image_acceleration``; NaN everywhere if the loop is not
        asymptotically stable (``λ >= feedforward_max_stable_gain(τ/ΔT)``).

    Raises
    ------
    TimingError
        If ``dt <= 0``, ``tau < 0`` or ``tau >= dt``.
    RangeError
        If ``gain <= 0``, or ``estimator`` or ``units`` is unknown.
    NonFiniteError
        If an argument is NaN or inf.
    """
    loop, period = _loop(gain, dt, tau, estimator)
    a = _per_period(image_acceleration, "image_acceleration", units, ("px/s²", "px/period²"), period)
    factor = _ramp_factor(loop)
    if math.isnan(factor):  # an unstable loop: no steady state
        return np.full_like(a, np.nan)
    return _scaled(factor, a, "image_acceleration, gain")


def _ramp_factor(loop: _Loop) -> float:
    """``α/(βλ)``, or NaN for an unstable loop."""
    return loop.alpha / (loop.beta * loop.gain) if loop.gain < _ff_max_gain(loop) else float("nan")


def _start_gains(loop: _Loop, n: int) -> FloatArray:
    """``(n, 2)`` the estimate's gains ``(α_k, β_k)`` when it starts at sample 0 (row 0 unused).

    The finite difference has its gains from its first difference on; a `ConstantVelocityKalman`
    starts from the covariance ``diag(r², 10⁴)`` and runs its Riccati recursion.
    """
    if loop.noise is None:
        return np.ones((n, 2))
    q, r = loop.noise
    F = np.array([[1.0, 1.0], [0.0, 1.0]])
    Q = q * q * np.array([[0.25, 0.5], [0.5, 1.0]])
    P = np.diag([r * r, _KALMAN_START_VELOCITY_VARIANCE])
    gains = np.full((n, 2), np.nan)
    for k in range(1, n):
        prior = F @ P @ F.T + Q
        K = prior[:, 0] / (prior[0, 0] + r * r)
        P = prior - np.outer(K, prior[0, :])
        gains[k] = K
    return gains


def predicted_feedforward_error(
    w: ArrayLike, gain: float, dt: float, *, tau: float = 0.0, estimator: EstimatorLike = "kalman"
) -> TrackingPrediction:
    """The linear loop's error with a target-motion estimate, for a per-period marker image motion ``w``.

    A direct recursion of the loop (module docstring) with the estimate started as qpservo's are at
    sample 0: no prediction there (so ``w[0]`` is an initial error, not a motion), a prediction from
    sample 1 on, with the Kalman filter's time-varying gains from its start covariance
    ``diag(r², 10⁴)``.  The estimators' restarts (a lost point, a jump) are not modelled.

    Parameters
    ----------
    w
        Marker image motion per period [px], shape (N,) or (N, m), N >= 1, as in
        `predicted_tracking_error` (an initial error goes into ``w[0]``).
    gain
        Loop gain ``λ`` > 0 (dimensionless).
    dt
        Control period ``ΔT`` [s], > 0.
    tau
        Compute time ``τ`` [s], ``0 <= tau < dt`` (``tau=0`` models qpservo's simulation).
    estimator
        The estimate (`estimator_gains`).

    Returns
    -------
    TrackingPrediction
        ``t`` (N,) [s]; ``e`` shaped like ``w`` [px]; ``e_ss`` shaped like ``w`` [px]: the
        quasi-static ramp error ``(α/β)·(w[k] − w[k−1])/λ`` of `feedforward_steady_state_error`
        (0 at ``k = 0`` and ``k = 1``: ``w[0]`` is an initial error, not a motion), NaN if the loop
        is unstable.

    Raises
    ------
    ShapeError
        If ``w`` is not 1-D or 2-D, or is empty.
    RangeError
        If ``gain <= 0``, or ``estimator`` is unknown.
    NonFiniteError
        If ``w`` or a scalar argument holds NaN or inf.
    TimingError
        If ``dt <= 0``, ``tau < 0`` or ``tau >= dt``.
    """
    motion = _motion(w)
    loop, period = _loop(gain, dt, tau, estimator)
    n = motion.shape[0]
    columns = motion.reshape(n, -1)
    gains = _start_gains(loop, n)
    lam, d = loop.gain, loop.delta
    e = np.empty_like(columns)
    e_prev, u1, u2, r, v = (np.zeros(columns.shape[1]) for _ in range(5))
    for k in range(n):
        e_k = e_prev - (1.0 - d) * u1 - d * u2 + columns[k]
        if k > 0:
            nu = columns[k] + d * (u1 - u2) - r - v
            r = -(1.0 - gains[k, 0]) * nu
            v = v + gains[k, 1] * nu
        e[k] = e_k
        e_prev, u2, u1 = e_k, u1, lam * e_k + v
    change = np.diff(motion, axis=0, prepend=motion[:1])
    change[:2] = 0.0  # w[0] is an initial error: the first change of motion is w[2] − w[1]
    t = period * np.arange(n, dtype=np.float64)
    factor = _ramp_factor(loop)
    e_ss = np.full_like(change, np.nan) if math.isnan(factor) else _scaled(factor, change, "w, gain")
    return TrackingPrediction(t=t, e=e.reshape(motion.shape), e_ss=e_ss)
