"""The QP a step poses, built separately from solving it.

    minimise    ½‖Z dq − dU‖² + ½ρ‖dq‖² + Σ_terms (½ dqᵀ P dq + rᵀ dq) + Σ_soft ½ w σ²
    subject to  lb <= dq <= ub,   G dq <= h (hard rows),   G dq <= h + σ, σ >= 0 (soft rows)

Two forms of the same problem:

- `LeastSquaresQP`, the form the exact solves work on (`qpservo.solvers.active_set`): the task and
  any dense term as stacked least-squares rows ``½‖A x − b‖²``, the ridge and diagonal terms as a
  weight vector, and each soft constraint's slack ``σ`` as one more variable (one slack per
  constraint: the largest violation of its rows is penalised).
- `QPProblem`, the standard form ``min ½ xᵀ H x + fᵀ x`` handed to a backend, divided through by
  ``scale`` = the mean diagonal of ``ZᵀZ`` so that ``H`` is of order 1 whatever the camera and robot
  (solver tolerances then mean the same on every problem; the answer does not change).

Rows and terms are plain named tuples: building one costs nothing and checks nothing. The public
``solve`` of every solver checks them (`check_constraints`, `check_terms`); `qpservo.ImageServo`
checks what a user's limits and terms return.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from .._validation import FloatArray, as_finite_float, as_float_array, flag, positive_float
from ..bounds import Bounds
from ..errors import RangeError, ShapeError

__all__ = [
    "DEFAULT_SOFT_WEIGHT",
    "LeastSquaresQP",
    "LinearInequality",
    "QPProblem",
    "QuadraticTerm",
    "assemble",
    "build_qp",
    "check_constraints",
    "check_terms",
    "mean_diagonal",
    "regularization_weight",
    "row_excess",
    "slack_upper_bounds",
]

DEFAULT_SOFT_WEIGHT = 1e4
"""Default weight of a soft constraint's squared slack, relative to the task's squared pixel error:
breaking a row by 1 px costs as much as 100 px of task error."""


class QuadraticTerm(NamedTuple):
    """An extra objective term ``½ dqᵀ P dq + rᵀ dq``.

    Attributes
    ----------
    P
        ``(n, n)`` symmetric positive semi-definite weight [px²/rad²], or ``(n,)`` its diagonal
        (each >= 0; a diagonal term keeps the exact solves as cheap as the task alone).
    r
        ``(n,)`` linear weight [px²/rad].

    Examples
    --------
    A posture term ``½ w ‖dq − e‖²`` (up to a constant) is ``QuadraticTerm(np.full(n, w), -w * e)``.
    """

    P: FloatArray
    r: FloatArray


class LinearInequality(NamedTuple):
    """Inequality rows ``G dq <= h``, hard or soft.

    Attributes
    ----------
    G
        ``(m, n)`` row matrix [row units per rad].
    h
        ``(m,)`` right-hand side [row units].
    soft
        Whether the rows may be broken, by a slack ``σ >= 0`` (one per constraint: ``G dq <= h + σ``
        for all its rows) penalised by ``½ weight σ²`` in the objective, so the problem stays
        feasible; the step reports the largest slack (`Step.slack`).
    weight
        Weight of ``σ²`` relative to the task's squared pixel error, > 0 (soft rows only).
    name
        What the rows are, for messages.
    """

    G: FloatArray
    h: FloatArray
    soft: bool = False
    weight: float = DEFAULT_SOFT_WEIGHT
    name: str = ""


def row_excess(rows: Sequence[LinearInequality], dq: FloatArray) -> float:
    """How far a step breaks rows: ``max(G dq − h)`` over every row, 0 if all hold (or there are none).

    Parameters
    ----------
    rows
        Inequality rows ``G dq <= h`` (any number of rows each, none included).
    dq
        ``(n,)`` the step [rad].

    Returns
    -------
    float
        The largest excess, in the rows' units (px for the field of view), >= 0; inf if a row's value
        is NaN (a step that cannot be checked is never taken for one that holds).

    Raises
    ------
    ShapeError
        If ``dq`` is not an ``(n,)`` float array, or a row set's ``G`` is not ``(m, n)`` with ``h``
        ``(m,)``.
    """
    if type(dq) is not np.ndarray or dq.ndim != 1:
        raise ShapeError(f"dq: expected an (n,) step [rad], got {np.shape(dq)}")
    n = dq.shape[0]
    worst = 0.0
    for i, c in enumerate(rows):
        G, h = c.G, c.h
        if (
            type(G) is not np.ndarray
            or type(h) is not np.ndarray
            or G.ndim != 2
            or h.shape != (G.shape[0],)
            or G.shape[1] != n
        ):
            raise ShapeError(f"rows[{i}]: expected G (m, {n}) and h (m,) arrays, got {np.shape(G)} and {np.shape(h)}")
        if h.shape[0]:
            gap = float((c.G.dot(dq) - c.h).max())
            if not gap <= worst:  # larger, or NaN
                worst = gap if gap == gap else math.inf
    return worst


def check_terms(terms: Sequence[QuadraticTerm], n: int) -> tuple[QuadraticTerm, ...]:
    """Checked terms for ``n`` joints: shapes, finite values, a positive semi-definite ``P``.

    Parameters
    ----------
    terms
        `QuadraticTerm` objects (anything with ``P`` and ``r``).
    n
        Number of joints (columns of ``Z``).

    Returns
    -------
    tuple of QuadraticTerm
        The terms with float64 arrays.

    Raises
    ------
    ShapeError, NonFiniteError, RangeError
        Naming the term and what is wrong.
    """
    if isinstance(terms, QuadraticTerm) or not isinstance(terms, (list, tuple)):
        raise ShapeError(f"terms: expected a sequence of QuadraticTerm, got {type(terms).__name__}")
    out = []
    for i, term in enumerate(terms):
        name = f"terms[{i}]"
        if not (hasattr(term, "P") and hasattr(term, "r")):
            raise ShapeError(f"{name}: expected a QuadraticTerm(P, r), got {type(term).__name__}")
        P = as_float_array(term.P, f"{name}.P", (None,) * max(np.ndim(term.P), 1), units="[px²/rad²]")
        if P.shape == (n,):
            if (P < 0.0).any():
                raise RangeError(f"{name}.P: expected a diagonal weight >= 0, got {P.tolist()}")
        elif P.shape == (n, n):
            if not np.allclose(P, P.T, rtol=1e-10, atol=1e-12 * max(1.0, float(np.abs(P).max()))):
                raise ShapeError(f"{name}.P: expected a symmetric (n, n) matrix")
            smallest = float(np.linalg.eigvalsh(P).min())
            if smallest < -1e-9 * max(1.0, float(np.abs(P).max())):
                raise RangeError(
                    f"{name}.P: expected a positive semi-definite weight, got an eigenvalue {smallest:.3g}"
                )
        else:
            raise ShapeError(f"{name}.P: expected shape ({n}, {n}) or ({n},) [px²/rad²], got {P.shape}")
        r = as_float_array(term.r, f"{name}.r", (n,), units="[px²/rad]")
        out.append(QuadraticTerm(P, r))
    return tuple(out)


def check_constraints(constraints: Sequence[LinearInequality], n: int) -> tuple[LinearInequality, ...]:
    """Checked rows for ``n`` joints: shapes, finite values, soft weights > 0.

    Parameters
    ----------
    constraints
        `LinearInequality` objects.
    n
        Number of joints (columns of ``Z``).

    Returns
    -------
    tuple of LinearInequality
        The rows with float64 arrays.

    Raises
    ------
    ShapeError, NonFiniteError, RangeError
        Naming the constraint and what is wrong.
    """
    if isinstance(constraints, LinearInequality) or not isinstance(constraints, (list, tuple)):
        raise ShapeError(f"constraints: expected a sequence of LinearInequality, got {type(constraints).__name__}")
    out = []
    for i, c in enumerate(constraints):
        name = f"constraints[{i}]"
        if not (hasattr(c, "G") and hasattr(c, "h")):
            raise ShapeError(f"{name}: expected a LinearInequality(G, h), got {type(c).__name__}")
        G = as_float_array(c.G, f"{name}.G", (None, n))
        h = as_float_array(c.h, f"{name}.h", (G.shape[0],))
        soft = flag(getattr(c, "soft", False), f"{name}.soft")
        weight = getattr(c, "weight", DEFAULT_SOFT_WEIGHT)
        if soft:
            weight = positive_float(weight, f"{name}.weight", what="a slack weight")
        out.append(LinearInequality(G, h, soft, float(weight), str(getattr(c, "name", ""))))
    return tuple(out)


class LeastSquaresQP(NamedTuple):
    """The step QP as stacked least squares, for exact solves (trusted arrays, not checked).

    ``min ½‖A x − b‖² + ½ Σ w_i x_i² + cᵀ x`` s.t. ``lb <= x <= ub`` and ``G x <= h``, over
    ``x = (dq, σ)``: the ``n`` joint steps, then one slack per soft constraint.

    Attributes
    ----------
    A
        ``(mA, nx)`` the task ``Z`` and the factors of dense terms, zero in the slack columns.
    b
        ``(mA,)`` the task error ``dU`` and zeros.
    w
        ``(nx,)`` diagonal weights > 0 (ridge, diagonal terms, slack weights), or a number: the
        ridge ρ alone (no terms, no slacks).
    c
        ``(nx,)`` linear weights, or None.
    lb, ub
        ``(nx,)`` box (slacks: ``[0, inf)``).
    G, h
        ``(p, nx)`` and ``(p,)`` rows, or None.
    n
        Number of joints; ``nx − n`` slacks follow them.
    task_rows
        Number of rows of ``A`` that are the task (``2N``).
    scale
        ``‖A‖²_F / nx``, the mean diagonal of ``AᵀA`` [px²/rad²] (rounding scales of the exact solves).
    box
        The same problem without its rows and slacks, when it has rows but no terms (the exact
        solves try it first: rows that the box optimum meets are inactive); else None.
    """

    A: FloatArray
    b: FloatArray
    w: FloatArray | float
    c: FloatArray | None
    lb: FloatArray
    ub: FloatArray
    G: FloatArray | None
    h: FloatArray | None
    n: int
    task_rows: int
    scale: float
    box: LeastSquaresQP | None = None

    @property
    def nx(self) -> int:
        """Number of variables (joints and slacks)."""
        return int(self.lb.shape[0])

    def objective(self, x: FloatArray) -> float:
        """``½‖A x − b‖² + ½ Σ w_i x_i² + cᵀ x`` at ``x``.

        Parameters
        ----------
        x
            ``(nx,)`` the variables ``(dq, σ)``: joint steps [rad], then the slacks (not checked).

        Returns
        -------
        value : float
            The objective [px²].
        """
        r = self.A @ x - self.b
        value = 0.5 * float(r @ r) + 0.5 * float(np.sum(self.w * x * x))
        return value + (float(self.c @ x) if self.c is not None else 0.0)


def mean_diagonal(Z: FloatArray) -> float:
    """The mean diagonal of ``ZᵀZ``, ``‖Z‖²_F / n`` [px²/rad²], at least 1.

    Parameters
    ----------
    Z
        ``(2N, n)`` image Jacobian [px/rad].

    Returns
    -------
    float
        The scale of the step QP's Hessian.
    """
    flat = Z.ravel()
    return max(float(flat @ flat) / Z.shape[1], 1.0)


def regularization_weight(Z: FloatArray, regularization: float) -> float:
    """ρ = ``regularization`` × the mean diagonal of ``ZᵀZ``, so ρ scales with ``Z``.

    Parameters
    ----------
    Z
        ``(2N, n)`` image Jacobian [px/rad].
    regularization
        Relative weight, > 0.

    Returns
    -------
    float
        ρ [px²/rad²]; a floor of ``regularization`` keeps it positive when ``Z = 0``.
    """
    return regularization * mean_diagonal(Z)


def _term_factor(P: FloatArray) -> FloatArray:
    """Rows ``F`` with ``FᵀF = P`` for a positive semi-definite ``P`` (n, n)."""
    e, V = np.linalg.eigh(0.5 * (P + P.T))
    keep = e > 1e-15 * max(1.0, float(e.max(initial=0.0)))
    return np.sqrt(e[keep])[:, None] * V[:, keep].T


_INF = np.full(8, math.inf)
_INF.flags.writeable = False


def slack_upper_bounds(count: int) -> FloatArray:
    """``(count,)`` +inf: the upper bounds of ``count`` slack variables (read-only for a few).

    Parameters
    ----------
    count
        Number of slacks, >= 0.

    Returns
    -------
    ndarray
        ``+inf`` each (a shared read-only array when ``count <= 8``: concatenate it, do not write to it).

    Raises
    ------
    RangeError
        If ``count`` is not a whole number >= 0.
    """
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 0:
        raise RangeError(f"count: expected a number of slacks >= 0, got {count!r}")
    return _INF[:count] if count <= _INF.shape[0] else np.full(count, math.inf)


def assemble(
    Z: FloatArray,
    dU: FloatArray,
    bounds: Bounds,
    constraints: Sequence[LinearInequality],
    terms: Sequence[QuadraticTerm],
    rho: float,
    *,
    z_scale: float | None = None,
) -> LeastSquaresQP:
    """The `LeastSquaresQP` of a step (trusted, checked arguments).

    Parameters
    ----------
    Z, dU
        ``(2N, n)`` [px/rad] and ``(2N,)`` [px].
    bounds
        The box on ``dq`` [rad].
    constraints
        Rows, hard or soft.
    terms
        Objective terms.
    rho
        The ridge ρ [px²/rad²], > 0.
    z_scale
        ``‖Z‖²_F / n`` if the caller has it.

    Returns
    -------
    LeastSquaresQP
        With one slack variable per soft constraint after the ``n`` joints.
    """
    m, n = Z.shape
    if z_scale is None:
        flat = Z.ravel()
        z_scale = float(flat @ flat) / n
    if not terms and not constraints:
        return LeastSquaresQP(Z, dU, rho, None, bounds.lb, bounds.ub, None, None, n, m, z_scale)
    A, b = Z, dU
    w: FloatArray | float = rho
    c: FloatArray | None = None
    if terms:
        wv = np.full(n, rho)
        cv = np.zeros(n)
        factors = []
        for t in terms:
            if t.P.ndim == 1:
                wv += t.P
            else:
                factors.append(_term_factor(t.P))
            cv += t.r
        if factors:
            A = np.vstack((Z, *factors))
            b = np.concatenate((dU, np.zeros(A.shape[0] - m)))
            flat = A.ravel()
            z_scale = float(flat @ flat) / n
        w, c = wv, cv
    if not constraints:
        return LeastSquaresQP(A, b, w, c, bounds.lb, bounds.ub, None, None, n, m, z_scale)
    soft = [k for k, con in enumerate(constraints) if con.soft]
    ns = len(soft)
    # concatenate, not vstack/hstack/full: those are Python wrappers costing microseconds each.
    if len(constraints) == 1:
        G, h = constraints[0].G, constraints[0].h
    else:
        G = np.concatenate([con.G for con in constraints])
        h = np.concatenate([con.h for con in constraints])
    lb, ub = bounds.lb, bounds.ub
    if ns:
        nx = n + ns
        Gx = np.zeros((G.shape[0], nx))
        Gx[:, :n] = G
        start = 0
        slack_weights = []
        for k, con in enumerate(constraints):
            stop = start + con.G.shape[0]
            if con.soft:
                Gx[start:stop, n + soft.index(k)] = -1.0
                slack_weights.append(con.weight)
            start = stop
        G = Gx
        Ax = np.zeros((A.shape[0], nx))
        Ax[:, :n] = A
        A = Ax
        wx = np.empty(nx)
        wx[:n] = w
        wx[n:] = slack_weights
        w = wx
        if c is not None:
            c = np.concatenate((c, np.zeros(ns)))
        lb = np.concatenate((lb, np.zeros(ns)))
        ub = np.concatenate((ub, slack_upper_bounds(ns)))
    box = None if terms else LeastSquaresQP(Z, dU, rho, None, bounds.lb, bounds.ub, None, None, n, m, z_scale)
    return LeastSquaresQP(A, b, w, c, lb, ub, G, h, n, m, z_scale * n / A.shape[1], box)


class QPProblem(NamedTuple):
    """``min ½ xᵀ H x + fᵀ x`` s.t. ``lb <= x <= ub`` and ``G x <= h`` (``G`` may have 0 rows).

    Attributes
    ----------
    H
        ``(nx, nx)`` positive definite Hessian, divided by ``scale``.
    f
        ``(nx,)`` gradient at 0, divided by ``scale``.
    lb, ub
        ``(nx,)`` box [rad] (a soft constraint's slack: ``[0, inf)``).
    G, h
        ``(m, nx)`` and ``(m,)`` inequality rows (``m = 0`` for the box alone).
    rho
        The ridge on the joints included in ``H`` (before scaling) [px²/rad²]: the stated ρ plus the
        backend's extra regularisation.
    scale
        The factor ``H`` and ``f`` were divided by [px²/rad²].
    n
        Number of joints; the variables after them are slacks.
    """

    H: FloatArray
    f: FloatArray
    lb: FloatArray
    ub: FloatArray
    G: FloatArray
    h: FloatArray
    rho: float
    scale: float
    n: int

    @property
    def nx(self) -> int:
        """Number of variables."""
        return int(self.f.shape[0])

    @property
    def m(self) -> int:
        """Number of general inequality rows."""
        return int(self.h.shape[0])

    def objective(self, x: ArrayLike) -> float:
        """``½ xᵀ H x + fᵀ x`` (scaled, as the backend sees it).

        Parameters
        ----------
        x
            ``(nx,)`` the variables: joint steps [rad], then the slacks.

        Returns
        -------
        value : float
            The scaled objective: the `LeastSquaresQP` objective less its constant ``½‖b‖²`` (and with
            the backend's extra ridge), divided by ``scale``.
        """
        xa = np.asarray(x, dtype=float)
        return 0.5 * float(xa @ self.H @ xa) + float(self.f @ xa)


_EMPTY: dict[int, tuple[FloatArray, FloatArray]] = {}


def _no_rows(n: int) -> tuple[FloatArray, FloatArray]:
    """Shared ``(0, n)`` and ``(0,)`` arrays for a problem without rows (empty: nothing to mutate)."""
    if n not in _EMPTY:
        _EMPTY[n] = (np.zeros((0, n)), np.zeros(0))
    return _EMPTY[n]


def backend_problem(p: LeastSquaresQP, extra: float, scale: float) -> QPProblem:
    """The standard-form `QPProblem` of ``p``, with ``extra`` added to the joints' ridge, divided by ``scale``.

    Parameters
    ----------
    p
        The least-squares form.
    extra
        Additional ridge on the joints [px²/rad²] (the backend's numerics need more than ρ).
    scale
        Divisor of ``H`` and ``f`` [px²/rad²].

    Returns
    -------
    QPProblem
        ``H = (AᵀA + diag(w) + extra)/scale``, ``f = (c − Aᵀ b)/scale``.
    """
    A = p.A
    nx = p.lb.shape[0]
    inv = 1.0 / scale
    H = A.T @ A
    if isinstance(p.w, float):
        H.ravel()[:: nx + 1] += p.w + extra
        rho = p.w + extra
    else:
        H.ravel()[:: nx + 1] += p.w
        H.ravel()[: p.n * (nx + 1) : nx + 1] += extra
        rho = float(p.w[0]) + extra
    H *= inv
    f = A.T @ p.b
    if p.c is not None:
        f -= p.c
    f *= -inv
    if p.G is None:
        G, h = _no_rows(nx)
        return QPProblem(H, f, p.lb, p.ub, G, h, rho, scale, p.n)
    assert p.h is not None
    return QPProblem(H, f, p.lb, p.ub, p.G, p.h, rho, scale, p.n)


def build_qp(
    Z: FloatArray,
    dU: FloatArray,
    bounds: Bounds,
    *,
    regularization: float,
    terms: Sequence[QuadraticTerm] = (),
    constraints: Sequence[LinearInequality] = (),
) -> QPProblem:
    """Build the step QP for ``Z`` (2N, n) [px/rad], ``dU`` (2N,) [px] and ``bounds``, as a backend sees it.

    Parameters
    ----------
    Z, dU
        The image Jacobian and error (checked).
    bounds
        The box on ``dq`` [rad].
    regularization
        Relative weight of ``½ρ‖dq‖²`` (see `regularization_weight`), ``> 0``.
    terms
        Extra objective terms (checked).
    constraints
        Extra rows, hard or soft (checked).

    Returns
    -------
    QPProblem
        Scaled by the mean diagonal of ``ZᵀZ``; soft constraints add one slack variable each.
    """
    from .base import check_problem

    Za, dUa = check_problem(Z, dU, bounds)
    reg = positive_float(regularization, "regularization", what="a relative weight")
    n = Za.shape[1]
    scale = mean_diagonal(Za)
    lsq = assemble(Za, dUa, bounds, check_constraints(constraints, n), check_terms(terms, n), reg * scale)
    return backend_problem(lsq, 0.0, scale)


def check_weight(value: float, name: str) -> float:
    """A finite weight >= 0."""
    w = as_finite_float(value, name)
    if w < 0.0:
        raise RangeError(f"{name}: expected a weight >= 0, got {w}")
    return w
