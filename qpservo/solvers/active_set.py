"""Exact answers to the step QP: solves on a working set, their KKT check, and the active-set polish.

The step QP in least-squares form (`qpservo.solvers.problem.LeastSquaresQP`)::

    min ½‖A x − b‖² + ½ Σ w_i x_i² + cᵀ x   s.t.  lb <= x <= ub,  G x <= h

is convex with a positive definite Hessian (``w > 0``), so a point is its unique optimum exactly
when it satisfies the KKT conditions. A *working set* fixes some variables on a bound (state +1
on the upper bound, −1 on the lower, 0 free) and holds some rows with equality. On a working set the
problem is an equality-constrained least-squares problem, solved without squaring the condition
number where that matters:

- box only, ridge only, and at least as many free variables as task rows (the usual case): the dual
  normal equations ``(A_F A_Fᵀ + ρI) y = r``, ``x_F = A_Fᵀ y`` by Cholesky (LAPACK ``dposv``), the
  same solve as the least-norm baseline step, and exactly in its row space;
- otherwise a QR solve of the stacked ``[A_F; diag(√w_F)]`` (LAPACK ``dgels``), and with rows in the
  working set the generalised RQ solve of the equality-constrained problem (LAPACK ``dgglse``).

Every answer is checked before it is used (`try_working_set`): free variables inside the box,
inactive rows satisfied, stationarity of the free variables to rounding, and multipliers of the right
sign (a multiplier within rounding of zero is tested by releasing its bound, `release_test`). So a
working set guessed from the last period, or read off a backend's answer, gives the exact optimum or
nothing. From a backend's (approximately feasible) answer, `polish` runs primal active-set iterations
(Nocedal & Wright, *Numerical Optimization*, 2nd ed., §16.5) until the KKT conditions hold.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from scipy.linalg.lapack import dgels, dgglse, dpocon, dposv

from .._validation import FloatArray
from .problem import LeastSquaresQP

__all__ = [
    "ROW_TOL",
    "Solution",
    "WorkingSet",
    "polish",
    "release_test",
    "solve_working_set",
    "try_working_set",
    "working_set_of",
]

#: Distance [rad] (or row units) within which a variable or row counts as on its bound.
ACTIVE_TOL = 1e-9
ROW_TOL = 1e-7
"""How far past a row an answer may be, relative to the row's scale ``|G_i| |x| + |h_i|``."""


class WorkingSet(NamedTuple):
    """Which constraints hold with equality.

    Attributes
    ----------
    state
        Per variable: +1 on its upper bound, −1 on its lower bound, 0 free.
    rows
        Indices of the rows ``G x <= h`` held with equality, ascending.
    """

    state: tuple[int, ...]
    rows: tuple[int, ...]


class Solution(NamedTuple):
    """A verified optimum.

    Attributes
    ----------
    x
        ``(nx,)`` the optimum, exactly inside the box (fixed variables exactly on their bound).
    working_set
        Its active constraints.
    task_error
        ``½‖Z dq − dU‖²`` [px²] at the optimum (the task rows of ``A x − b``).
    boxed
        True when ``x`` is inside the box of a problem without rows by construction: each free value
        was compared with its bounds, each fixed one is its bound (as a float, not computed). A
        caller need not check it again. False: check it (a QR solve, rows, slacks).
    """

    x: FloatArray
    working_set: WorkingSet
    task_error: float
    boxed: bool = False


_LAYOUTS: dict[tuple[int, ...], tuple[list[int], FloatArray, np.ndarray]] = {}


def _layout(state: tuple[int, ...]) -> tuple[list[int], FloatArray, np.ndarray]:
    """The free indices (a list, and an index array for ``take``: a fraction of a list index's cost)
    and the free-column mask of a working set (cached: working sets repeat)."""
    found = _LAYOUTS.get(state)
    if found is None:
        if len(_LAYOUTS) > 4096:
            _LAYOUTS.clear()
        free = [i for i, s in enumerate(state) if not s]
        found = (free, np.array([0.0 if s else 1.0 for s in state]), np.array(free, dtype=np.intp))
        _LAYOUTS[state] = found
    return found


#: Largest condition number estimate of the dual normal equations accepted from Cholesky: their
#: answer is then accurate to about 1e-16 × this, relative; above it the QR solve decides.
_DUAL_COND = 1e10


