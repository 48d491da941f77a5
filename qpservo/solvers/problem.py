"""The QP a step poses, built separately from solving it.

    minimise    ½‖Z dq − dU‖² + ½ρ‖dq‖² + Σ_terms (½ dqᵀ P dq + rᵀ dq)
    subject to  lb <= dq <= ub,   G dq <= h

in the standard form ``min ½ xᵀ H x + fᵀ x``, divided through by ``scale`` = the mean diagonal of
``ZᵀZ`` so that ``H`` is of order 1 whatever the camera and robot: solver tolerances then mean the
same on every problem, and the answer does not change.  Only the box is needed by the image task today;
`LinearInequality` rows (field-of-view constraints, joint-limit dampers, acceleration limits)
and `QuadraticTerm` objectives (a posture term) plug in without changing any backend.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from .._validation import FloatArray, as_float_array, positive_float
from ..bounds import Bounds
from ..errors import RangeError, ShapeError

__all__ = ["LinearInequality", "QPProblem", "QuadraticTerm", "build_qp", "regularization_weight"]


@dataclass(frozen=True)
class QuadraticTerm:
    """An extra objective term ``½ dqᵀ P dq + rᵀ dq``.

    Parameters
    ----------
    P
        ``(n, n)`` symmetric positive semi-definite weight [px²/rad²].
    r
        ``(n,)`` linear weight [px²/rad].

    Examples
    --------
    A posture term ``½ w ‖dq − (q_ref − q)‖²`` is ``QuadraticTerm(w * I, -w * (q_ref - q))``.
    """

    P: FloatArray
    r: FloatArray

    def __post_init__(self) -> None:
        P = as_float_array(self.P, "P", (None, None))
        if P.shape[0] != P.shape[1]:
            raise ShapeError(f"P: expected a square (n, n) matrix, got {P.shape}")
        if not np.allclose(P, P.T, rtol=1e-10, atol=1e-12):
            raise ShapeError("P: expected a symmetric matrix")
        smallest = float(np.linalg.eigvalsh(P).min()) if P.size else 0.0
        if smallest < -1e-9 * max(1.0, float(np.abs(P).max())):
            raise RangeError(f"P: expected a positive semi-definite weight, got an eigenvalue {smallest:.3g}")
        r = as_float_array(self.r, "r", (P.shape[0],))
        object.__setattr__(self, "P", P)
        object.__setattr__(self, "r", r)


@dataclass(frozen=True)
class LinearInequality:
    """Linear inequality rows ``G dq <= h``.

    Parameters
    ----------
    G
        ``(m, n)`` array.
    h
        ``(m,)`` array.
    """

    G: FloatArray
    h: FloatArray

    def __post_init__(self) -> None:
        G = as_float_array(self.G, "G", (None, None))
        h = as_float_array(self.h, "h", (G.shape[0],))
        object.__setattr__(self, "G", G)
        object.__setattr__(self, "h", h)


@dataclass(frozen=True, slots=True)
class QPProblem:
    """``min ½ xᵀ H x + fᵀ x`` s.t. ``lb <= x <= ub`` and ``G x <= h`` (``G`` may have 0 rows).

    Attributes
    ----------
    H
        ``(n, n)`` positive definite Hessian, divided by ``scale``.
    f
        ``(n,)`` gradient at 0, divided by ``scale``.
    lb, ub
        ``(n,)`` box [rad].
    G, h
        ``(m, n)`` and ``(m,)`` inequality rows (``m = 0`` for the box alone).
    rho
        The regularisation weight ρ included in ``H`` (before scaling) [px²/rad²].
    scale
        The factor ``H`` and ``f`` were divided by [px²/rad²].
    """

    H: FloatArray
    f: FloatArray
    lb: FloatArray
    ub: FloatArray
    G: FloatArray
    h: FloatArray
    rho: float
    scale: float = 1.0

    @property
    def n(self) -> int:
        """Number of variables."""
        return int(self.f.shape[0])

    @property
    def m(self) -> int:
        """Number of general inequality rows."""
        return int(self.h.shape[0])

    def objective(self, x: ArrayLike) -> float:
        """``½ xᵀ H x + fᵀ x`` (scaled, as the backend sees it)."""
        xa = np.asarray(x, dtype=float)
        return 0.5 * float(xa @ self.H @ xa) + float(self.f @ xa)


def regularization_weight(Z: FloatArray, regularization: float) -> float:
    """ρ = ``regularization`` × the mean diagonal of ``ZᵀZ`` (``‖Z‖²_F / n``), so ρ scales with ``Z``.

    A floor of ``regularization`` px²/rad² keeps ``H`` positive definite when ``Z = 0``.
    """
    return regularization * _mean_diagonal(Z)


_EMPTY: dict[int, tuple[FloatArray, FloatArray]] = {}


def _no_rows(n: int) -> tuple[FloatArray, FloatArray]:
    """Shared ``(0, n)`` and ``(0,)`` arrays for a problem without inequality rows (empty: nothing to mutate)."""
    if n not in _EMPTY:
        _EMPTY[n] = (np.zeros((0, n)), np.zeros(0))
    return _EMPTY[n]


def _mean_diagonal(Z: FloatArray) -> float:
    flat = Z.ravel()
    return max(float(flat @ flat) / Z.shape[1], 1.0)


def build_qp(
    Z: FloatArray,
    dU: FloatArray,
    bounds: Bounds,
    *,
    regularization: float,
    terms: Sequence[QuadraticTerm] = (),
    constraints: Sequence[LinearInequality] = (),
    scale: float | None = None,
) -> QPProblem:
    """Build the step QP for ``Z`` (2N, n) [px/rad], ``dU`` (2N,) [px] and ``bounds``.

    Parameters
    ----------
    regularization
        Relative weight of ``½ρ‖dq‖²`` (see `regularization_weight`), ``> 0``.
    terms
        Extra objective terms.
    constraints
        Extra inequality rows.
    scale
        The mean diagonal of ``ZᵀZ`` if the caller has it already (see `regularization_weight`).
    """
    if type(regularization) is float and 0.0 < regularization < math.inf:
        reg = regularization
    else:
        reg = positive_float(regularization, "regularization", what="a relative weight")
    n = Z.shape[1]
    if scale is None:
        scale = _mean_diagonal(Z)
    inv = 1.0 / scale
    H = Z.T @ Z
    H *= inv
    H.ravel()[:: n + 1] += reg
    f = Z.T @ dU
    f *= -inv
    for term in terms:
        if term.P.shape != (n, n):
            raise ShapeError(f"terms: expected (n, n) = ({n}, {n}) weights, got {term.P.shape}")
        H = H + term.P * inv
        f = f + term.r * inv
    if constraints:
        for c in constraints:
            if c.G.shape[1] != n:
                raise ShapeError(f"constraints: expected G with {n} columns, got {c.G.shape}")
        G = np.vstack([c.G for c in constraints])
        h = np.concatenate([c.h for c in constraints])
    else:
        G, h = _no_rows(n)
    return QPProblem(H=H, f=f, lb=bounds.lb, ub=bounds.ub, G=G, h=h, rho=reg * scale, scale=scale)
