"""The 2016 baseline: the least-norm (pseudo-inverse) step, saturated after the fact.

``dq = Zᵀ (Z Zᵀ)⁻¹ dU``, then, because the step ignores the robot's limits, it is cut back to the
velocity box ``±v_max (dt − tau)``: ``"scale"`` divides the whole step by its largest
``|dq_i| / (v_max,i (dt − tau))`` when that exceeds 1 (it keeps the direction), ``"clip"`` clips
each joint on its own (what the 2016 code did: its report says it "simply saturates"), ``"none"``
leaves it alone.

With ``acceleration=True`` (the fair baseline under acceleration limits, ``pinv-scale-acc``) the box
is the velocity box intersected with the acceleration box around the previous velocity
(``Bounds.acceleration_lb/ub``; acceleration wins where they do not meet), and ``"scale"`` shrinks
the *change* from the previous velocity, ``dq − dq_prev`` with ``dq_prev = v_prev (dt − tau)``
(``Bounds.previous``), by the one factor that brings the step inside that box: it keeps the
direction of the velocity change, and its output satisfies both the velocity and the acceleration
limits.

The baselines know nothing else: position limits, rows (``constraints``) and terms are ignored on
purpose, and a run counts what they break.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from typing import Literal

import numpy as np

from .._validation import FixedSettings, FloatArray, flag, positive_float
from ..bounds import Bounds, intersect
from ..errors import RangeError
from .base import CheckedSolver, Step, StepStatus, count_active, finish_step, safe_step
from .linalg import ridge, spd_solve
from .problem import LinearInequality, QuadraticTerm

log = logging.getLogger(__name__)

__all__ = ["DampedLeastSquares", "PseudoInverse", "fallback_step", "least_norm_step", "saturate", "truncated_step"]

Saturation = Literal["scale", "clip", "none"]
_SATURATIONS = ("scale", "clip", "none")

#: Relative residual above which the normal-equations solve is replaced by an SVD solve.
_RESIDUAL_TOL = 1e-7


def least_norm_step(Z: FloatArray, dU: FloatArray, *, damping: float = 0.0) -> FloatArray:
    """The least-norm least-squares step ``Zᵀ (Z Zᵀ + damping² I)⁻¹ dU``.

    Uses the ``2N × 2N`` normal equations by Cholesky when they are well posed (fast), and an SVD
    least-squares solve (``numpy.linalg.lstsq``, the minimum-norm least-squares answer; with damping,
    a QR solve of ``[Z; λ I]``) when ``Z Zᵀ`` is singular or the solve is inaccurate, so the answer
    is sound for any ``Z`` (rank-deficient, zero).

    Parameters
    ----------
    Z
        ``(2N, n)`` image Jacobian [px/rad].
    dU
        ``(2N,)`` pixel error [px].
    damping
        Damping ``λ`` [px/rad], ``>= 0``.

    Returns
    -------
    dq : ndarray
        ``(n,)`` the step [rad], finite.
    """
    return _least_norm(Z, dU, damping)[0]


def _least_norm(Z: FloatArray, dU: FloatArray, damping: float) -> tuple[FloatArray, FloatArray | None]:
    """`least_norm_step` and, when it has it already, the residual ``Z dq − dU``."""
    m = Z.shape[0]
    G = Z.dot(Z.T)
    if damping:
        G.ravel()[:: m + 1] += damping * damping
    y = spd_solve(G, dU)
    if y is not None:
        dq = Z.T.dot(y)
        if damping:
            if math.isfinite(dq.dot(dq)):
                return dq, None
        else:
            r = Z.dot(dq)
            r -= dU
            # Accept only a solve that reproduces dU: a nearly singular Z Zᵀ fails this test, and
            # NaN or inf in dq makes the comparison false.
            if r.dot(r) <= (_RESIDUAL_TOL * _RESIDUAL_TOL) * dU.dot(dU):
                return dq, r
    if damping:
        x = ridge(Z, dU, damping * damping)
        if x is not None:
            return x, None
    return np.asarray(np.linalg.lstsq(Z, dU, rcond=None)[0], dtype=np.float64), None


def truncated_step(Z: FloatArray, dU: FloatArray, precision: float) -> FloatArray:
    """``Zᵀ (Z Zᵀ)⁺ dU`` with RobWork's truncated pseudo-inverse, as the 2016 code computed its step.

    RobWork's ``LinearAlgebra::pseudoInverse`` (default precision 1e-6) zeroes the singular values of
    ``Z Zᵀ`` below ``precision × max(rows, cols) × σ_max``. With three points the task is nearly
    singular (the marker's origin lies on the circle through the three points), and that cut drops a
    direction on every step of the 2016 runs: their steps differ from the exact least-norm step.

    Parameters
    ----------
    Z
        ``(2N, n)`` image Jacobian [px/rad], finite.
    dU
        ``(2N,)`` pixel error [px], finite.
    precision
        The relative cut, > 0.

    Returns
    -------
    dq : ndarray
        ``(n,)`` the step [rad].
    """
    G = Z.dot(Z.T)
    U, sv, Vt = np.linalg.svd(G)
    if not sv.size or not sv[0] > 0.0:
        return np.zeros(Z.shape[1])
    cut = precision * max(G.shape) * sv[0]
    inv = np.where(sv > cut, 1.0 / np.where(sv > cut, sv, 1.0), 0.0)
    return np.asarray(Z.T.dot(Vt.T.dot(inv * U.T.dot(dU))), dtype=np.float64)


def saturate(
    dq: FloatArray,
    lb: FloatArray,
    ub: FloatArray,
    method: Saturation,
    *,
    reference: FloatArray | None = None,
) -> tuple[FloatArray, bool]:
    """Saturate a step against the box ``[lb, ub]``.

    Parameters
    ----------
    dq
        ``(n,)`` step [rad].
    lb, ub
        ``(n,)`` the box [rad].
    method
        ``"scale"``: shrink ``dq − reference`` by one factor until the step is inside (keeps the
        direction); ``"clip"``: clip each joint; ``"none"``: leave it.
    reference
        ``(n,)`` the point the scaling shrinks toward [rad], inside the box (projected into it if
        not); default 0 (which the box then must contain, as the velocity box does).

    Returns
    -------
    dq
        ``(n,)`` the saturated step [rad], inside the box (except for ``"none"``).
    changed
        Whether it was changed.
    """
    if method == "none":
        return dq, False
    if method == "clip":
        out = np.minimum(np.maximum(dq, lb), ub)
        return out, bool((out != dq).any())
    # A loop over Python floats: for a handful of joints it beats numpy's per-call overhead.
    if reference is None:
        ref = None
        worst = 0.0
        for d, lo, hi in zip(dq.tolist(), lb.tolist(), ub.tolist(), strict=True):
            if d > hi:
                ratio = d / hi if hi > 0.0 else math.inf
            elif d < lo:
                ratio = d / lo if lo < 0.0 else math.inf
            else:
                continue
            if ratio > worst:
                worst = ratio
    else:
        ref = np.minimum(np.maximum(reference, lb), ub)
        worst = 0.0
        for d, lo, hi, c in zip(dq.tolist(), lb.tolist(), ub.tolist(), ref.tolist(), strict=True):
            if d > hi:
                room = hi - c
                ratio = (d - c) / room if room > 0.0 else math.inf
            elif d < lo:
                room = lo - c
                ratio = (d - c) / room if room < 0.0 else math.inf
            else:
                continue
            if ratio > worst:
                worst = ratio
    if worst <= 1.0:
        return dq, False
    if not math.isfinite(worst):
        base = np.zeros_like(dq) if ref is None else ref
        return np.minimum(np.maximum(base, lb), ub), True
    out = dq * (1.0 / worst) if ref is None else ref + (dq - ref) * (1.0 / worst)
    # Dividing can land one ulp outside the box: clip that rounding away.
    return np.minimum(np.maximum(out, lb), ub), True


class _SaturatedLeastSquares(FixedSettings, CheckedSolver):
    """A (damped) least-norm step, saturated to the box the baseline knows: the baselines' common body.

    Its settings are fixed once built (the name is made from them): build a new solver instead."""

    _settings = ("saturation", "damping", "acceleration", "truncation")
    damping: float
    saturation: Saturation
    acceleration: bool
    truncation: float | None

    def solve_trusted(
        self,
        Z: FloatArray,
        dU: FloatArray,
        bounds: Bounds,
        constraints: Sequence[LinearInequality] = (),
        terms: Sequence[QuadraticTerm] = (),
        deadline: float | None = None,
    ) -> Step:
        """``solve`` without the argument checks; rows and terms are ignored (see the module docs)."""
        t0 = time.perf_counter()
        try:
            if self.truncation is None:
                dq, residual = _least_norm(Z, dU, self.damping)
            else:
                dq, residual = truncated_step(Z, dU, self.truncation), None
        except (np.linalg.LinAlgError, ValueError, FloatingPointError) as exc:
            return _unsolvable(Z, dU, bounds, t0, f"the least-norm step failed ({type(exc).__name__}: {exc})")
        if not math.isfinite(dq.dot(dq)) and not np.isfinite(dq).all():
            why = "the least-norm step is not finite (the problem overflows float range)"
            return _unsolvable(Z, dU, bounds, t0, why)
        if self.acceleration:
            lb, ub, _ = intersect(
                bounds.acceleration_lb, bounds.acceleration_ub, bounds.velocity_lb, bounds.velocity_ub
            )
            dq, changed = saturate(dq, lb, ub, self.saturation, reference=bounds.previous)
        else:
            dq, changed = saturate(dq, bounds.velocity_lb, bounds.velocity_ub, self.saturation)
        if self.saturation == "none":
            status = StepStatus.UNBOUNDED
        else:
            status = StepStatus.SATURATED if changed else StepStatus.OPTIMAL
        if residual is None or changed:
            residual = Z.dot(dq)
            residual -= dU
        return Step(
            dq,
            status,
            time.perf_counter() - t0,
            0.5 * float(residual.dot(residual)),
            count_active(dq, bounds.lb, bounds.ub),
            changed,
        )

    def reset(self) -> None:
        """Nothing to forget: these steps have no state."""


def _unsolvable(Z: FloatArray, dU: FloatArray, bounds: Bounds, t0: float, why: str) -> Step:
    """A baseline's step when its least-norm step cannot be computed: the box point nearest zero."""
    log.warning("%s; falling back to the box point nearest zero", why)
    return finish_step(Z, dU, bounds, safe_step(bounds), StepStatus.FALLBACK, t0, fallback=True, message=why)


def _check_saturation(saturation: str) -> Saturation:
    if not isinstance(saturation, str) or saturation not in _SATURATIONS:
        raise RangeError(f"saturation: expected one of {_SATURATIONS}, got {saturation!r}")
    return saturation  # type: ignore[return-value]


class PseudoInverse(_SaturatedLeastSquares):
    """The 2016 baseline step: least-norm pseudo-inverse, then saturation.

    Parameters
    ----------
    saturation
        ``"scale"`` (scale the whole step: it keeps the direction), ``"clip"`` (clip each joint, as
        the 2016 code did) or ``"none"`` (ignore the bounds; status ``unbounded``).
    acceleration
        Saturate against the velocity and acceleration boxes, scaling the change from the previous
        velocity (``pinv-scale-acc``); default: the velocity box alone, as in 2016.
    truncation
        None (default): the exact least-norm step. A precision (RobWork's default is 1e-6): the
        2016 code's step, ``Zᵀ (Z Zᵀ)⁺ dU`` with the singular values of ``Z Zᵀ`` below
        ``truncation × max(rows, cols) × σ_max`` dropped (`truncated_step`).

    Notes
    -----
    Saturates against ``bounds.velocity_lb/velocity_ub`` (and the acceleration box) only: it does
    not know the position limits, so its steps can leave ``[bounds.lb, bounds.ub]``. The 2016
    project's own baseline was ``PseudoInverse("clip", truncation=1e-6)`` (its ``saturateDQ`` clipped
    each joint; benchmark controller ``pinv-2016``); ``"scale"`` keeps the step's direction.
    """

    def __init__(
        self, saturation: Saturation = "scale", *, acceleration: bool = False, truncation: float | None = None
    ) -> None:
        self.saturation = _check_saturation(saturation)
        self.damping = 0.0
        self.acceleration = flag(acceleration, "acceleration")
        self.truncation = None if truncation is None else positive_float(truncation, "truncation", what="a precision")
        self.name = f"pinv-{saturation}" + ("-acc" if self.acceleration else "") + ("-rw" if truncation else "")

    def __repr__(self) -> str:
        extra = ", acceleration=True" if self.acceleration else ""
        if self.truncation is not None:
            extra += f", truncation={self.truncation!r}"
        return f"PseudoInverse(saturation={self.saturation!r}{extra})"


class DampedLeastSquares(_SaturatedLeastSquares):
    """Damped least-squares step ``Zᵀ (Z Zᵀ + λ² I)⁻¹ dU``, then saturation like the baseline.

    Parameters
    ----------
    damping
        ``λ`` [px/rad], ``> 0``: directions of ``Z`` with singular value well below ``λ`` are damped.
    saturation
        As `PseudoInverse`; default ``"scale"``.
    acceleration
        As `PseudoInverse`.
    """

    def __init__(self, damping: float, *, saturation: Saturation = "scale", acceleration: bool = False) -> None:
        lam = positive_float(damping, "damping", what="a damping", units="px/rad")
        self.saturation = _check_saturation(saturation)
        self.damping = lam
        self.acceleration = flag(acceleration, "acceleration")
        self.truncation = None
        self.name = "dls" + ("-acc" if self.acceleration else "")

    def __repr__(self) -> str:
        extra = ", acceleration=True" if self.acceleration else ""
        return f"DampedLeastSquares(damping={self.damping!r}, saturation={self.saturation!r}{extra})"


def fallback_step(
    Z: FloatArray, dU: FloatArray, bounds: Bounds, status: StepStatus, why: str, t0: float, iterations: int = 0
) -> Step:
    """The step a solver gives when it cannot give its own: the least-norm step clipped into the box.

    Parameters
    ----------
    Z
        ``(2N, n)`` the period's image Jacobian [px/rad].
    dU
        ``(2N,)`` the period's pixel error [px].
    bounds
        The period's box on ``dq`` [rad].
    status
        ``fallback`` or ``deadline``.
    why
        What went wrong, for ``Step.message``.
    t0
        When the solve started (``time.perf_counter()``) [s].
    iterations
        Iterations spent before giving up.

    Returns
    -------
    Step
        Finite, inside ``bounds``, ``fallback=True``.
    """
    try:
        dq = safe_step(bounds, least_norm_step(Z, dU))
    except (np.linalg.LinAlgError, ValueError):  # pragma: no cover - lstsq does not fail on finite input
        dq = safe_step(bounds)
    return finish_step(Z, dU, bounds, dq, status, t0, fallback=True, iterations=iterations, message=why)
