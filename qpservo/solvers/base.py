"""The step-solver interface: ``solver.solve(Z, dU, bounds, *, constraints=(), terms=()) -> Step``."""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from enum import Enum
from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike

from .._validation import FloatArray, as_finite_float, matrix_fast, vector_fast
from ..bounds import Bounds
from ..errors import BoundsError, RangeError, ShapeError
from .problem import LinearInequality, QuadraticTerm, check_constraints, check_terms

__all__ = [
    "ACTIVE_TOL",
    "CheckedSolver",
    "Step",
    "StepSolver",
    "StepStatus",
    "check_deadline",
    "check_problem",
    "count_active",
    "finish_step",
    "safe_step",
    "task_objective",
]

ACTIVE_TOL = 1e-9
"""Distance from a bound [rad] within which a joint counts as on that bound."""


class StepStatus(str, Enum):
    """How a step came about. ``str(status)`` is its value, as the trace records it.

    Attributes
    ----------
    OPTIMAL
        ``"optimal"``: solved exactly as posed.
    SATURATED
        ``"saturated"``: a pseudo-inverse step scaled or clipped to the box.
    POLISHED
        ``"polished"``: the backend's answer was off; the exact active-set polish replaced it.
    PROJECTED
        ``"projected"``: an unverified QP answer, projected into the box.
    RELAXED
        ``"relaxed"``: lower-priority limits were relaxed so that the box is not empty.
    FALLBACK
        ``"fallback"``: the safe step, after a failed, raising or infeasible solve.
    DEADLINE
        ``"deadline"``: the safe step, after a solve that missed its time budget.
    LOST
        ``"lost"``: no usable measurement; a braking step.
    UNBOUNDED
        ``"unbounded"``: a pseudo-inverse step with the bounds ignored on purpose.
    """

    OPTIMAL = "optimal"
    """Solved exactly as posed (a verified QP optimum, or an unsaturated pseudo-inverse step)."""
    SATURATED = "saturated"
    """A pseudo-inverse step that was scaled or clipped to the box the baseline knows."""
    POLISHED = "polished"
    """The backend's answer was off (outside the box, or the backend stopped short) and the exact
    active-set polish replaced it by the verified optimum; ``Step.message`` says what was off."""
    PROJECTED = "projected"
    """A QP answer that could not be verified: the backend's, projected into the box."""
    RELAXED = "relaxed"
    """The limits could not all hold (a joint outside its limits, or too fast to stop in time):
    lower-priority limits were relaxed to the nearest feasible value (acceleration first, then
    position, then velocity); ``Step.message`` names them."""
    FALLBACK = "fallback"
    """The backend failed, raised, or returned garbage, or the problem was infeasible: the safe
    step (the clipped least-norm step) was used instead; ``Step.message`` says why."""
    DEADLINE = "deadline"
    """The solve missed its time budget: the safe step was used instead."""
    LOST = "lost"
    """No usable measurement this period: a braking step (the point of the box nearest zero)."""
    UNBOUNDED = "unbounded"
    """A pseudo-inverse step with saturation ``"none"``: bounds were ignored on purpose."""

    def __str__(self) -> str:
        return self.value


class Step(NamedTuple):
    """One joint step and how it was found (a typed named tuple: immutable, cheap to build).

    Attributes
    ----------
    dq
        ``(n,)`` joint step [rad], always finite; the caller's own array.
    status
        A `StepStatus`.
    solve_time
        Wall-clock time of ``solve`` [s].
    objective
        Task error ``½‖Z dq − dU‖²`` [px²] of the returned step (no regularisation, no terms).
    active_bounds
        Number of joints on a bound of the box ``[lb, ub]`` (within 1e-9 rad).
    saturated
        Whether a baseline step was scaled or clipped.
    fallback
        Whether the solver used the safe step instead of an answer (status ``fallback`` or
        ``deadline``).
    iterations
        Backend iterations; 0 when the backend was not called (the last period's active set was
        verified optimal) or does not report them.
    message
        Human-readable detail: why it fell back, what was relaxed or polished; empty otherwise.
    slack
        Largest slack of the soft rows [in the rows' units, px for the field of view]: how far the
        step lets a soft constraint be broken; 0 when there are none or all hold.
    active_rows
        Number of inequality rows ``G dq <= h`` that hold with equality (within 1e-9).
    """

    dq: FloatArray
    status: StepStatus
    solve_time: float
    objective: float
    active_bounds: int
    saturated: bool = False
    fallback: bool = False
    iterations: int = 0
    message: str = ""
    slack: float = 0.0
    active_rows: int = 0


