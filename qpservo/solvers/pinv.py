"""The 2016 baseline: the least-norm (pseudo-inverse) step, saturated after the fact.

``dq = Zᵀ (Z Zᵀ)⁻¹ dU``, then, because the step ignores the robot's limits, it is cut back to the
velocity box ``±v_max (dt − tau)``: ``"scale"`` divides the whole step by its largest
``|dq_i| / (v_max,i (dt − tau))`` when that exceeds 1 (the 2016 report's method, which keeps the
direction), ``"clip"`` clips each joint on its own, ``"none"`` leaves it alone.  Position limits are
not known to the baseline: a run counts how often it violates them.
"""

from __future__ import annotations

import math
import time
from typing import Literal

import numpy as np

from .._validation import FloatArray, positive_float
from ..bounds import Bounds
from ..errors import RangeError
from .base import CheckedSolver, Step, StepStatus, finish_step
from .linalg import ridge, spd_solve

__all__ = ["DampedLeastSquares", "PseudoInverse", "least_norm_step", "saturate"]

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
    ``(n,)`` step [rad], finite.
    """
    m = Z.shape[0]
    G = Z @ Z.T
    if damping:
        G.ravel()[:: m + 1] += damping * damping
    y = spd_solve(G, dU)
    if y is not None:
        dq = Z.T @ y
        if damping:
            if math.isfinite(float(dq @ dq)):
                return dq
        else:
            r = Z @ dq - dU
            # Accept only a solve that reproduces dU: a nearly singular Z Zᵀ fails this test, and
            # NaN or inf in dq makes the comparison false.
            if float(r @ r) <= (_RESIDUAL_TOL * _RESIDUAL_TOL) * float(dU @ dU):
                return dq
    if damping:
        x = ridge(Z, dU, damping * damping)
        if x is not None:
            return x
    return np.asarray(np.linalg.lstsq(Z, dU, rcond=None)[0], dtype=np.float64)


def saturate(dq: FloatArray, lb: FloatArray, ub: FloatArray, method: Saturation) -> tuple[FloatArray, bool]:
    """Saturate a step against the box ``[lb, ub]`` (``lb <= 0 <= ub`` expected).

    Returns the step and whether it was changed.  ``"scale"`` keeps the direction; a joint whose
    box has no room in the step's direction makes the scaled step 0.
    """
    if method == "none":
        return dq, False
    if method == "clip":
        out = np.minimum(np.maximum(dq, lb), ub)
        return out, bool((out != dq).any())
    # A loop over Python floats: for a handful of joints it beats numpy's per-call overhead.
    worst = 0.0
    for d, lo, hi in zip(dq.tolist(), lb.tolist(), ub.tolist(), strict=True):
        if d > 0.0:
            ratio = d / hi if hi > 0.0 else math.inf
        elif d < 0.0:
            ratio = d / lo if lo < 0.0 else math.inf
        else:
            continue
        if ratio > worst:
            worst = ratio
    if worst <= 1.0:
        return dq, False
    if not math.isfinite(worst):
        return np.minimum(np.maximum(np.zeros_like(dq), lb), ub), True
    # Dividing can land one ulp outside the box: clip that rounding away.
    return np.minimum(np.maximum(dq / worst, lb), ub), True


class _SaturatedLeastSquares(CheckedSolver):
    """A (damped) least-norm step, saturated to the velocity box: the baselines' common body."""

    damping: float
    saturation: Saturation

    def solve_trusted(self, Z: FloatArray, dU: FloatArray, bounds: Bounds) -> Step:
        """``solve`` without the argument checks, for callers that built ``(Z, dU, bounds)`` themselves."""
        t0 = time.perf_counter()
        dq = least_norm_step(Z, dU, damping=self.damping)
        dq, changed = saturate(dq, bounds.velocity_lb, bounds.velocity_ub, self.saturation)
        if self.saturation == "none":
            status = StepStatus.UNBOUNDED
        else:
            status = StepStatus.SATURATED if changed else StepStatus.OPTIMAL
        return finish_step(Z, dU, bounds, dq, status, t0, saturated=changed)

    def reset(self) -> None:
        """Nothing to forget: these steps have no state."""


def _check_saturation(saturation: str) -> Saturation:
    if saturation not in _SATURATIONS:
        raise RangeError(f"saturation: expected one of {_SATURATIONS}, got {saturation!r}")
    return saturation  # type: ignore[return-value]


class PseudoInverse(_SaturatedLeastSquares):
    """The 2016 baseline step: least-norm pseudo-inverse, then saturation to the velocity box.

    Parameters
    ----------
    saturation
        ``"scale"`` (the report's method: scale the whole step), ``"clip"`` (clip each joint) or
        ``"none"`` (ignore the bounds; status ``unbounded``).

    Notes
    -----
    Saturates against ``bounds.velocity_lb/velocity_ub`` only, as in 2016: it does not know the
    position limits, so its steps can leave ``[bounds.lb, bounds.ub]``.
    """

    def __init__(self, saturation: Saturation = "scale") -> None:
        self.saturation = _check_saturation(saturation)
        self.damping = 0.0
        self.name = f"pinv-{saturation}"

    def __repr__(self) -> str:
        return f"PseudoInverse(saturation={self.saturation!r})"


class DampedLeastSquares(_SaturatedLeastSquares):
    """Damped least-squares step ``Zᵀ (Z Zᵀ + λ² I)⁻¹ dU``, then saturation like the baseline.

    Parameters
    ----------
    damping
        ``λ`` [px/rad], ``> 0``: directions of ``Z`` with singular value well below ``λ`` are damped.
    saturation
        As `PseudoInverse`; default ``"scale"``.
    """

    def __init__(self, damping: float, *, saturation: Saturation = "scale") -> None:
        lam = positive_float(damping, "damping", what="a damping", units="px/rad")
        self.saturation = _check_saturation(saturation)
        self.damping = lam
        self.name = "dls"

    def __repr__(self) -> str:
        return f"DampedLeastSquares(damping={self.damping!r}, saturation={self.saturation!r})"
