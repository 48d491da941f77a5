"""Small dense linear solves for the step solvers, straight on LAPACK.

For the 2N × n matrices of an image task numpy's per-call overhead dominates: these call the LAPACK
routines through SciPy's thin wrappers, which cost a fraction of ``numpy.linalg.solve``'s overhead.
Whole-step times: ``python -m benchmarks.step_timing``.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg.lapack import dgels as _dgels
from scipy.linalg.lapack import dposv as _dposv

from .._validation import FloatArray

__all__ = ["Buffers", "ridge", "spd_solve"]


def spd_solve(G: FloatArray, b: FloatArray) -> FloatArray | None:
    """Solve ``G x = b`` for a symmetric positive definite ``G`` by Cholesky (LAPACK ``dposv``).

    Parameters
    ----------
    G
        ``(m, m)`` symmetric positive definite matrix, float64 (not checked; not overwritten).
    b
        ``(m,)`` right-hand side (or ``(m, k)``: ``k`` of them), float64.

    Returns
    -------
    x : ndarray or None
        ``(m,)`` (or ``(m, k)``) the solution, in the units of ``b`` over those of ``G``; None when
        ``G`` is not numerically positive definite.
    """
    _, x, info = _dposv(G, b)
    return x if info == 0 else None


Buffers = dict[tuple[int, int], tuple[FloatArray, FloatArray]]
"""`ridge`'s work arrays kept per shape of ``A``: ``{(m, k): (stack, rhs)}``, with ``stack`` the
``(m + k, k)`` stacked matrix ``[A; √ρ I]`` and ``rhs`` the ``(m + k,)`` right-hand side ``[r; 0]``.
Start with an empty dict, one per solver (never shared between threads)."""


def ridge(A: FloatArray, r: FloatArray, rho: float, buffers: Buffers | None = None) -> FloatArray | None:
    """``argmin ‖A x − r‖² + ρ‖x‖²`` by QR of the stacked ``[A; √ρ I]`` (LAPACK ``dgels``).

    QR does not square the condition number of ``A`` as the normal equations would, so the answer
    is accurate to rounding even for the ill-conditioned or rank-deficient ``A`` of image tasks
    (``√ρ I`` keeps the stack of full column rank). None if LAPACK fails.
    The stacked matrix and right-hand side can live in ``buffers``, kept per shape by the caller (one
    per solver, so solvers in different threads never share them); their zero blocks stay zero, as
    LAPACK works on copies.

    Parameters
    ----------
    A
        ``(m, k)`` matrix, float64 (in practice the image Jacobian ``Z`` [px/rad]).
    r
        ``(m,)`` right-hand side (in practice the pixel error [px]).
    rho
        The ridge weight ``ρ``, > 0, in the units of ``AᵀA`` ([px²/rad²] for ``Z``).
    buffers
        Work arrays to reuse (`Buffers`, filled in on first use of a shape), or None to allocate them
        afresh.

    Returns
    -------
    x : ndarray or None
        ``(k,)`` the minimiser ([rad] for ``Z`` and a pixel error); None if LAPACK fails.
    """
    m, k = A.shape
    pair = None if buffers is None else buffers.get((m, k))
    if pair is None:
        pair = (np.zeros((m + k, k)), np.zeros(m + k))
        if buffers is not None:
            buffers[(m, k)] = pair
    stack, rhs = pair
    stack[:m] = A
    stack.ravel()[m * k :: k + 1] = math.sqrt(rho)
    rhs[:m] = r
    _, x, info = _dgels(stack, rhs)
    return x[:k] if info == 0 else None
