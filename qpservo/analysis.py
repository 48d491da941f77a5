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

``import control`` happens inside the functions that need it, so importing
this module stays cheap.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Literal, NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ._validation import FloatArray, as_finite_float, as_float_array, positive_float
from .bounds import motion_time
from .errors import RangeError, ShapeError, TimingError

if TYPE_CHECKING:
    import control

__all__ = [
    "TrackingPrediction",
    "VelocitySegments",
    "characteristic_polynomial",
    "constant_velocity_segments",
    "delay_fraction",
    "loop_poles",
    "loop_system",
    "max_stable_gain",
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
    ShapeError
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

    poles = np.asarray(control.poles(loop_system(gain, dt, tau=tau)), dtype=np.complex128)
    return poles[np.argsort(-np.abs(poles), kind="stable")]


# ----------------------------------------------------------------------------- stability


def _spectral_radius(gains: FloatArray, delta: float) -> FloatArray:
    """Largest pole modulus for each gain, from the eigenvalues of ``A``, shape (G,)."""
    return np.abs(np.linalg.eigvals(_a_matrices(gains, delta))).max(axis=-1)


def _max_stable_gain_numeric(delta: float, tol: float) -> float:
    gains = np.linspace(0.0, _SCAN_GAIN_CEILING, _SCAN_POINTS)[1:]
    unstable = np.flatnonzero(_spectral_radius(gains, delta) >= 1.0)
    if unstable.size == 0:
        return float("inf")
    i = int(unstable[0])
    lo = 0.0 if i == 0 else float(gains[i - 1])
    hi = float(gains[i])
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        if _spectral_radius(np.array([mid]), delta)[0] < 1.0:
            lo = mid
        else:
            hi = mid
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
        Bisection tolerance on ``λ`` for ``method="numeric"``.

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
        return _max_stable_gain_numeric(d, tol)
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
    if delta is None:
        if int(num) != num or num < 1:
            raise RangeError(f"num: expected a whole number >= 1 of table rows, got {num!r}")
        deltas = np.arange(int(num)) / float(num)
    else:
        deltas = as_float_array(delta, "delta", (None,))
    gains = np.array([max_stable_gain(float(d), method=method) for d in deltas])
    return deltas, gains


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
    """
    lam = _check_gain(gain)
    period, latency = _check_timing(dt, tau)
    speed = np.asarray(image_speed, dtype=np.float64)
    speed = as_float_array(speed, "image_speed", speed.shape, units=units)
    if units == "px/s":
        w = speed * period
    elif units == "px/period":
        w = speed
    else:
        raise RangeError(f"units: expected 'px/s' or 'px/period', got {units!r}")
    if not _is_stable(lam, latency / period):
        return np.full_like(w, np.nan)
    return w / lam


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
        If ``w`` is not 1-D or 2-D, or is empty, or ``gain <= 0``.
    NonFiniteError
        If ``w`` or a scalar argument holds NaN or inf.
    TimingError
        If ``dt <= 0``, ``tau < 0`` or ``tau >= dt``.
    """
    import control

    shape: tuple[None, ...] = (None,) if np.ndim(w) == 1 else (None, None)
    motion = as_float_array(w, "w", shape, units="px per period")
    if motion.shape[0] == 0:
        raise ShapeError("w: expected at least one period of motion, got shape (0, ...)")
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
    shape: tuple[None, ...] = (None,) if np.ndim(displacement) == 1 else (None, None)
    d = as_float_array(displacement, "displacement", shape, units="px per step")
    a_tol = as_finite_float(atol, "atol", units="px")
    r_tol = as_finite_float(rtol, "rtol")
    if a_tol < 0.0 or r_tol < 0.0:
        raise RangeError(f"atol, rtol: expected tolerances >= 0, got atol={a_tol}, rtol={r_tol}")
    if int(min_length) != min_length or min_length < 1:
        raise RangeError(f"min_length: expected a whole number of steps >= 1, got {min_length!r}")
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
