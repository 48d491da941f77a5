"""qpservo's controller: the step as a bounded least-squares QP, solved by a real QP solver.

    minimise ½‖Z dq − dU‖² + ½ρ‖dq‖² (+ terms)   subject to  lb <= dq <= ub  (and rows G dq <= h)

ρ is ``regularization`` times the mean diagonal of ``ZᵀZ`` (1e-13 by default): small enough that
with no bound active the answer, ``Zᵀ(ZZᵀ + ρI)⁻¹dU``, is the least-norm pseudo-inverse step to
within ``ρ/σ_min²`` relative (it is shrunk by ``ρ/(σ_i² + ρ)`` along each singular direction of
``Z``): below 1e-6 for the PA10's three-point task at Home (a test checks it), more near
configurations where ``Z`` is close to singular and the pseudo-inverse step itself blows up.

How a step is solved
--------------------
Image Jacobians of three close points are ill-conditioned (cond(Z) ≈ 3600 on the PA10 at Home),
and with so small a ρ the Hessian ``ZᵀZ + ρI`` is numerically singular: no backend can work on it
as it is. The backend gets the problem divided by the mean diagonal of ``ZᵀZ`` (a Hessian of order
1) and regularised with ``solver_regularization`` (1e-9 by default), and its answer serves to find
the active set. The answer returned is always the exact optimum of the stated problem, verified by
its KKT conditions (`qpservo.solvers.active_set`):

1. *The last period's active set.* Consecutive periods usually share their active set (no bound;
   or the same joints on their velocity bounds). The solver first solves on that working set
   exactly and checks the KKT conditions; if they hold, that is the optimum, and the backend is not
   called (``Step.iterations == 0``). The first period tries the empty set: the unconstrained
   minimiser, which is the answer whenever it lies inside the bounds. Disable with
   ``warm_active_set=False`` to call the backend every period.
2. *The backend*, warm-started, on a workspace kept while the problem's shape stays the same.
3. *Exactness.* The backend's active set, read off its answer, is solved on exactly and checked;
   if it fails (a first-order backend stopped near the answer, or overshot a bound), primal
   active-set iterations from the backend's answer (the *polish*) find the optimum
   (status ``polished`` when the raw answer was outside the box or the backend stopped short).
   Disable with ``polish=False``; the backend's answer, projected into the box, is then returned
   (status ``projected``) when it cannot be verified.

Safety: the returned step is always finite and inside ``[lb, ub]``. A backend that fails, raises,
returns nothing or garbage, or finds the problem infeasible ends in the safe step, the clipped
least-norm step (status ``fallback``); a solve that misses its deadline ends in the same step
(status ``deadline``); ``Step.message`` says why, and a warning is logged.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence

import numpy as np

from .._validation import FloatArray, Switch, as_finite_float, fixed_attribute, positive_float
from ..bounds import Bounds
from ..errors import RangeError, SolverError
from .active_set import ROW_TOL, Solution, WorkingSet, polish, try_working_set, working_set_of
from .backends import QPBackend, backend_of
from .backends.base import as_answer
from .base import CheckedSolver, Step, StepStatus, check_problem, finish_step, task_objective
from .pinv import fallback_step
from .problem import (
    LeastSquaresQP,
    LinearInequality,
    QPProblem,
    QuadraticTerm,
    assemble,
    backend_problem,
    check_constraints,
    check_terms,
    mean_diagonal,
    row_excess,
)

__all__ = ["QP"]

log = logging.getLogger(__name__)

PROJECTION_TOL = 1e-9
"""Overshoot of a bound [rad] above which a backend answer counts as outside the box."""
BOX_REGULARIZATION = 1e-9
"""The backend's relative ridge by default for a box alone."""
ROW_REGULARIZATION = 1e-6
"""The backend's relative ridge by default with rows: dual methods (daqp) work on ``G H⁻¹ Gᵀ``, which
field-of-view rows of ~1e4 px/rad make numerically singular with a smaller ridge."""


def _feasible_point(p: LeastSquaresQP) -> FloatArray:
    """A feasible point of a problem whose rows are all soft: the box point nearest zero for the
    joints, and each slack at the largest violation of its rows."""
    x = np.minimum(np.maximum(np.zeros(p.lb.shape[0]), p.lb), p.ub)
    if p.G is not None and p.h is not None and x.shape[0] > p.n:
        G, h = p.G, p.h
        gap = G[:, : p.n].dot(x[: p.n]) - h
        for j in range(p.n, x.shape[0]):
            rows = G[:, j] != 0.0
            x[j] = max(float(gap[rows].max()) + 1e-9, 0.0) if rows.any() else 0.0
    return x


