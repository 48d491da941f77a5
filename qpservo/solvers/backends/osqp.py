"""OSQP (ADMM) set up once, then updated and warm-started each step, with tight tolerances."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..._validation import FloatArray
from ..problem import QPProblem
from .base import BackendResult, silenced_stdout

__all__ = ["OsqpBackend"]


class OsqpBackend:
    """OSQP with a persistent workspace.

    OSQP's defaults (``eps_abs = eps_rel = 1e-3``) are off by about 1e-2 rad on these problems; this
    backend uses ``tolerance`` for both and a high iteration limit. OSQP writes some messages to
    standard output even when not verbose: set-up runs with stdout silenced, and OSQP's polishing
    (which prints when it finds nothing to polish) is off; ``QP`` polishes exactly instead.

    Parameters
    ----------
    tolerance
        ``eps_abs`` and ``eps_rel``.
    """

    name = "osqp"

    def __init__(self, *, tolerance: float = 1e-10) -> None:
        import osqp
        from scipy import sparse

        self._osqp = osqp
        self._sparse = sparse
        self.tolerance = tolerance
        self._solver: Any = None
        self._shape: tuple[int, int] | None = None
        self._tril: tuple[np.ndarray, np.ndarray] | None = None

    def _stack(self, p: QPProblem) -> tuple[FloatArray, FloatArray]:
        if p.m == 0:
            return p.lb, p.ub
        return np.concatenate((p.lb, np.full(p.m, -np.inf))), np.concatenate((p.ub, p.h))

    def _setup(self, p: QPProblem) -> None:
        sp = self._sparse
        n = p.n
        # Dense upper triangle in CSC order, so later updates pass Px in the same order.
        P = sp.csc_matrix(np.triu(np.ones((n, n))))
        rows, cols = P.nonzero()
        order = np.lexsort((rows, cols))
        self._tril = (rows[order], cols[order])
        P = sp.csc_matrix((p.H[self._tril], self._tril), shape=(n, n))
        A = sp.csc_matrix(np.vstack((np.eye(n), p.G)) if p.m else np.eye(n))
        lo, hi = self._stack(p)
        solver = self._osqp.OSQP()
        with silenced_stdout():
            solver.setup(
                P=P,
                q=p.f,
                A=A,
                l=lo,
                u=hi,
                verbose=False,
                eps_abs=self.tolerance,
                eps_rel=self.tolerance,
                # OSQP's own polish prints "Polishing not needed ..." to stdout even when not
                # verbose; qpservo's exact active-set polish (solvers/qp.py) does that job.
                polishing=False,
                max_iter=20_000,
                warm_starting=True,
            )
        self._solver = solver
        self._shape = (p.n, p.m)
        self._A_dense: FloatArray = p.G.copy()

    def solve(self, problem: QPProblem, *, x0: FloatArray | None = None) -> BackendResult:
        """Solve ``problem``, warm-started from ``x0`` (or OSQP's previous iterate)."""
        p = problem
        if self._solver is None or self._shape != (p.n, p.m):
            self._setup(p)
        else:
            lo, hi = self._stack(p)
            assert self._tril is not None
            if p.m and not np.array_equal(p.G, self._A_dense):
                # New constraint rows change A's sparsity: set up afresh (rare; G is usually constant).
                self._setup(p)
            else:
                self._solver.update(Px=p.H[self._tril], q=p.f, l=lo, u=hi)
        solver = self._solver
        if x0 is not None:
            solver.warm_start(x=x0)
        result = solver.solve(raise_error=False)
        info = result.info
        ok = info.status_val == 1  # OSQP_SOLVED (not "solved inaccurate")
        x = None if result.x is None else np.array(result.x)
        if not ok:
            self.reset()
        return BackendResult(x, ok, str(info.status), int(info.iter))

    def reset(self) -> None:
        """Drop the workspace."""
        self._solver = None
        self._shape = None