def _dual(Am: FloatArray, A: FloatArray, r: FloatArray, rho: float) -> tuple[FloatArray, float] | None:
    """``y`` of ``(A_F A_Fᵀ + ρI) y = r`` (``Am`` is ``A`` with the fixed columns zeroed) by Cholesky,
    and LAPACK's estimate of the system's condition number (``dpocon`` from the factor, with the trace
    as the norm: a slight overestimate); None if the system is ill-conditioned."""
    m = A.shape[0]
    M = Am.dot(A.T)
    M.ravel()[:: m + 1] += rho
    c, y, info = dposv(M, r)
    if info != 0:
        return None
    rcond, info = dpocon(c, M.trace())
    if info != 0 or not rcond * _DUAL_COND > 1.0:
        return None
    return y, 1.0 / rcond


def _task_error(p: LeastSquaresQP, res: FloatArray) -> float:
    r = res[: p.task_rows] if res.shape[0] != p.task_rows else res
    return 0.5 * float(r @ r)


#: Condition number of the dual system above which the task error is computed from the residual.
_DUAL_FORMULA_COND = 1e6


def _try_box_ridge(p: LeastSquaresQP, state: tuple[int, ...]) -> Solution | None:
    """`try_working_set` for the common problem: box only, the ridge alone (no terms, no rows).

    With at least as many free joints as task rows, the dual normal equations
    ``(Z_F Z_Fᵀ + ρI) y = r`` (``r = b − Z_B x_B``) give ``x_F = Z_Fᵀ y``, and then, exactly,
    ``Z x − b = −ρ y``: the gradient of a fixed joint is ``g_i = ρ (x_i − Z_iᵀ y)``. So one product
    ``v = Zᵀ y`` gives the free values and every multiplier's sign, without the cancellation in
    ``Z x − b`` (which, when the free joints can meet the task exactly, leaves multipliers of the
    size of ρ below rounding): the bound of a fixed joint is right when ``v_i`` lies beyond it.
    With fewer free joints than rows the primal normal equations ``(Z_FᵀZ_F + ρI) x_F = Z_Fᵀ r``
    apply; the residual is then the task's own, and the gradient ``Zᵀ(Z x − b) + ρ x`` is reliable.
    Both solves are Cholesky (``dposv``); if one fails, the QR solve of the general path decides.
    The checks run on Python floats (faster than numpy for a handful of joints).
    """
    A, b = p.A, p.b
    rho = p.w
    assert isinstance(rho, float)
    lo = p.lb.tolist()
    hi = p.ub.tolist()
    n = len(lo)
    m = A.shape[0]
    nfixed = 0
    values = [0.0] * n
    for i, s in enumerate(state):
        if s:
            v = hi[i] if s > 0 else lo[i]
            if v == math.inf or v == -math.inf:
                return None
            values[i] = v
            nfixed += 1
    if nfixed:
        xfix = np.array(values)
        r = b - A.dot(xfix)
    else:
        xfix = None
        r = b
    if n - nfixed >= m:
        solved = _dual(A * _layout(state)[1] if nfixed else A, A, r, rho)
        if solved is None:
            return _try_general(p, WorkingSet(state, ()))
        y, cond = solved
        band = max(1e-9, 1e-15 * cond)
        vl = A.T.dot(y).tolist()
        ambiguous = False
        for i, s in enumerate(state):
            v = vl[i]
            if s == 0:
                if not lo[i] <= v <= hi[i]:  # also False for NaN
                    return None
                values[i] = v
            else:
                # Right sign: the joint would go beyond its bound if freed (within rounding of v).
                slack = (v - values[i]) * s
                tol = band * (abs(v) + abs(values[i]))
                if slack < -tol:
                    return None
                if slack < tol:
                    ambiguous = True
        if ambiguous:
            return _try_general(p, WorkingSet(state, ()))
        x = np.array(values)
        if cond > _DUAL_FORMULA_COND:
            # (Z Zᵀ + ρ I) y = r solved only to a relative cond · eps: the residual's identity
            # Z x − b = −ρ y then drifts (1.5 % of the task error at |Z| ~ 1e8): compute it.
            res = A.dot(x)
            res -= b
            return Solution(x, WorkingSet(state, ()), 0.5 * float(res.dot(res)), True)
        return Solution(x, WorkingSet(state, ()), 0.5 * rho * rho * float(y.dot(y)), True)
    free, _, free_index = _layout(state)
    if not free:
        x = np.array(values)
        res = A.dot(x)
        res -= b
        g = A.T.dot(res)
        g += rho * x
        gl = g.tolist()
        an2 = p.scale * n
        size = an2 * max(max(values), -min(values)) + math.sqrt(an2 * float(b.dot(b)))
        if any(s * gl[i] > 1e-12 * size + 1e-300 for i, s in enumerate(state)):
            return None
        return Solution(x, WorkingSet(state, ()), 0.5 * float(res.dot(res)), True)
    Af = A.T.take(free_index, 0).T  # F-ordered as A[:, free] is: the products below round the same
    M = Af.T.dot(Af)
    M.ravel()[:: len(free) + 1] += rho
    _, xf, info = dposv(M, Af.T.dot(r))
    if info != 0:
        return _try_general(p, WorkingSet(state, ()))
    for i, v in zip(free, xf.tolist(), strict=True):
        if not lo[i] <= v <= hi[i]:
            return None
        values[i] = v
    x = np.array(values)
    res = A.dot(x)
    res -= b
    g = A.T.dot(res)
    g += rho * x
    gl = g.tolist()
    an2 = p.scale * n
    size = an2 * max(max(values), -min(values)) + math.sqrt(an2 * float(b.dot(b)))
    # The free joints' stationarity residual is the solve's own rounding: a multiplier within a few
    # times it (or of eps) has no reliable sign, and the QR solve with a release test decides.
    noise = max(abs(gl[i]) for i in free)
    if noise > 1e-8 * size:
        return _try_general(p, WorkingSet(state, ()))
    mtol = max(1e-15 * size, 4.0 * noise) + 1e-300
    band = max(1e-13 * size, 16.0 * noise)
    for i, s in enumerate(state):
        if s:
            gi = s * gl[i]
            if gi > mtol:
                return None
            if gi > -band:
                return _try_general(p, WorkingSet(state, ()))
    return Solution(x, WorkingSet(state, ()), 0.5 * float(res.dot(res)), True)