#: How far past its box an exact solve's answer may be [rad] (rounding), before it is refused.
BOX_TOL = 1e-10


def _box_excess(x: FloatArray, lb: FloatArray, ub: FloatArray) -> tuple[float, float]:
    """How far ``x`` lies past the box ``[lb, ub]`` (0 or less: inside; inf for NaN), and ``max |x|``.

    A loop on Python floats: for a handful of variables it beats the numpy reductions."""
    out = -math.inf
    size = 0.0
    for v, lo, hi in zip(x.tolist(), lb.tolist(), ub.tolist(), strict=True):
        if lo <= v <= hi:
            d = max(lo - v, v - hi)
        elif v < lo:
            d = lo - v
        elif v > hi:
            d = v - hi
        else:  # NaN
            return math.inf, math.inf
        if d > out:
            out = d
        if abs(v) > size:
            size = abs(v)
    return out, size


def _broken(p: LeastSquaresQP, x: FloatArray) -> tuple[str, float]:
    """What an exact solve's answer ``x`` breaks of its problem's box and rows ("" if nothing), and
    how far it lies past its box [rad] (0 or less: inside)."""
    if x.shape[0] != p.lb.shape[0]:
        return f"an answer of {x.shape[0]} variables for {p.lb.shape[0]}", 0.0
    out, size = _box_excess(x, p.lb, p.ub)
    if size == math.inf:  # NaN or inf: the problem's numbers overflow float range (dU ~1e300, say)
        return "the answer is not finite (the problem overflows float range)", math.inf
    if out > BOX_TOL and out > BOX_TOL * (1.0 + size):
        return f"the step leaves its box by {out:.3g} rad", out
    worst = _row_excess(p, x)
    if worst > ROW_TOL:
        return f"a row is broken by {worst:.3g} of its scale", out
    return "", out


def _row_excess(p: LeastSquaresQP, x: FloatArray) -> float:
    """The largest violation of a row of ``p`` by ``x``, relative to the row's scale (0: none)."""
    if p.G is None or p.h is None or not p.h.shape[0]:
        return 0.0
    gap = p.G.dot(x) - p.h
    if float(gap.max()) <= 0.0:
        return 0.0
    scale = np.abs(p.G).dot(np.abs(x)) + np.abs(p.h) + 1e-300
    return float((gap / scale).max())