@runtime_checkable
class StepSolver(Protocol):
    """Anything that turns ``(Z, dU, bounds)`` (and optional rows and terms) into a `Step`.

    ``solve`` checks its arguments and raises a named error on bad input; ``solve_trusted`` is the
    same without the checks, for callers (`qpservo.ImageServo`) that built the arguments themselves.
    `qpservo.ImageServo` guards a solver that is not one of qpservo's own (`qpservo.solvers.guard`):
    if it raises, returns something other than a finite ``(n,)`` float64 step, or misses its deadline,
    the period takes the clipped least-norm step (status ``fallback`` or ``deadline``); a finite step
    outside its bounds is clipped into them (status ``projected``).
    """

    name: str

    def solve(
        self,
        Z: FloatArray,
        dU: FloatArray,
        bounds: Bounds,
        *,
        constraints: Sequence[LinearInequality] = (),
        terms: Sequence[QuadraticTerm] = (),
        deadline: float | None = None,
    ) -> Step:
        """Choose ``dq`` for ``Z`` (2N, n) [px/rad], ``dU`` (2N,) [px] within ``bounds`` [rad].

        Parameters
        ----------
        Z
            ``(2N, n)`` image Jacobian [px/rad].
        dU
            ``(2N,)`` commanded pixel change [px].
        bounds
            The box on ``dq`` [rad] (`qpservo.Bounds`, ``n`` joints).
        constraints
            Inequality rows ``G dq <= h`` (`LinearInequality`, hard or soft).
        terms
            Extra objective terms ``½ dqᵀ P dq + rᵀ dq`` (`QuadraticTerm`).
        deadline
            Time budget of the solve [s], > 0; None for no limit.

        Returns
        -------
        step : Step
            The step, ``dq`` ``(n,)`` [rad] always finite.

        Raises
        ------
        ShapeError, NonFiniteError, BoundsError
            Naming the argument that is wrong.
        """
        ...

    def solve_trusted(
        self,
        Z: FloatArray,
        dU: FloatArray,
        bounds: Bounds,
        constraints: Sequence[LinearInequality],
        terms: Sequence[QuadraticTerm],
        deadline: float | None,
    ) -> Step:
        """`solve` without the argument checks.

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
            The step, ``dq`` ``(n,)`` [rad] always finite.
        """
        ...

    def reset(self) -> None:
        """Forget warm-start state (call between independent runs)."""
        ...


class CheckedSolver:
    """Base of qpservo's solvers: ``solve`` checks the arguments, then calls ``solve_trusted``.

    Subclasses implement ``solve_trusted(Z, dU, bounds, constraints, terms, deadline)`` and ``reset``.
    """

    name: str = "solver"

    def solve(
        self,
        Z: FloatArray,
        dU: FloatArray,
        bounds: Bounds,
        *,
        constraints: Sequence[LinearInequality] = (),
        terms: Sequence[QuadraticTerm] = (),
        deadline: float | None = None,
    ) -> Step:
        """Choose ``dq`` for the image Jacobian and error, within ``bounds``.

        Parameters
        ----------
        Z
            ``(2N, n)`` image Jacobian [px/rad].
        dU
            ``(2N,)`` commanded pixel change [px].
        bounds
            The box on ``dq`` [rad] (`qpservo.Bounds`, ``n`` joints).
        constraints
            Inequality rows ``G dq <= h`` (`LinearInequality`, hard or soft).
        terms
            Extra objective terms ``½ dqᵀ P dq + rᵀ dq`` (`QuadraticTerm`).
        deadline
            Time budget of the solve [s], > 0; None for no limit.

        Returns
        -------
        Step
            The step, always finite; for QP solvers always inside ``bounds``.

        Raises
        ------
        ShapeError, NonFiniteError
            Naming the argument whose shape or values are wrong.
        BoundsError
            If the bounds do not match ``Z``'s columns.
        """
        Za, dUa = check_problem(Z, dU, bounds)
        rows = check_constraints(constraints, Za.shape[1])
        objective_terms = check_terms(terms, Za.shape[1])
        return self.solve_trusted(Za, dUa, bounds, rows, objective_terms, check_deadline(deadline))

    def solve_trusted(
        self,
        Z: FloatArray,
        dU: FloatArray,
        bounds: Bounds,
        constraints: Sequence[LinearInequality],
        terms: Sequence[QuadraticTerm],
        deadline: float | None,
    ) -> Step:
        """`solve` without the argument checks, for callers that built the arguments themselves.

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
            The step, ``dq`` ``(n,)`` [rad] always finite; for QP solvers always inside ``bounds``.
        """
        raise NotImplementedError

    def reset(self) -> None:
        """Forget warm-start state."""


def check_deadline(deadline: float | None) -> float | None:
    """A time budget [s]: None (no limit) or a number > 0 (``inf`` means no limit too).

    Parameters
    ----------
    deadline
        The budget [s], or None.

    Returns
    -------
    deadline : float or None
        The budget as a float [s], or None for no limit (``None`` or ``inf``).

    Raises
    ------
    NonFiniteError, ShapeError
        If ``deadline`` is NaN or not a number.
    RangeError
        If ``deadline <= 0``.
    """
    if deadline is None:
        return None
    if isinstance(deadline, (bool, np.bool_)) or not isinstance(deadline, (int, float, np.integer, np.floating)):
        raise ShapeError(f"deadline: expected a time budget in s (a number) or None, got {deadline!r}")
    d = as_finite_float(deadline, "deadline", units="s") if deadline != math.inf else math.inf
    if not d > 0.0:
        raise RangeError(f"deadline: expected a time budget > 0 s (or None), got {d}")
    return None if d == math.inf else d