def _fixed_vector(state: tuple[int, ...] | list[int], lo: list[float], hi: list[float]) -> FloatArray:
    return np.array([hi[i] if s > 0 else (lo[i] if s < 0 else 0.0) for i, s in enumerate(state)])


def _stacked(
    A: FloatArray, r: FloatArray, w: FloatArray | float, c: FloatArray | None, free: list[int]
) -> FloatArray | None:
    """``argmin ‖A_F x − r‖² + Σ w_F x² + 2 c_Fᵀ x`` by QR of ``[A_F; diag(√w_F)]`` (dgels), or None."""
    m = A.shape[0]
    k = len(free)
    stack = np.zeros((m + k, k))
    stack[:m] = A[:, free]
    rhs = np.zeros(m + k)
    rhs[:m] = r
    if isinstance(w, float):
        sw = math.sqrt(w)
        stack.ravel()[m * k :: k + 1] = sw
        if c is not None:
            rhs[m:] = -c[free] / sw
    else:
        swv = np.sqrt(w[free])
        stack.ravel()[m * k :: k + 1] = swv
        if c is not None:
            rhs[m:] = -c[free] / swv
    _, x, info = dgels(stack, rhs)
    return x[:k] if info == 0 else None


def _independent_rows(p: LeastSquaresQP, state: Sequence[int], rows: Sequence[int]) -> list[int]:
    """The rows of ``rows``, taken greedily in their order, whose restriction to the free variables
    has full row rank: each is kept if it adds a direction the kept ones do not span (to 1e-10 of
    its size)."""
    assert p.G is not None
    free = [i for i, s in enumerate(state) if not s]
    kept: list[int] = []
    basis = np.zeros((0, len(free)))
    for j in rows:
        g = p.G[j, free]
        size = float(np.abs(g).max()) if g.shape[0] else 0.0
        if not size > 0.0 or len(kept) >= len(free):
            continue
        u = g / size
        if basis.shape[0]:
            u = u - basis.T @ (basis @ u)
            u = u - basis.T @ (basis @ u)  # twice: Gram-Schmidt loses orthogonality once
        norm = float(np.sqrt(u @ u))
        if norm > 1e-10:
            kept.append(j)
            basis = np.vstack((basis, u / norm))
    return kept


