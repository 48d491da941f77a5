"""The interface every QP backend implements."""

from __future__ import annotations

import contextlib
import os
import sys
from collections.abc import Iterator
from typing import NamedTuple, Protocol

from ..._validation import FloatArray
from ..problem import QPProblem

__all__ = ["BackendResult", "QPBackend", "silenced_stdout"]


class BackendResult(NamedTuple):
    """What a backend returns.

    Attributes
    ----------
    x
        ``(n,)`` primal solution, or ``None`` when the solver returned nothing.
    ok
        Whether the solver reported success (its exit flag says optimal).
    status
        The solver's own status text.
    iterations
        Iterations the solver used.
    """

    x: FloatArray | None
    ok: bool
    status: str
    iterations: int


class QPBackend(Protocol):
    """A QP solver with a persistent workspace."""

    name: str

    def solve(self, problem: QPProblem, *, x0: FloatArray | None = None) -> BackendResult:
        """Solve ``problem``; ``x0`` is a warm-start guess. Re-uses its workspace when shapes match."""
        ...

    def reset(self) -> None:
        """Drop the workspace (the next solve sets up afresh, cold)."""
        ...


@contextlib.contextmanager
def silenced_stdout() -> Iterator[None]:
    """Silence C-level writes to file descriptor 1 (some solvers print there even when not verbose)."""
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
