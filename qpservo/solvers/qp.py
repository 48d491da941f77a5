"""qpservo's controller: the step as a bounded least-squares QP, solved by a real QP solver.

    minimise ½‖Z dq − dU‖² + ½ρ‖dq‖²   subject to  lb <= dq <= ub   (and any ``G dq <= h``)

ρ is ``regularization`` times the mean diagonal of ``ZᵀZ`` (1e-13 by default): small enough that
with no bound active the answer, ``Zᵀ(ZZᵀ + ρI)⁻¹dU``, is the least-norm pseudo-inverse step to
within ``ρ/σ_min²`` relative (it is shrunk by ``ρ/(σ_i² + ρ)`` along each singular direction of
``Z``): below 1e-6 for the PA10's three-point task at Home (a test checks it), more near
configurations where ``Z`` is close to singular and the pseudo-inverse step itself blows up.

Numerics
--------
Image Jacobians of three close points are ill-conditioned (cond(Z) ≈ 3600 on the PA10 at Home),
and with so small a ρ the Hessian ``ZᵀZ + ρI`` is numerically singular: no backend can work on it.
So the backend gets the problem divided by the mean diagonal of ``ZᵀZ`` (a Hessian of order 1) and
regularised with ``solver_regularization`` (1e-9 by default, condition number about 1e9), and
its answer only serves to find the active set. Two exact steps make the answer that of the stated
QP whatever the backend:

1. *Unconstrained check.* The QP is convex, so if its unconstrained minimiser, computed from a QR
   factorisation of ``[Z; √ρ I]`` (no squared conditioning), lies inside the bounds it is the
   solution; the backend is not called (``Step.iterations == 0``). After a step that ended on a bound
   the check is skipped (the next step usually binds too). Disable with ``unconstrained_check=False``.
2. *Active-set polish.* Otherwise primal active-set iterations warm-started from the backend's
   answer (free joints solved exactly by the same QR solve) stop when the KKT conditions of the
   stated QP hold: one iteration when the backend's active set was right. A multiplier within
   rounding of zero is tested by releasing its bound. If they do not converge, the backend's answer
   is kept. Disable with ``polish=False``. With ``LinearInequality`` rows there is no polish: the
   answer is the backend's, to its tolerance (daqp, an active-set solver, is exact; OSQP and ProxQP
   can be off by 1e-3 rad along weak directions).

Safety: the returned step is always finite and inside ``[lb, ub]``. A backend overshoot beyond
1e-9 rad is projected back (status ``projected``); a failure or infeasible problem falls back to the
clipped least-norm step (status ``fallback``), with the reason in ``Step.message``.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence

import numpy as np

from .._validation import FloatArray, as_finite_float, positive_float
from ..bounds import Bounds
from ..errors import RangeError, SolverError
from .backends import QPBackend, make_backend
from .base import CheckedSolver, Step, StepStatus, check_problem, finish_step
from .linalg import Buffers, ridge
from .pinv import least_norm_step
from .problem import LinearInequality, QPProblem, QuadraticTerm, _mean_diagonal, build_qp

__all__ = ["QP"]

log = logging.getLogger(__name__)

PROJECTION_TOL = 1e-9
"""Overshoot of a bound [rad] above which a projection is reported in the status."""


class QP(CheckedSolver):
    """Bounded least-squares step solved by a QP backend with a persistent, warm-started workspace.

    Parameters
    ----------
    backend
        ``"daqp"``, ``"proxqp"``, ``"osqp"``, any installed qpsolvers solver name, or
        ``"qpsolvers:NAME"``; see `qpservo.solvers.available_backends`.
    regularization
        Relative weight of ``½ρ‖dq‖²`` in the stated objective: ρ = ``regularization`` × mean
        diagonal of ``ZᵀZ`` [px²/rad²].
    solver_regularization
        The same weight in the (scaled) problem handed to the backend, ``>= regularization``: large
        enough for the backend's numerics; the polish then makes the answer that of ``regularization``.
    tolerance
        Backend tolerance (feasibility/optimality, in the solver's own sense).
    terms
        Extra objective terms (`QuadraticTerm`). With terms there is no unconstrained check and no
        polish: the answer is the backend's, for ``solver_regularization``.
    constraints
        Extra inequality rows (`LinearInequality`).
    unconstrained_check
        Return the unconstrained minimiser without calling the backend when it is feasible.
    polish
        Re-solve the free joints exactly once the backend has found the active set.
    strict
        Raise `SolverError` (carrying the problem) instead of falling back.
    """

    def __init__(
        self,
        backend: str = "daqp",
        *,
        regularization: float = 1e-13,
        solver_regularization: float = 1e-9,
        tolerance: float = 1e-10,
        terms: Sequence[QuadraticTerm] = (),
        constraints: Sequence[LinearInequality] = (),
        unconstrained_check: bool = True,
        polish: bool = True,
        strict: bool = False,
    ) -> None:
        reg = positive_float(regularization, "regularization", what="a relative weight")
        sreg = as_finite_float(solver_regularization, "solver_regularization")
        if sreg < reg:
            raise RangeError(f"solver_regularization: expected a weight >= regularization = {reg}, got {sreg}")
        tol = positive_float(tolerance, "tolerance", what="a tolerance")
        self.backend: QPBackend = make_backend(backend, tolerance=tol)
        self.backend_name = backend
        self.name = f"qp-{backend.strip().lower()}"
        self.regularization = reg
        self.solver_regularization = sreg
        self.tolerance = tol
        self.terms = tuple(terms)
        self.constraints = tuple(constraints)
        self.unconstrained_check = unconstrained_check
        self.polish = polish
        self.strict = strict
        self._last: FloatArray | None = None
        self._was_active = False
        self._buffers: Buffers = {}

    def build(self, Z: FloatArray, dU: FloatArray, bounds: Bounds) -> QPProblem:
        """The `QPProblem` handed to the backend for ``(Z, dU, bounds)``."""
        Za, dUa = check_problem(Z, dU, bounds)
        return build_qp(
            Za, dUa, bounds, regularization=self.solver_regularization, terms=self.terms, constraints=self.constraints
        )

    def solve_trusted(self, Z: FloatArray, dU: FloatArray, bounds: Bounds) -> Step:
        """``solve`` without the argument checks, for callers that built ``(Z, dU, bounds)`` themselves."""
        t0 = time.perf_counter()
        Za, dUa = Z, dU
        simple = not self.terms
        scale = _mean_diagonal(Za)
        rho = self.regularization * scale
        lb, ub = bounds.lb, bounds.ub
        # After a step on its bounds the next one usually is too: then go straight to the backend
        # (the polish would find an unconstrained optimum anyway).
        if self.unconstrained_check and simple and not self._was_active:
            x = _regularized_least_norm(Za, dUa, rho, self._buffers)
            if x is not None and bool((x >= lb).all() and (x <= ub).all()) and self._rows_ok(x):
                self._last = x
                return finish_step(Za, dUa, bounds, x, StepStatus.OPTIMAL, t0, iterations=0)
        problem = build_qp(
            Za,
            dUa,
            bounds,
            regularization=self.solver_regularization,
            terms=self.terms,
            constraints=self.constraints,
            scale=scale,
        )
        result = self.backend.solve(problem, x0=self._last)
        x = result.x
        message = ""
        usable = x is not None and x.shape == (problem.n,) and math.isfinite(float(x @ x))
        if usable and not result.ok and self.polish and simple and problem.m == 0:
            # A backend that stopped short ("solved inaccurate", iteration limit) may still have found
            # the active set: the exact polish verifies the KKT conditions, or the step falls back.
            assert x is not None
            verified = _polish(Za, dUa, problem, x, rho, self._buffers)
            if verified is not None:
                message = f"{self.backend.name}: {result.status}; answer completed and verified by the exact polish"
                result = result._replace(ok=True)
                x = verified[0]
        if not result.ok or x is None or not usable:
            if x is not None and x.shape == (problem.n,) and not np.isfinite(x).all():
                why = f"{self.backend.name} returned a non-finite answer (status: {result.status})"
            else:
                why = f"{self.backend.name} failed: {result.status}"
            if self.strict:
                raise SolverError(why, problem=problem)
            log.warning("%s; falling back to the clipped least-norm step", why)
            self._last = None
            dq = bounds.clip(least_norm_step(Za, dUa))
            return finish_step(
                Za, dUa, bounds, dq, StepStatus.FALLBACK, t0, fallback=True, iterations=result.iterations, message=why
            )
        polished = None
        if self.polish and simple and problem.m == 0 and not message:
            polished = _polish(Za, dUa, problem, x, rho, self._buffers)
        status = StepStatus.OPTIMAL
        if polished is not None:
            # Exactly inside the box by construction, and its active set and task error are known.
            x, active, objective = polished
            self._last = x
            self._was_active = active > 0
            return Step(
                dq=x,
                status=status,
                solve_time=time.perf_counter() - t0,
                objective=objective,
                active_bounds=active,
                iterations=result.iterations,
                message=message,
            )
        else:
            overshoot = max(float((lb - x).max()), float((x - ub).max()), 0.0)
            if overshoot > PROJECTION_TOL:
                status = StepStatus.PROJECTED
                message = f"{self.backend.name} overshot a bound by {overshoot:.3g} rad; projected into [lb, ub]"
            x = np.minimum(np.maximum(x, lb), ub)
        self._last = x
        step = finish_step(Za, dUa, bounds, x, status, t0, iterations=result.iterations, message=message)
        self._was_active = step.active_bounds > 0
        return step

    def _rows_ok(self, x: FloatArray) -> bool:
        return all(bool((c.G @ x <= c.h).all()) for c in self.constraints)

    def reset(self) -> None:
        """Forget the warm start and drop the backend workspace."""
        self._last = None
        self._was_active = False
        self.backend.reset()

    def __repr__(self) -> str:
        return (
            f"QP(backend={self.backend_name!r}, regularization={self.regularization!r}, "
            f"solver_regularization={self.solver_regularization!r})"
        )


def _regularized_least_norm(
    Z: FloatArray, dU: FloatArray, rho: float, buffers: Buffers | None = None
) -> FloatArray | None:
    """``Zᵀ (Z Zᵀ + ρ I)⁻¹ dU`` = ``argmin ‖Z x − dU‖² + ρ‖x‖²``, accurately (`ridge`), or None."""
    if Z.shape[0] == 0:
        return np.zeros(Z.shape[1])
    return ridge(Z, dU, rho, buffers)


def _polish(
    Z: FloatArray, dU: FloatArray, p: QPProblem, x: FloatArray, rho: float, buffers: Buffers | None = None
) -> tuple[FloatArray, int, float] | None:
    """Make the backend's answer exact: primal active-set iterations warm-started from it.

    Starting from ``x`` with the working set of joints on (within a small tolerance of) a bound,
    each iteration solves the free joints exactly (`ridge`), then either steps to the nearest
    blocking bound (adding it) or, if the point is feasible, drops the bound whose multiplier has
    the wrong sign; it stops when the KKT conditions hold (Nocedal & Wright, Numerical
    Optimization, §16.3). A backend that found the right active set needs one iteration.

    Returns ``(dq, joints on a bound, ½‖Z dq − dU‖²)``, or None if it does not converge in ``4n``
    iterations. The bookkeeping runs on Python floats: for a handful of joints that is faster
    than numpy.
    """
    lo = p.lb.tolist()
    hi = p.ub.tolist()
    xs = x.tolist()
    n = len(xs)
    # state: +1 on the upper bound, -1 on the lower bound, 0 free.
    state = [0] * n
    for i in range(n):
        low, high, v = lo[i], hi[i], xs[i]
        near = 1e-5 * min(high - low, 1.0) + 1e-12
        if v >= high - near:
            state[i], xs[i] = 1, high
        elif v <= low + near:
            state[i], xs[i] = -1, low
    # Rounding in the gradient is about eps ‖Z‖ (‖Z‖ ‖x‖ + ‖dU‖): a few times that tells a
    # wrong-sign multiplier from noise, even along directions whose curvature is only ρ.
    zn2 = p.scale * n
    dun = math.sqrt(zn2 * float(dU @ dU))
    for _ in range(4 * n + 2):
        free = [i for i in range(n) if state[i] == 0]
        target = xs
        if free:
            if len(free) < n:
                r = dU - Z @ np.array([xs[i] if state[i] else 0.0 for i in range(n)])
                xf = ridge(Z[:, free], r, rho, buffers)
            else:
                xf = ridge(Z, dU, rho, buffers)
            if xf is None:
                return None
            target = list(xs)
            for i, v in zip(free, xf.tolist(), strict=True):
                target[i] = v
        # Largest feasible fraction of the step, and the bound that blocks it.
        alpha, block = 1.0, -1
        for i in free:
            t = target[i]
            if t > hi[i]:
                frac = (hi[i] - xs[i]) / (t - xs[i])
            elif t < lo[i]:
                frac = (lo[i] - xs[i]) / (t - xs[i])
            else:
                continue
            if frac < alpha:
                alpha, block = frac, i
        if block >= 0:
            a = max(alpha, 0.0)
            xs = [xs[i] + a * (target[i] - xs[i]) for i in range(n)]
            if target[block] > hi[block]:
                state[block], xs[block] = 1, hi[block]
            else:
                state[block], xs[block] = -1, lo[block]
            continue
        xs = target
        xa = np.array(xs)
        res = Z @ xa - dU
        fixed = [i for i in range(n) if state[i] != 0]
        if not fixed:
            return xa, 0, 0.5 * float(res @ res)
        # Multipliers: on an upper bound the gradient must be <= 0, on a lower bound >= 0.
        g = (Z.T @ res + rho * xa).tolist()
        gtol = 1e-15 * (zn2 * max(-min(xs), max(xs)) + dun) + 1e-300
        worst, wrong = -1, gtol
        for i in fixed:
            w = g[i] if state[i] > 0 else -g[i]
            if w > wrong:
                worst, wrong = i, w
        if worst < 0:
            ambiguous = [i for i in fixed if abs(g[i]) <= 1e6 * gtol]
            worst = _release_test(Z, dU, rho, xs, state, ambiguous) if ambiguous else -1
            if worst < 0:
                return xa, len(fixed), 0.5 * float(res @ res)
        state[worst] = 0
    return None


def _release_test(
    Z: FloatArray, dU: FloatArray, rho: float, xs: list[float], state: list[int], candidates: list[int]
) -> int:
    """A bound among ``candidates`` that is not really active, or -1.

    A multiplier within a few orders of rounding of zero has no reliable sign: along directions
    whose curvature is only ρ it is tiny although the bound is wrong. Its sign is that of the move
    the joint makes when released, which the accurate QR solve does give: release each candidate
    in turn and report the first that moves off its bound into the box.
    """
    n = len(xs)
    for i in candidates:
        trial = list(state)
        trial[i] = 0
        free = [j for j in range(n) if trial[j] == 0]
        r = dU - Z @ np.array([0.0 if trial[j] == 0 else xs[j] for j in range(n)])
        xf = ridge(Z[:, free], r, rho)
        if xf is None:
            continue
        moved = float(xf[free.index(i)]) - xs[i]
        if (state[i] > 0 and moved < 0.0) or (state[i] < 0 and moved > 0.0):
            return i
    return -1