def solve_working_set(p: LeastSquaresQP, ws: WorkingSet) -> FloatArray | None:
    """The minimiser of ``p`` with the working set's constraints held as equalities.

    Parameters
    ----------
    p
        The step QP.
    ws
        The working set (fixed variables sit exactly on their bound).

    Returns
    -------
    x : ndarray or None
        ``(nx,)`` the minimiser ``(dq, σ)`` (joint steps [rad], then the slacks), or None when the
        equality-constrained problem has no unique solution (dependent rows in the working set, more
        rows than free variables) or LAPACK fails.
    """
    state, rows = ws
    lo = p.lb.tolist()
    hi = p.ub.tolist()
    nx = len(lo)
    fixed = any(state)
    free = [i for i in range(nx) if not state[i]]
    xfix = _fixed_vector(state, lo, hi) if fixed else None
    if not free:
        return xfix if not rows else None
    A = p.A
    r = p.b - A @ xfix if xfix is not None else p.b
    w, c = p.w, p.c
    m = A.shape[0]
    x: FloatArray | None = None
    if not rows:
        if isinstance(w, float) and c is None and len(free) >= m:
            Am = A * _layout(tuple(state))[1] if fixed else A
            solved = _dual(Am, A, r, w)
            if solved is not None:
                x = Am.T.dot(solved[0])
        if x is None:
            xf = _stacked(A, r, w, c, free)
            if xf is None:
                return None
            x = np.zeros(nx)
            x[free] = xf
    else:
        G, h = p.G, p.h
        assert G is not None and h is not None
        R = list(rows)
        if len(R) > len(free) or (len(R) > 1 and len(_independent_rows(p, state, R)) < len(R)):
            # Dependent rows (parallel or repeated ones): no unique multipliers, and LAPACK's
            # equality-constrained solve of a rank-deficient system is not the minimiser.
            return None
        GR = G[R]
        B = GR[:, free]
        d = h[R] - (GR @ xfix if xfix is not None else 0.0)
        k = len(free)
        Aa = np.zeros((m + k, k))
        Aa[:m] = A[:, free]
        cc = np.zeros(m + k)
        cc[:m] = r
        swv = np.full(k, math.sqrt(w)) if isinstance(w, float) else np.sqrt(w[free])
        Aa.ravel()[m * k :: k + 1] = swv
        if c is not None:
            cc[m:] = -c[free] / swv
        try:
            *_, xf, info = dgglse(Aa, B, cc, d)
        except ValueError:
            return None
        if info != 0 or not np.isfinite(xf).all():
            return None
        x = np.zeros(nx)
        x[free] = xf
    if xfix is not None:
        x += xfix
    return x


def _gradient(p: LeastSquaresQP, x: FloatArray) -> tuple[FloatArray, FloatArray]:
    """The residual ``A x − b`` and the gradient ``Aᵀ(A x − b) + w x + c``."""
    res = p.A @ x - p.b
    g = p.A.T @ res
    g += p.w * x
    if p.c is not None:
        g += p.c
    return res, g


def _wrong_slack(
    p: LeastSquaresQP, xs: list[float], gl: list[float], state: tuple[int, ...] | list[int], lam_abs: FloatArray | None
) -> int:
    """The slack at a bound whose multiplier has the wrong sign, measured on its own scale (-1: none).

    A soft row set's slack has no task rows: its gradient is ``w σ − Σ λ_r`` over its active rows, so
    its rounding is that of those terms, not of ``‖A‖`` (which sets the joints' tolerance and can be
    1e14 times larger on a badly scaled problem, where it hid a slack that should rise). ``lam_abs``
    is ``|G_Rᵀ| |λ|`` per variable (None without rows)."""
    w = p.w
    worst, ratio = -1, 1.0
    for i in range(p.n, len(xs)):
        s = state[i]
        if not s:
            continue
        wi = w if isinstance(w, float) else float(w[i])
        scale = abs(wi * xs[i]) + (0.0 if lam_abs is None else float(lam_abs[i]))
        if p.c is not None:
            scale += abs(float(p.c[i]))
        tol = 1e-12 * scale + 1e-300
        r = s * gl[i] / tol
        if r > ratio:
            worst, ratio = i, r
    return worst