class QP(CheckedSolver):
    """Bounded least-squares step solved by a QP backend with a persistent, warm-started workspace.

    Parameters
    ----------
    backend
        ``"daqp"``, ``"proxqp"``, ``"osqp"``, any installed qpsolvers solver name, or
        ``"qpsolvers:NAME"`` (see `qpservo.solvers.available_backends`); or a `QPBackend` instance
        (your own solver, or a configured one).
    regularization
        Relative weight of ``½ρ‖dq‖²`` in the stated objective: ρ = ``regularization`` × mean
        diagonal of ``ZᵀZ`` [px²/rad²], > 0.
    solver_regularization
        The same weight in the (scaled) problem handed to the backend, ``>= regularization``: large
        enough for the backend's numerics; the exact step then makes the answer that of
        ``regularization``. Default: 1e-9 for a box alone and 1e-6 with rows (or ``regularization``,
        whichever is larger).
    tolerance
        Backend tolerance (feasibility/optimality, in the solver's own sense), > 0.
    warm_active_set
        Try the last period's active set exactly before calling the backend.
    polish
        Complete an answer the backend's active set does not verify by exact active-set iterations.
    strict
        Raise `SolverError` (carrying the problem) instead of falling back.

    Notes
    -----
    Rows and terms change every period: pass them to ``solve``. The backend's workspace is kept
    while the problem's shape (variables, rows) stays the same and set up afresh when it changes.
    """

    def __init__(
        self,
        backend: str | QPBackend = "daqp",
        *,
        regularization: float = 1e-13,
        solver_regularization: float | None = None,
        tolerance: float = 1e-10,
        warm_active_set: bool = True,
        polish: bool = True,
        strict: bool = False,
    ) -> None:
        reg = positive_float(regularization, "regularization", what="a relative weight")
        self._row_regularization = max(ROW_REGULARIZATION, reg)
        if solver_regularization is None:
            sreg = max(BOX_REGULARIZATION, reg)
        else:
            sreg = as_finite_float(solver_regularization, "solver_regularization")
            if sreg < reg:
                raise RangeError(f"solver_regularization: expected a weight >= regularization = {reg}, got {sreg}")
            self._row_regularization = sreg
        self._default_solver_regularization = solver_regularization is None
        tol = positive_float(tolerance, "tolerance", what="a tolerance")
        self._tolerance = tol
        self._last: FloatArray | None = None
        self._ws: WorkingSet | None = None
        self.backend = backend  # a name or an instance: the setter makes the backend
        self._regularization = reg
        self._solver_regularization = sreg
        self.warm_active_set = warm_active_set
        self.polish = polish
        self.strict = strict

    # -- the backend and the switches: assignable, checked ----------------------------------------
    @property
    def backend(self) -> QPBackend:
        """The QP backend. Assigning a name or a `QPBackend` checks it, renames the solver
        (``qp-NAME``) and drops the warm start; the next solve sets up the new backend's workspace."""
        return self._backend

    @backend.setter
    def backend(self, value: str | QPBackend) -> None:
        self._backend, self.backend_name = backend_of(value, tolerance=self._tolerance)
        self.name = f"qp-{self.backend_name}"
        self._last = None

    warm_active_set = Switch("Try the last period's active set exactly before calling the backend (a bool).")
    polish = Switch("Complete an unverified backend answer by exact active-set iterations (a bool).")
    strict = Switch("Raise `SolverError` instead of falling back (a bool).")

    # -- the problem's weights and the backend's tolerance: fixed ---------------------------------
    @property
    def regularization(self) -> float:
        """Relative weight of ``½ρ‖dq‖²`` in the stated objective; fixed (the rows' and the
        backend's regularisations are derived from it)."""
        return self._regularization

    @regularization.setter
    def regularization(self, value: float) -> None:
        raise fixed_attribute("regularization", self, "solver", "the backend's is derived from it")

    @property
    def solver_regularization(self) -> float:
        """Relative ridge of the problem the backend solves (box only); fixed."""
        return self._solver_regularization

    @solver_regularization.setter
    def solver_regularization(self, value: float) -> None:
        raise fixed_attribute("solver_regularization", self, "solver")

    @property
    def tolerance(self) -> float:
        """The backend's tolerance; fixed (the backend is built with it)."""
        return self._tolerance

    @tolerance.setter
    def tolerance(self, value: float) -> None:
        raise fixed_attribute("tolerance", self, "solver", "the backend is built with it")

    def build(
        self,
        Z: FloatArray,
        dU: FloatArray,
        bounds: Bounds,
        *,
        constraints: Sequence[LinearInequality] = (),
        terms: Sequence[QuadraticTerm] = (),
    ) -> QPProblem:
        """The `QPProblem` handed to the backend for these arguments (checked).

        Parameters
        ----------
        Z
            ``(2N, n)`` image Jacobian [px/rad].
        dU
            ``(2N,)`` commanded pixel change [px].
        bounds
            The box on ``dq`` [rad].
        constraints
            Inequality rows ``G dq <= h``, hard or soft.
        terms
            Extra objective terms.

        Returns
        -------
        QPProblem
            Scaled and regularised as the backend sees it.
        """
        Za, dUa = check_problem(Z, dU, bounds)
        n = Za.shape[1]
        scale = mean_diagonal(Za)
        lsq = assemble(
            Za,
            dUa,
            bounds,
            check_constraints(constraints, n),
            check_terms(terms, n),
            self._regularization * scale,
        )
        sreg = self._row_regularization if lsq.G is not None else self._solver_regularization
        return backend_problem(lsq, (sreg - self._regularization) * scale, scale)

    def solve_trusted(
        self,
        Z: FloatArray,
        dU: FloatArray,
        bounds: Bounds,
        constraints: Sequence[LinearInequality],
        terms: Sequence[QuadraticTerm],
        deadline: float | None,
    ) -> Step:
        """``solve`` without the argument checks, for callers that built the arguments themselves.

        Parameters
        ----------
        Z
            ``(2N, n)`` image Jacobian [px/rad], float64, finite (not checked).
        dU
            ``(2N,)`` commanded pixel change [px], float64, finite (not checked).
        bounds
            The box on ``dq`` [rad] (`qpservo.Bounds`, ``n`` joints).
        constraints
            Checked inequality rows ``G dq <= h`` (as `check_constraints` returns them).
        terms
            Checked objective terms (as `check_terms` returns them).
        deadline
            Time budget of the solve [s], > 0 (as `check_deadline` returns it), or None for no limit.

        Returns
        -------
        step : Step
            ``dq`` ``(n,)`` [rad], always finite and inside ``bounds``: the verified optimum, or the
            safe step (status ``fallback`` or ``deadline``) when the solve failed.

        Raises
        ------
        SolverError
            With ``strict=True``, instead of falling back (it carries the problem).
        """
        t0 = time.perf_counter()
        try:
            return self._solve(Z, dU, bounds, constraints, terms, deadline, t0)
        except SolverError:
            raise
        except Exception as exc:  # every path ends in a step: a bug or a LAPACK surprise is reported, not raised
            log.exception("QP step failed unexpectedly")
            return self._safe(
                Z, dU, bounds, None, StepStatus.FALLBACK, f"unexpected {type(exc).__name__}: {exc}", t0, 0
            )

    def _solve(
        self,
        Z: FloatArray,
        dU: FloatArray,
        bounds: Bounds,
        constraints: Sequence[LinearInequality],
        terms: Sequence[QuadraticTerm],
        deadline: float | None,
        t0: float,
    ) -> Step:
        flat = Z.ravel()
        n = Z.shape[1]
        z_scale = float(flat.dot(flat)) / n
        if not (z_scale < math.inf and float(dU.dot(dU)) < math.inf):
            # ‖Z‖² or ‖dU‖² beyond float range: no backend can work on the problem's numbers.
            why = "the problem overflows float range (‖Z‖² or ‖dU‖² is inf)"
            return self._safe(Z, dU, bounds, None, StepStatus.FALLBACK, why, t0, 0)
        scale = z_scale if z_scale > 1.0 else 1.0
        rho = self._regularization * scale
        if constraints:
            for c in constraints:
                if not c.h.shape[0]:  # a limit may give no rows this period: they constrain nothing
                    constraints = [c for c in constraints if c.h.shape[0]]
                    break
        ws = self._ws
        box_tried = False
        if constraints and not terms and self.warm_active_set and ws is not None and not ws.rows and len(ws.state) >= n:
            # The last period held no row: try the box alone, and check the rows on its answer
            # (rows it meets are inactive, soft ones with zero slack) before building the full problem.
            inner = try_working_set(assemble(Z, dU, bounds, (), (), rho, z_scale=z_scale), WorkingSet(ws.state[:n], ()))
            if inner is not None and row_excess(constraints, inner.x) <= 0.0:
                return self._box_done(Z, dU, bounds, inner, constraints, t0)
            # With no row held and every slack at 0, that working set's KKT conditions are the box's
            # and the rows' feasibility: it failed them, so it is not the optimum of the full problem
            # either, and is not tried again below (a case decided by rounding goes to the backend,
            # whose answer is verified in turn).
            box_tried = all(s < 0 for s in ws.state[n:])
        p = assemble(Z, dU, bounds, constraints, terms, rho, z_scale=z_scale)
        if box_tried and len(ws.state) != p.lb.shape[0]:  # type: ignore[union-attr]
            box_tried = False  # another shape: the working set below is a fresh one, worth a try
        if self.warm_active_set and not box_tried:
            rows = 0 if p.h is None else p.h.shape[0]
            if ws is None or len(ws.state) != p.lb.shape[0] or max(ws.rows, default=-1) >= rows:
                # A working set of another problem's shape (joints, slacks or rows) says nothing here.
                ws = WorkingSet((0,) * p.lb.shape[0], ())
            solution = try_working_set(p, ws)
            if solution is not None:
                return self._done(Z, dU, bounds, p, solution, StepStatus.OPTIMAL, t0, 0, "")
        sreg = self._row_regularization if p.G is not None else self._solver_regularization
        problem = backend_problem(p, (sreg - self._regularization) * scale, scale)
        budget = None if deadline is None else max(deadline - (time.perf_counter() - t0), 0.0)
        warm = self._last
        if warm is not None and warm.shape[0] != p.lb.shape[0]:
            # The box optimum of a period whose rows held none (`_box_done`) warm-starts the slacks at 0.
            warm = np.concatenate((warm, np.zeros(p.lb.shape[0] - n))) if warm.shape[0] == n else None
        name = getattr(self.backend, "name", type(self.backend).__name__)
        try:
            result = self.backend.solve(problem, x0=warm, time_limit=budget)
            status, iterations, ok = str(result.status), int(result.iterations), bool(result.ok)
            raw = result.x
        except Exception as exc:  # a backend of the user's may raise: it must not stop the loop
            self.backend.reset()
            why = f"{name} raised {type(exc).__name__}: {exc}"
            return self._safe(Z, dU, bounds, problem, StepStatus.FALLBACK, why, t0, 0)
        if deadline is not None and time.perf_counter() - t0 > deadline:
            why = f"{name} missed the deadline of {deadline * 1e3:.3g} ms ({status})"
            self.backend.reset()
            return self._safe(Z, dU, bounds, problem, StepStatus.DEADLINE, why, t0, iterations)
        x = as_answer(raw, p.lb.shape[0])
        if (x is None or not ok) and self.polish and constraints and all(c.soft for c in constraints):
            # Soft rows are always feasible, whatever a backend says (daqp has called such problems
            # infeasible): the exact active-set method from a feasible point finds the optimum.
            rescued = polish(p, _feasible_point(p))
            if rescued is not None:
                message = (
                    f"{name} failed ({status}); the exact active-set method from a feasible point gave the optimum"
                )
                return self._done(Z, dU, bounds, p, rescued, StepStatus.POLISHED, t0, iterations, message)
        if x is None:
            self.backend.reset()
            if raw is None:
                why = f"{name} failed: {status}"
            else:
                why = f"{name} returned a non-finite or misshapen answer (status: {status})"
            return self._safe(Z, dU, bounds, problem, StepStatus.FALLBACK, why, t0, iterations)
        if not ok and not self.polish:
            why = f"{name} failed: {status}"
            return self._safe(Z, dU, bounds, problem, StepStatus.FALLBACK, why, t0, iterations)
        overshoot = max(float((p.lb - x).max()), float((x - p.ub).max()), 0.0)
        solution = try_working_set(p, working_set_of(p, x))
        if solution is None and self.polish:
            solution = polish(p, x)
        if solution is not None:
            if overshoot > PROJECTION_TOL or not ok:
                what = f"stopped short ({status})" if not ok else f"overshot a bound by {overshoot:.3g} rad"
                message = f"{name} {what}; the exact polish gave the verified optimum"
                return self._done(Z, dU, bounds, p, solution, StepStatus.POLISHED, t0, iterations, message)
            return self._done(Z, dU, bounds, p, solution, StepStatus.OPTIMAL, t0, iterations, "")
        if not ok:
            why = f"{name} failed: {status}"
            return self._safe(Z, dU, bounds, problem, StepStatus.FALLBACK, why, t0, iterations)
        return self._projected(Z, dU, bounds, p, x, overshoot, t0, iterations)

    def _done(
        self,
        Z: FloatArray,
        dU: FloatArray,
        bounds: Bounds,
        p: LeastSquaresQP,
        solution: Solution,
        status: StepStatus,
        t0: float,
        iterations: int,
        message: str,
    ) -> Step:
        x, ws, task_error, boxed = solution
        # A box-only answer inside its box by construction (`Solution.boxed`) needs no second look.
        broken, out = ("", 0.0) if boxed and p.G is None else _broken(p, x)
        clipped = out > 0.0
        if broken:
            # The exact solve's answer must keep the box and the rows it was given; one that does not
            # (a bug, a working set that misled the verification) is never applied.
            self._ws = None
            self._last = None
            why = f"verification failed: {broken}"
            return self._safe(Z, dU, bounds, None, StepStatus.FALLBACK, why, t0, iterations)
        if out > 0.0:
            x = np.minimum(np.maximum(x, p.lb), p.ub)  # rounding past a bound: the box is exact
        self._ws = ws
        self._last = x
        n = p.n
        if x.shape[0] == n:
            dq = x.copy()
            slack = 0.0
        else:
            dq = x[:n].copy()
            slack = float(x[n:].max())
        if clipped:  # the task error of the step taken, not of the answer a rounding past its box
            task_error = task_objective(Z, dU, dq)
        state = ws.state
        active = n - state[:n].count(0) if len(state) != n else n - state.count(0)
        return Step(
            dq,
            status,
            time.perf_counter() - t0,
            task_error,
            active,
            False,
            False,
            iterations,
            message,
            slack,
            len(ws.rows),
        )

    def _box_done(
        self,
        Z: FloatArray,
        dU: FloatArray,
        bounds: Bounds,
        inner: Solution,
        constraints: Sequence[LinearInequality],
        t0: float,
    ) -> Step:
        """The step when the box optimum meets every row: the rows inactive, every slack zero."""
        n = Z.shape[1]
        x = inner.x
        out, size = _box_excess(x, bounds.lb, bounds.ub) if x.shape[0] == n else (math.inf, 0.0)
        if out > BOX_TOL or size == math.inf:
            self._ws = None
            self._last = None
            why = "verification failed: the box optimum " + (
                "is not finite (the problem overflows float range)" if size == math.inf else "left its box"
            )
            return self._safe(Z, dU, bounds, None, StepStatus.FALLBACK, why, t0, 0)
        slacks = 0
        for c in constraints:
            slacks += c.soft
        state = inner.working_set.state + (-1,) * slacks
        self._ws = WorkingSet(state, ())
        self._last = x  # the slacks, all 0, are added if the backend needs the warm start
        dq = x.copy()
        return Step(
            dq,
            StepStatus.OPTIMAL,
            time.perf_counter() - t0,
            inner.task_error,
            n - state[:n].count(0),
            False,
            False,
            0,
            "",
        )

    def _projected(
        self,
        Z: FloatArray,
        dU: FloatArray,
        bounds: Bounds,
        p: LeastSquaresQP,
        x: FloatArray,
        overshoot: float,
        t0: float,
        iterations: int,
    ) -> Step:
        """The backend's unverified answer, projected into the box (status ``projected``), or the safe
        step if the projected answer breaks a row."""
        x = np.minimum(np.maximum(x, p.lb), p.ub)
        worst = _row_excess(p, x)
        if worst > ROW_TOL:
            name = getattr(self.backend, "name", "backend")
            why = f"{name}: its unverified answer, projected into [lb, ub], breaks a row by {worst:.3g} of its scale"
            return self._safe(Z, dU, bounds, None, StepStatus.FALLBACK, why, t0, iterations)
        self._ws = None
        self._last = x
        n = p.n
        dq = x[:n].copy()
        name = getattr(self.backend, "name", "backend")
        message = f"{name}: answer not verified by the exact solve; projected into [lb, ub]"
        if overshoot > PROJECTION_TOL:
            message += f" (it overshot a bound by {overshoot:.3g} rad)"
        slack = float(x[n:].max()) if x.shape[0] > n else 0.0
        active_rows = 0
        if p.G is not None and p.h is not None:
            active_rows = int(np.count_nonzero(np.abs(p.G @ x - p.h) <= 1e-9 * (1.0 + np.abs(p.h))))
        return finish_step(
            Z,
            dU,
            bounds,
            dq,
            StepStatus.PROJECTED,
            t0,
            iterations=iterations,
            message=message,
            slack=slack,
            active_rows=active_rows,
        )

    def _safe(
        self,
        Z: FloatArray,
        dU: FloatArray,
        bounds: Bounds,
        problem: QPProblem | None,
        status: StepStatus,
        why: str,
        t0: float,
        iterations: int,
    ) -> Step:
        """The safe step after a failure: the clipped least-norm step, or raise if ``strict``."""
        if self.strict:
            raise SolverError(why, problem=problem)
        log.warning("%s; falling back to the clipped least-norm step", why)
        self._last = None
        self._ws = None
        return fallback_step(Z, dU, bounds, status, why, t0, iterations)

    def reset(self) -> None:
        """Forget the warm start and the last active set, and drop the backend workspace."""
        self._last = None
        self._ws = None
        self.backend.reset()

    def __repr__(self) -> str:
        return (
            f"QP(backend={self.backend_name!r}, regularization={self.regularization!r}, "
            f"solver_regularization={self.solver_regularization!r})"
        )
