"""The step-solver interface: ``solver.solve(Z, dU, bounds) -> Step``."""

from __future__ import annotations

import time
from dataclasses import dataclass
from enum import Enum
from typing import Protocol, runtime_checkable

from numpy.typing import ArrayLike

from .._validation import FloatArray, matrix_fast, vector_fast
from ..bounds import Bounds
from ..errors import BoundsError, ShapeError

__all__ = [
    "CheckedSolver",
    "Step",
    "StepSolver",
    "StepStatus",
    "check_problem",
    "count_active",
    "finish_step",
    "task_objective",
]

ACTIVE_TOL = 1e-9
"""Distance from a bound [rad] within which a joint counts as on that bound."""


class StepStatus(str, Enum):
    """How a step came about."""

    OPTIMAL = "optimal"
    """Solved exactly as posed (a QP optimum, or an unsaturated pseudo-inverse step)."""
    SATURATED = "saturated"
    """A pseudo-inverse step that was scaled or clipped to the velocity box."""
    PROJECTED = "projected"
    """A QP answer that overshot a bound by more than the tolerance and was projected back."""
    FALLBACK = "fallback"
    """The backend failed or returned garbage; the clipped baseline step was used instead."""
    UNBOUNDED = "unbounded"
    """A pseudo-inverse step with saturation ``"none"``: bounds were ignored on purpose."""

    def __str__(self) -> str:
        return self.value


@dataclass(frozen=True, slots=True)
class Step:
    """One joint step and how it was found.

    Attributes
    ----------
    dq
        ``(n,)`` joint step [rad], always finite.
    status
        A `StepStatus`.
    solve_time
        Wall-clock time of ``solve`` [s].
    objective
        Task error ``½‖Z dq − dU‖²`` [px²] of the returned step (without regularisation).
    active_bounds
        Number of joints on a bound of the box ``[lb, ub]`` (within 1e-9 rad).
    saturated
        Whether a baseline step was scaled or clipped.
    fallback
        Whether the solver fell back to the clipped baseline.
    iterations
        Backend iterations; 0 when the backend was not called (the unconstrained check answered) or
        does not report them (qpsolvers backends).
    message
        Human-readable detail: why it fell back, what was projected, or that a backend which stopped
        short had its answer completed and verified by the exact polish; empty otherwise.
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


@runtime_checkable
class StepSolver(Protocol):
    """Anything that turns ``(Z, dU, bounds)`` into a `Step`."""

    name: str

    def solve(self, Z: FloatArray, dU: FloatArray, bounds: Bounds) -> Step:
        """Choose ``dq`` for the image Jacobian ``Z`` (2N, n) [px/rad] and pixel error ``dU`` (2N,) [px]."""
        ...

    def reset(self) -> None:
        """Forget warm-start state (call between independent runs)."""
        ...


class CheckedSolver:
    """Base of qpservo's solvers: ``solve`` checks the arguments, then calls ``solve_trusted``.

    Subclasses implement ``solve_trusted(Z, dU, bounds)``, the unchecked entry point that
    `qpservo.ImageServo` uses for the ``(Z, dU, bounds)`` it builds itself.
    """

    def solve(self, Z: FloatArray, dU: FloatArray, bounds: Bounds) -> Step:
        """Choose ``dq`` for ``Z`` (2N, n) [px/rad], ``dU`` (2N,) [px] and ``bounds`` [rad].

        Raises ``ShapeError``/``NonFiniteError`` naming the argument, or ``BoundsError`` if the
        bounds do not match ``Z``'s columns.
        """
        Za, dUa = check_problem(Z, dU, bounds)
        return self.solve_trusted(Za, dUa, bounds)

    def solve_trusted(self, Z: FloatArray, dU: FloatArray, bounds: Bounds) -> Step:
        """`solve` without the argument checks, for callers that built ``(Z, dU, bounds)`` themselves."""
        raise NotImplementedError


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
) -> Step:
    """The `Step` for ``dq``, its task error and active bounds computed, timed from ``t0`` (perf_counter)."""
    return Step(
        dq=dq,
        status=status,
        solve_time=time.perf_counter() - t0,
        objective=task_objective(Z, dU, dq),
        active_bounds=count_active(dq, bounds),
        saturated=saturated,
        fallback=fallback,
        iterations=iterations,
        message=message,
    )


def check_problem(Z: ArrayLike, dU: ArrayLike, bounds: object) -> tuple[FloatArray, FloatArray]:
    """Validate a step problem, returning ``Z`` and ``dU`` as float arrays.

    Raises ``ShapeError``/``NonFiniteError`` naming the argument, or ``BoundsError`` if
    ``bounds`` does not match ``Z``'s columns.
    """
    Za = matrix_fast(Z, "Z", None, None, units="[px/rad]")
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
    """``½‖Z dq − dU‖²`` [px²]."""
    r = Z @ dq - dU
    return 0.5 * float(r @ r)


def count_active(dq: FloatArray, bounds: Bounds, *, tol: float = ACTIVE_TOL) -> int:
    """Number of joints within ``tol`` of ``lb`` or ``ub``."""
    return sum(
        1
        for d, lo, hi in zip(dq.tolist(), bounds.lb.tolist(), bounds.ub.tolist(), strict=True)
        if d <= lo + tol or d >= hi - tol
    )