def _tolerances(p: LeastSquaresQP, xs: list[float]) -> tuple[float, float]:
    """Rounding scales of the gradient: ``(multiplier tolerance, stationarity tolerance)``.

    Rounding in the gradient ``g_i = A_iᵀ(A x − b) + w_i x_i + c_i`` is about
    ``eps (|A_i|ᵀ(|A| |x| + |b|) + |w_i x_i| + |c_i|)``; the largest of these over the variables
    sets the scale (with absolute values, so a large step on a joint whose column is small does not
    inflate it: a norm bound ‖A‖² max|x| was 1e5 times too loose on a badly scaled problem, and
    certified a bound with a wrong-signed multiplier). A few times it tells a wrong-sign multiplier
    from noise, even along directions whose curvature is only ρ. Stationarity of the free variables
    is checked far more loosely: the dual Cholesky solve squares the condition number, and a
    gradient that small changes the objective only in the second order.
    """
    x = np.abs(np.asarray(xs))
    absA = np.abs(p.A)
    size_v = absA.T @ (absA @ x + np.abs(p.b))
    size_v += np.abs(p.w * x)
    if p.c is not None:
        size_v += np.abs(p.c)
    size = float(size_v.max())
    return 1e-15 * size + 1e-300, 1e-8 * size + 1e-300


def try_working_set(p: LeastSquaresQP, ws: WorkingSet) -> Solution | None:
    """The optimum of ``p`` if the working set is its active set, else None.

    Solves on the working set (`solve_working_set`) and checks the KKT conditions: free variables
    inside the box, rows outside the working set satisfied, the free variables stationary, and every
    multiplier of the right sign (within rounding; an ambiguous one is settled by `release_test`).

    Parameters
    ----------
    p
        The step QP.
    ws
        A guess of its active set (from the last period, or read off a backend's answer).

    Returns
    -------
    Solution or None
        The verified optimum, with fixed variables exactly on their bounds.
    """
    if p.G is None and p.c is None and isinstance(p.w, float):
        return _try_box_ridge(p, ws.state)
    if p.box is not None and not ws.rows and all(s <= 0 for s in ws.state[p.n :]):
        # No row in the working set: the box optimum, if it meets every row (soft rows with zero
        # slack), is the optimum (the rows' multipliers and the slacks are zero).
        inner = _try_box_ridge(p.box, ws.state[: p.n])
        if inner is not None:
            assert p.G is not None and p.h is not None
            x = inner.x
            if p.lb.shape[0] != p.n:
                x = np.concatenate((x, np.zeros(p.lb.shape[0] - p.n)))
            gap = p.G.dot(x)
            gap -= p.h
            if gap.max() <= 0.0:
                state = inner.working_set.state + (-1,) * (p.lb.shape[0] - p.n)
                return Solution(x, WorkingSet(state, ()), inner.task_error)
    return _try_general(p, ws)


def _try_general(p: LeastSquaresQP, ws: WorkingSet) -> Solution | None:
    """`try_working_set` for any problem: QR (or RQ with rows) solves and a release test."""
    state, rows = ws
    lo = p.lb.tolist()
    hi = p.ub.tolist()
    for i, s in enumerate(state):
        if s and not math.isfinite(hi[i] if s > 0 else lo[i]):
            return None
    x = solve_working_set(p, ws)
    if x is None:
        return None
    xs = x.tolist()
    if not math.isfinite(sum(xs)):
        return None
    for i, s in enumerate(state):
        if not s and (xs[i] < lo[i] or xs[i] > hi[i]):
            return None
    res, g = _gradient(p, x)
    gl = g.tolist()
    mtol, stol = _tolerances(p, xs)
    lam: FloatArray | None = None
    norms: FloatArray | None = None  # of the working set's rows, with their multipliers
    G = p.G
    if G is not None:
        assert p.h is not None
        Gx = (G @ x - p.h).tolist()
        active = set(rows)
        for j, v in enumerate(Gx):
            if j not in active and v > ACTIVE_TOL * (1.0 + abs(p.h[j])):
                return None
        if rows:
            free = [i for i, s in enumerate(state) if not s]
            GR = G[list(rows)]
            # The rows' multipliers: least squares on the free variables' stationarity, by QR (dgels;
            # numpy's lstsq, an SVD, would cost several times more). QR assumes the working set's rows
            # restricted to the free variables have full rank: dgels refuses an exactly dependent set
            # (info > 0, the working set is refused); a nearly dependent one gives huge multipliers,
            # whose signs the checks below then refuse, as they did with lstsq.
            _, sol, info = dgels(GR[:, free].T, -g[free])
            if info != 0:
                return None
            lam = sol[: len(rows)]
            g = g + GR.T @ lam
            gl = g.tolist()
            norms = np.sqrt((GR * GR).sum(axis=1))
    # The sign of a multiplier is only known to the solve's own rounding, which the free variables'
    # stationarity residual shows: a multiplier within a few times that is settled by a release test.
    noise = 0.0
    for i, s in enumerate(state):
        if s == 0:
            gi = abs(gl[i])
            if gi > stol:
                return None
            if gi > noise:
                noise = gi
    band = max(1e6 * mtol, 16.0 * noise)
    mtol = max(mtol, 4.0 * noise)
    if lam is not None:
        # A row's multiplier times its row's norm is a gradient component: the same tolerance.
        assert norms is not None
        if (lam * norms < -mtol).any():
            return None
    ambiguous = []
    for i, s in enumerate(state):
        if s == 0:
            continue
        gi = gl[i]
        if s * gi > mtol:
            return None
        if abs(gi) <= band:
            ambiguous.append(i)
    if ambiguous and not rows and release_test(p, xs, state, ambiguous) >= 0:
        return None
    if len(xs) > p.n:
        lam_abs = None if lam is None or G is None else np.abs(G[list(rows)]).T @ np.abs(lam)
        if _wrong_slack(p, xs, gl, state, lam_abs) >= 0:
            return None  # a slack should leave its bound: not the optimum
    return Solution(x, ws, _task_error(p, res))