def finish_step(
    Z: FloatArray,
    dU: FloatArray,
    bounds: Bounds,
    dq: FloatArray,
    status: StepStatus,
    t0: float,
    *,
    saturated: bool = False,
    fallback: bool = False,
    iterations: int = 0,
    message: str = "",
    slack: float = 0.0,
    active_rows: int = 0,
) -> Step:
    """The `Step` for ``dq``, its task error and active bounds computed, timed from ``t0`` (perf_counter).

    Parameters
    ----------
    Z
        ``(2N, n)`` image Jacobian [px/rad].
    dU
        ``(2N,)`` pixel error [px].
    bounds
        The box the step was chosen in [rad] (for `Step.active_bounds`).
    dq
        ``(n,)`` the step [rad]; the `Step` holds this array itself, not a copy.
    status
        How the step came about.
    t0
        ``time.perf_counter()`` at the start of the solve [s].
    saturated
        Whether a baseline step was scaled or clipped.
    fallback
        Whether the step is the safe step instead of an answer.
    iterations
        Backend iterations (0 when the backend was not called).
    message
        Detail: why it fell back, what was relaxed or polished; empty otherwise.
    slack
        Largest slack of the soft rows [the rows' units, px for the field of view].
    active_rows
        Number of inequality rows that hold with equality.

    Returns
    -------
    step : Step
        With ``solve_time`` the time since ``t0`` [s], ``objective`` ``½‖Z dq − dU‖²`` [px²] and
        ``active_bounds`` the joints within `ACTIVE_TOL` of a bound.
    """
    return Step(
        dq,
        status,
        time.perf_counter() - t0,
        task_objective(Z, dU, dq),
        count_active(dq, bounds.lb, bounds.ub),
        saturated,
        fallback,
        iterations,
        message,
        slack,
        active_rows,
    )


def check_problem(Z: ArrayLike, dU: ArrayLike, bounds: object) -> tuple[FloatArray, FloatArray]:
    """Validate a step problem, returning ``Z`` and ``dU`` as float arrays.

    Parameters
    ----------
    Z
        ``(2N, n)`` image Jacobian [px/rad], finite, at least one row and column.
    dU
        ``(2N,)`` pixel error [px], finite.
    bounds
        A `qpservo.Bounds` for ``n`` joints.

    Returns
    -------
    Z, dU
        The checked arrays.

    Raises
    ------
    ShapeError, NonFiniteError, BoundsError
        Naming the argument.
    """
    Za = matrix_fast(Z, "Z", None, None, units="[px/rad]", names=("2N", "n"))
    if Za.shape[0] == 0 or Za.shape[1] == 0:
        raise ShapeError(f"Z: expected at least one row and one column, shape (2N, n) [px/rad], got {Za.shape}")
    dUa = vector_fast(dU, "dU", Za.shape[0], units="[px]")
    if type(bounds) is Bounds and bounds.lb.shape[0] == Za.shape[1]:
        return Za, dUa
    if not isinstance(bounds, Bounds):
        raise ShapeError(f"bounds: expected a qpservo.Bounds, got {type(bounds).__name__}")
    if bounds.n != Za.shape[1]:
        raise BoundsError(f"bounds: expected bounds for {Za.shape[1]} joints (the columns of Z), got {bounds.n}")
    return Za, dUa


def task_objective(Z: FloatArray, dU: FloatArray, dq: FloatArray) -> float:
    """The task error of a step.

    Parameters
    ----------
    Z
        ``(2N, n)`` image Jacobian [px/rad].
    dU
        ``(2N,)`` pixel error [px].
    dq
        ``(n,)`` step [rad].

    Returns
    -------
    float
        ``½‖Z dq − dU‖²`` [px²].
    """
    r = Z.dot(dq)
    r -= dU
    return 0.5 * float(r.dot(r))


def count_active(dq: FloatArray, lb: FloatArray, ub: FloatArray, *, tol: float = ACTIVE_TOL) -> int:
    """The number of joints on a bound.

    Parameters
    ----------
    dq, lb, ub
        ``(n,)`` step and its box [rad].
    tol
        Distance [rad] within which a joint counts as on its bound.

    Returns
    -------
    int
        Joints within ``tol`` of ``lb`` or ``ub``.
    """
    count = 0
    for d, lo, hi in zip(dq.tolist(), lb.tolist(), ub.tolist(), strict=True):
        if d <= lo + tol or d >= hi - tol:
            count += 1
    return count


def safe_step(bounds: Bounds, dq: FloatArray | None = None) -> FloatArray:
    """The safe step: ``dq`` (the least-norm step, say) clipped into the box, or without one the
    point of the box nearest zero (the hardest braking the box allows). Always finite.

    Parameters
    ----------
    bounds
        The box [rad].
    dq
        ``(n,)`` the step to clip [rad], or None; one with a non-finite entry counts as None.

    Returns
    -------
    dq : ndarray
        ``(n,)`` the safe step [rad], finite and inside ``[lb, ub]``.
    """
    if dq is None or not np.isfinite(dq).all():
        dq = np.zeros(bounds.n)
    return bounds.clip(dq)
