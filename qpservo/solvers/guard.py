"""The servo's guard around a step solver of the user's: whatever it does, the period ends in a safe step.

qpservo's own solvers (`QP`, `Predictive`, `PseudoInverse`, `DampedLeastSquares`) keep their promises
themselves: a finite step, inside the box they document, and a status that says how it came about.
A solver written elsewhere may raise, return None, a NaN step, a step of the wrong length or one
outside its bounds, or take longer than its budget. `guard` wraps its ``solve`` so that each of those
ends in the clipped least-norm step (`fallback_step`, status ``fallback`` or ``deadline``, the reason
in ``Step.message`` and the log), and a finite step outside the bounds is clipped into them (status
``projected``). qpservo's typed errors (`qpservo.errors.QpservoError`, a ``strict`` solver's
`qpservo.errors.SolverError`) pass through: they are the solver's answer.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from typing import Any

import numpy as np

from .._validation import FloatArray
from ..bounds import Bounds
from ..errors import QpservoError
from .base import Step, StepStatus, finish_step
from .pinv import fallback_step

__all__ = ["guard", "is_builtin"]

log = logging.getLogger(__name__)

#: How far past its bounds a user's step may be [rad] (rounding) before it is clipped and said so.
GUARD_TOL = 1e-12


def is_builtin(solver: object) -> bool:
    """Whether ``solver`` is one of qpservo's own step solvers (exactly: not a subclass of one).

    Parameters
    ----------
    solver
        A step solver.

    Returns
    -------
    bool
        True for `QP`, `Predictive`, `PseudoInverse` and `DampedLeastSquares` instances.
    """
    from .pinv import DampedLeastSquares, PseudoInverse
    from .predictive import Predictive
    from .qp import QP

    return type(solver) in (QP, Predictive, PseudoInverse, DampedLeastSquares)


def _refused(step: object, n: int, bounds: Bounds) -> tuple[str, FloatArray | None]:
    """Why ``step`` cannot be the command (empty if it can), and its ``dq`` clipped into the bounds if
    it is finite but outside them (else None)."""
    if not isinstance(step, Step):
        return f"it returned {type(step).__name__}, not a qpservo Step", None
    dq = step.dq
    if not isinstance(dq, np.ndarray) or dq.dtype != np.float64 or dq.shape != (n,):
        shape = getattr(dq, "shape", None)
        return f"its dq is not a float64 ({n},) array (got {type(dq).__name__} of shape {shape})", None
    if not np.isfinite(dq).all():
        return f"its dq is not finite: {dq.tolist()}", None
    lb, ub = bounds.lb, bounds.ub
    out = max(float((lb - dq).max()), float((dq - ub).max()))
    if out > GUARD_TOL * (1.0 + float(np.abs(dq).max())):
        return f"its dq leaves its bounds by {out:.3g} rad", np.minimum(np.maximum(dq, lb), ub)
    return "", None


def guard(call: Callable[..., Any], name: str, n: int, *, period: bool = False) -> Callable[..., Step]:
    """``call`` (a solver's ``solve``, or with ``period=True`` its ``solve_period``) made safe.

    Parameters
    ----------
    call
        ``call(Z, dU, bounds, constraints, terms, deadline)`` (the servo's trusted calling
        convention), or with ``period=True`` ``call(context, dU, bounds, constraints, terms, *,
        limits, gain, deadline)``.
    name
        The solver's name, for messages.
    n
        Joints: the length a step must have.
    period
        Whether ``call`` plans the whole period (``solve_period``).

    Returns
    -------
    callable
        The same calling convention; always returns a finite `Step` inside its bounds.
    """

    def guarded(*args: Any, **kwargs: Any) -> Step:
        t0 = time.perf_counter()
        if period:
            context, dU, bounds = args[0], args[1], args[2]
            Z = context.Z
        else:
            Z, dU, bounds = args[0], args[1], args[2]
        deadline = kwargs.get("deadline") if period else args[5]
        try:
            step = call(*args, **kwargs)
        except QpservoError:
            raise
        except Exception as exc:  # a solver of the user's must not stop the loop
            log.exception("step solver %s raised", name)
            why = f"solver {name} raised {type(exc).__name__}: {exc}"
            return fallback_step(Z, dU, bounds, StepStatus.FALLBACK, why, t0)
        if deadline is not None and time.perf_counter() - t0 > deadline:
            why = f"solver {name} missed the deadline of {deadline * 1e3:.3g} ms"
            log.warning("%s; falling back to the clipped least-norm step", why)
            return fallback_step(Z, dU, bounds, StepStatus.DEADLINE, why, t0)
        why, clipped = _refused(step, n, bounds)
        if not why:
            return step
        why = f"solver {name}: {why}"
        if clipped is not None:
            log.warning("%s; clipped into them", why)
            return finish_step(Z, dU, bounds, clipped, StepStatus.PROJECTED, t0, message=f"{why}; clipped into them")
        log.warning("%s; falling back to the clipped least-norm step", why)
        return fallback_step(Z, dU, bounds, StepStatus.FALLBACK, why, t0)

    return guarded