def release_test(p: LeastSquaresQP, xs: list[float], state: tuple[int, ...] | list[int], candidates: list[int]) -> int:
    """A bound among ``candidates`` that is not really active, or -1.

    A multiplier within a few orders of rounding of zero has no reliable sign: along directions
    whose curvature is only ρ it is tiny although the bound is wrong. Its sign is that of the move
    the variable makes when released, which the accurate QR solve does give: release each candidate
    in turn and report the first that moves off its bound into the box.

    Parameters
    ----------
    p
        The step QP (box only: no rows in the working set).
    xs
        The current point, fixed variables on their bounds.
    state
        Its working set's states.
    candidates
        Fixed variables whose multiplier is ambiguous.

    Returns
    -------
    int
        The index of a bound to release, or -1 if all candidates stay.
    """
    nx = len(xs)
    for i in candidates:
        trial = list(state)
        trial[i] = 0
        free = [j for j in range(nx) if trial[j] == 0]
        r = p.b - p.A @ np.array([0.0 if trial[j] == 0 else xs[j] for j in range(nx)])
        xf = _stacked(p.A, r, p.w, p.c, free)
        if xf is None:
            continue
        moved = float(xf[free.index(i)]) - xs[i]
        if (state[i] > 0 and moved < 0.0) or (state[i] < 0 and moved > 0.0):
            return i
    return -1


def working_set_of(p: LeastSquaresQP, x: FloatArray, *, tol: float | None = None) -> WorkingSet:
    """The working set read off an approximate answer: variables and rows within ``tol`` of their bound.

    Parameters
    ----------
    p
        The step QP.
    x
        ``(nx,)`` an answer (a backend's), possibly a little outside the box.
    tol
        Distance counted as on the bound; default ``1e-5 · min(ub − lb, 1) + 1e-12`` per variable,
        and ``1e-7 · (1 + |h|)`` per row.

    Returns
    -------
    WorkingSet
    """
    lo = p.lb.tolist()
    hi = p.ub.tolist()
    state = []
    for v, low, high in zip(x.tolist(), lo, hi, strict=True):
        near = tol if tol is not None else 1e-5 * min(high - low, 1.0) + 1e-12
        if v >= high - near:
            state.append(1)
        elif v <= low + near:
            state.append(-1)
        else:
            state.append(0)
    rows: tuple[int, ...] = ()
    if p.G is not None:
        assert p.h is not None
        gap = p.G @ x - p.h
        near_rows = (tol if tol is not None else 1e-7) * (1.0 + np.abs(p.h))
        rows = tuple(int(j) for j in np.flatnonzero(gap >= -near_rows))
    return WorkingSet(tuple(state), rows)


#: Free-variable gradient, in multiples of the multiplier tolerance, above which the polish refines
#: a working set's solve before reading its multipliers.
REFINE_NOISE = 1e3


