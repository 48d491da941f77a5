"""The interface every QP backend implements, and the base class qpservo's backends share."""

from __future__ import annotations

import contextlib
import math
import os
import sys
import time
from collections.abc import Iterator
from typing import Any, NamedTuple, Protocol

import numpy as np

from ..._validation import FloatArray
from ..problem import QPProblem

__all__ = ["Backend", "BackendResult", "QPBackend", "silenced_stdout"]


class BackendResult(NamedTuple):
    """What a backend returns.

    Attributes
    ----------
    x
        ``(nx,)`` finite primal solution, or ``None`` when the solver returned nothing usable (it
        raised, returned None, the wrong shape, or NaN/inf).
    ok
        Whether the solver reported success (its exit flag says optimal).
    status
        The solver's own status text (or what went wrong).
    iterations
        Iterations the solver used (0 where it does not say).
    """

    x: FloatArray | None
    ok: bool
    status: str
    iterations: int


class QPBackend(Protocol):
    """A QP solver with a persistent workspace: ``solve(problem, x0=..., time_limit=...)``, ``reset()``."""

    name: str

    def solve(
        self, problem: QPProblem, *, x0: FloatArray | None = None, time_limit: float | None = None
    ) -> BackendResult:
        """Solve ``problem``; ``x0`` is a warm-start guess, ``time_limit`` a budget [s] (None: none).

        Re-uses the workspace while the problem's shape stays the same. Never raises.

        Parameters
        ----------
        problem
            The scaled QP (`QPProblem`).
        x0
            ``(nx,)`` warm-start guess, or None.
        time_limit
            Budget [s] for the solver's own iterations, or None for its default limits.

        Returns
        -------
        result : BackendResult
            ``x`` is a finite ``(nx,)`` array or None; ``ok`` whether the solver reported success.
        """
        ...

    def reset(self) -> None:
        """Drop the workspace (the next solve sets up afresh, cold)."""
        ...


def as_answer(x: object, n: int) -> FloatArray | None:
    """``x`` as a finite float64 ``(n,)`` array (a copy), or None if it is not one."""
    if x is None:
        return None
    try:
        arr = np.array(x, dtype=np.float64)
    except (TypeError, ValueError):
        return None
    if arr.shape != (n,) or not math.isfinite(float(arr @ arr)):
        return None
    return arr


class Backend:
    """Base of qpservo's backends: the shared bookkeeping around a solver's own calls.

    Subclasses set ``name`` and ``infinity`` (the number the solver reads as "no bound") and implement
    ``_setup(p, lb, ub)``, ``_update(p, lb, ub)``, ``_solve(p, x0, time_limit) -> (x, ok, status,
    iterations)`` and ``_drop()``. This base translates infinite bounds, sets up or updates the
    workspace by the problem's shape, catches anything the solver raises, validates its answer (shape,
    finiteness) and resets the workspace after any failure, so a bad answer never leaves a bad warm
    start behind.

    Parameters
    ----------
    tolerance
        The solver's feasibility/optimality tolerance, in its own sense.
    """

    name = "backend"
    infinity = math.inf

    def __init__(self, *, tolerance: float = 1e-10) -> None:
        self.tolerance = tolerance
        self._shape: tuple[int, int] | None = None

    def _bounds(self, p: QPProblem) -> tuple[FloatArray, FloatArray]:
        if self.infinity == math.inf:
            return p.lb, p.ub
        big = self.infinity
        return np.maximum(p.lb, -big), np.minimum(p.ub, big)

    def solve(
        self, problem: QPProblem, *, x0: FloatArray | None = None, time_limit: float | None = None
    ) -> BackendResult:
        """Solve ``problem`` on the persistent workspace; never raises.

        Parameters
        ----------
        problem
            The scaled QP.
        x0
            ``(nx,)`` warm-start guess, or None.
        time_limit
            Budget [s] for the solver's own iterations, or None for its default limits.

        Returns
        -------
        BackendResult
            ``x`` is a finite ``(nx,)`` array or None.
        """
        p = problem
        shape = (p.nx, p.m)
        start = time.perf_counter()
        try:
            lb, ub = self._bounds(p)
            warm = self._shape == shape
            if warm:
                self._update(p, lb, ub)
            else:
                self._drop()
                self._setup(p, lb, ub)
                self._shape = shape
            raw, ok, status, iterations = self._solve(p, x0, time_limit)
            left = None if time_limit is None else time_limit - (time.perf_counter() - start)
            if not ok and warm and (left is None or left > 0.0):
                # A warm start can mislead a solver (daqp has reported a feasible problem infeasible
                # from the last period's active set): try once more from a fresh workspace, within
                # what is left of the budget.
                self._drop()
                self._setup(p, lb, ub)
                raw, ok, status, more = self._solve(p, None, left)
                iterations += more
        except Exception as exc:  # any solver error ends in a result, never in the caller's loop
            self.reset()
            return BackendResult(None, False, f"raised {type(exc).__name__}: {exc}", 0)
        x = as_answer(raw, p.nx)
        if x is None:
            self.reset()
            what = "no answer" if raw is None else "a non-finite or misshapen answer"
            return BackendResult(None, False, f"{status}; returned {what}", int(iterations))
        if not ok:
            self.reset()
        return BackendResult(x, bool(ok), str(status), int(iterations))

    def reset(self) -> None:
        """Drop the workspace (the next solve sets up afresh, cold)."""
        self._drop()
        self._shape = None

    # Subclass hooks -------------------------------------------------------------------------
    def _setup(self, p: QPProblem, lb: FloatArray, ub: FloatArray) -> None:
        raise NotImplementedError

    def _update(self, p: QPProblem, lb: FloatArray, ub: FloatArray) -> None:
        raise NotImplementedError

    def _solve(self, p: QPProblem, x0: FloatArray | None, time_limit: float | None) -> tuple[Any, bool, str, int]:
        raise NotImplementedError

    def _drop(self) -> None:
        """Forget the solver's workspace."""


@contextlib.contextmanager
def silenced_stdout() -> Iterator[None]:
    """Silence C-level writes to file descriptor 1 (some solvers print there even when not verbose).

    A context manager: inside the ``with`` block file descriptor 1 points at ``os.devnull``, and is
    restored on leaving it. Does nothing when ``sys.stdout`` has no file descriptor (pytest's
    capture, a notebook).

    Yields
    ------
    None
        Nothing: the silenced block runs with ``with silenced_stdout(): ...``.
    """
    try:
        fd = sys.stdout.fileno()
    except (AttributeError, OSError, ValueError):
        # stdout is not a real file (pytest capture, notebook): nothing C-level to silence.
        yield
        return
    sys.stdout.flush()
    saved = os.dup(fd)
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), fd)
            try:
                yield
            finally:
                os.dup2(saved, fd)
    finally:
        os.close(saved)