def _refined(p: LeastSquaresQP, ws: WorkingSet, x: FloatArray) -> FloatArray:
    """``x``, a working set's minimiser, after one step of iterative refinement (or ``x`` itself if
    the correction fails).

    On a badly scaled problem (``|Z|`` ~1e7 beside a slack weight ~1e-2) the working set's solve
    leaves a gradient far above rounding on its free variables, which the loose stationarity check
    lets pass (a 0.4 % worse objective was certified so). The correction solves the same working
    set for the shifted problem ``x + d`` (residual ``b − A x``, linear term ``c + w x``, box and rows
    moved by ``x``), whose right-hand sides are the errors left: it gains the accuracy the first
    solve lost to their size."""
    res = p.b - p.A @ x
    c = p.w * x if p.c is None else p.c + p.w * x
    h = None if p.G is None or p.h is None else p.h - p.G @ x
    shifted = p._replace(b=res, c=c, lb=p.lb - x, ub=p.ub - x, h=h, box=None)
    d = solve_working_set(shifted, ws)
    if d is None or not math.isfinite(float(d.sum())):
        return x
    return x + d


def polish(p: LeastSquaresQP, x0: FloatArray, *, max_iter: int | None = None) -> Solution | None:
    """The exact optimum by primal active-set iterations warm-started from an approximate answer.

    Starting from ``x0`` (clipped into the box) with the working set of constraints it (nearly)
    meets, each iteration solves on the working set, then either steps to the nearest blocking
    constraint (adding it) or, at the working set's optimum, drops the constraint whose multiplier
    has the wrong sign; it stops when the KKT conditions hold. A backend that found the right active
    set needs one iteration. Step lengths are only computed toward a bound the step moves to, from
    a point inside the box, so no division by zero can occur.

    Parameters
    ----------
    p
        The step QP.
    x0
        ``(nx,)`` the starting answer (finite).
    max_iter
        Iteration limit; default ``4 (nx + rows) + 2``.

    Returns
    -------
    Solution or None
        The verified optimum, or None if the iterations do not converge, a working set is
        degenerate, or the rows cannot be met from ``x0``.
    """
    lo = p.lb.tolist()
    hi = p.ub.tolist()
    nx = len(lo)
    G, h = p.G, p.h
    nrows = 0 if h is None else int(h.shape[0])
    x = np.minimum(np.maximum(x0, p.lb), p.ub)
    ws = working_set_of(p, x)
    state = list(ws.state)
    rows = list(ws.rows)
    xs = x.tolist()
    for i, s in enumerate(state):
        if s:
            xs[i] = hi[i] if s > 0 else lo[i]
    limit = max_iter if max_iter is not None else 4 * (nx + nrows) + 2
    for iteration in range(limit):
        t = solve_working_set(p, WorkingSet(tuple(state), tuple(rows)))
        if t is None and not iteration and rows:
            # The rows read off the start are dependent (parallel or repeated rows, or more than the
            # free variables): start from an independent subset of them, tightest first (most
            # violated relative to its scale, so of two parallel rows the one kept implies the
            # other), or from none. Any subset of the constraints active at a feasible start is a
            # valid working set; the others are added back where they block.
            assert G is not None and h is not None
            xa = np.array(xs)
            tight = (G[rows] @ xa - h[rows]) / (np.abs(G[rows]) @ np.abs(xa) + np.abs(h[rows]) + 1e-300)
            order = [rows[k] for k in np.argsort(-tight, kind="stable").tolist()]
            rows = sorted(_independent_rows(p, state, order))
            t = solve_working_set(p, WorkingSet(tuple(state), tuple(rows)))
            if t is None and rows:
                rows = []
                t = solve_working_set(p, WorkingSet(tuple(state), ()))
        if t is None:
            return None
        tl = t.tolist()
        alpha, block, block_row = 1.0, -1, -1
        for i in range(nx):
            if state[i]:
                continue
            ti, xi = tl[i], xs[i]
            if ti > hi[i] and ti > xi:
                frac = (hi[i] - xi) / (ti - xi)
            elif ti < lo[i] and ti < xi:
                frac = (lo[i] - xi) / (ti - xi)
            else:
                continue
            if frac < alpha:
                alpha, block, block_row = frac, i, -1
        if G is not None and h is not None and nrows:
            xa = np.array(xs)
            direction = t - xa
            Gd = (G @ direction).tolist()
            # A row the working set's rows span has G d = 0 along their null space: rounding leaves
            # it a tiny positive G d that would add it as a (dependent, unsolvable) blocking row.
            noise = (1e-12 * (np.abs(G) @ np.abs(direction))).tolist()
            gap = (h - G @ xa).tolist()
            active = set(rows)
            for j in range(nrows):
                if j in active or Gd[j] <= noise[j]:
                    continue
                frac = max(gap[j], 0.0) / Gd[j]
                if frac < alpha and (not rows or len(_independent_rows(p, state, [*rows, j])) > len(rows)):
                    # (A row the working set's rows span is constant on their affine set, where it
                    # held at the start: it cannot block, whatever rounding says of G d.)
                    alpha, block, block_row = frac, -1, j
        if block >= 0 or block_row >= 0:
            a = min(max(alpha, 0.0), 1.0)
            xs = [min(max(xs[i] + a * (tl[i] - xs[i]), lo[i]), hi[i]) for i in range(nx)]
            if block >= 0:
                if tl[block] > hi[block]:
                    state[block], xs[block] = 1, hi[block]
                else:
                    state[block], xs[block] = -1, lo[block]
            else:
                rows = sorted({*rows, block_row})
            continue
        xs = [min(max(v, lo[i]), hi[i]) if not state[i] else v for i, v in enumerate(tl)]
        for attempt in (0, 1):
            xa = np.array(xs)
            _, g = _gradient(p, xa)
            mtol, stol = _tolerances(p, xs)
            lam_wrong, lam_row = mtol, -1
            if rows:
                assert G is not None
                free = [i for i in range(nx) if not state[i]]
                GR = G[rows]
                lam = np.asarray(np.linalg.lstsq(GR[:, free].T, -g[free], rcond=None)[0], dtype=np.float64)
                g = g + GR.T @ lam
                # A row's multiplier times its row's norm is a gradient component: compared with the
                # bounds' multipliers and their tolerance in the same units (a bare multiplier of a row
                # of norm 1e3 within mtol was taken for noise, and a wrong-signed row kept).
                scaled = lam * np.sqrt((GR * GR).sum(axis=1))
                for k, v in enumerate(scaled.tolist()):
                    if -v > lam_wrong:
                        lam_wrong, lam_row = -v, rows[k]
            gl = g.tolist()
            noise = max((abs(gl[i]) for i in range(nx) if not state[i]), default=0.0)
            if attempt or noise <= REFINE_NOISE * mtol:
                break
            # The working set's solve left its free variables a gradient far above rounding (a
            # badly scaled problem): one step of iterative refinement, then the checks again.
            refined = _refined(p, WorkingSet(tuple(state), tuple(rows)), xa).tolist()
            xs = [min(max(v, lo[i]), hi[i]) if not state[i] else v for i, v in enumerate(refined)]
        if noise > stol:
            # The working set's solve is not stationary on its free variables (an ill-conditioned or
            # inconsistent set of rows): its multipliers mean nothing, and a tolerance widened by that
            # residual would pass a point that is not the optimum. No certificate: give up.
            return None
        mtol = max(mtol, 4.0 * noise)
        worst, wrong = -1, mtol
        for i in range(nx):
            s = state[i]
            if s and s * gl[i] > wrong:
                worst, wrong = i, s * gl[i]
        if lam_row >= 0 and lam_wrong >= wrong:
            rows.remove(lam_row)
            continue
        if worst < 0 and nx > p.n:
            worst = _wrong_slack(p, xs, gl, state, np.abs(G[rows]).T @ np.abs(lam) if rows and G is not None else None)
        if worst < 0 and not rows:
            ambiguous = [i for i in range(nx) if state[i] and abs(gl[i]) <= 1e6 * mtol]
            worst = release_test(p, xs, state, ambiguous) if ambiguous else -1
        if worst < 0:
            if G is not None and h is not None and nrows:
                gap = G @ xa - h
                if float((gap / (np.abs(G) @ np.abs(xa) + np.abs(h) + 1e-300)).max()) > ROW_TOL:
                    # The start broke a row the working set left out (a backend's answer that failed,
                    # outside the rows): the iterations keep feasibility, they cannot restore it.
                    return None
            res, _ = _gradient(p, xa)
            return Solution(xa, WorkingSet(tuple(state), tuple(rows)), _task_error(p, res))
        state[worst] = 0
    return None
