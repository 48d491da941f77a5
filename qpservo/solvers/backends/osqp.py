"""OSQP (ADMM) set up once, then updated and warm-started each step, with tight tolerances."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..._validation import FloatArray
from ..problem import QPProblem
from .base import Backend, silenced_stdout

__all__ = ["OsqpBackend"]

#: OSQP's own value for "no time limit" (it refuses 0).
_NO_TIME_LIMIT = 1e10


class OsqpBackend(Backend):
    """OSQP with a persistent workspace.

    OSQP's defaults (``eps_abs = eps_rel = 1e-3``) are off by about 1e-2 rad on these problems; this
    backend uses ``tolerance`` for both and an iteration limit of 20,000. A time budget becomes OSQP's
    own ``time_limit``. OSQP writes some messages to standard output even when not verbose: set-up runs
    with stdout silenced, and OSQP's polishing (which prints when it finds nothing to polish) is off;
    `qpservo.solvers.QP` polishes exactly instead.

    Parameters
    ----------
    tolerance
        ``eps_abs`` and ``eps_rel``.
    """

    name = "osqp"

    def __init__(self, *, tolerance: float = 1e-10) -> None:
        import osqp
        from scipy import sparse

        super().__init__(tolerance=tolerance)
        self._osqp = osqp
        self._sparse = sparse
        self._solver: Any = None
        self._tril: tuple[np.ndarray, np.ndarray] | None = None
        self._G: FloatArray | None = None
        self._time_limit = _NO_TIME_LIMIT

    def _stack(self, p: QPProblem, lb: FloatArray, ub: FloatArray) -> tuple[FloatArray, FloatArray]:
        if p.m == 0:
            return lb, ub
        return np.concatenate((lb, np.full(p.m, -np.inf))), np.concatenate((ub, p.h))

    def _setup(self, p: QPProblem, lb: FloatArray, ub: FloatArray) -> None:
        sp = self._sparse
        n = p.nx
        # Dense upper triangle in CSC order, so later updates pass Px in the same order.
        P = sp.csc_matrix(np.triu(np.ones((n, n))))
        rows, cols = P.nonzero()
        order = np.lexsort((rows, cols))
        self._tril = (rows[order], cols[order])
        P = sp.csc_matrix((p.H[self._tril], self._tril), shape=(n, n))
        A = sp.csc_matrix(np.vstack((np.eye(n), p.G)) if p.m else np.eye(n))
        lo, hi = self._stack(p, lb, ub)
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
                # verbose; qpservo's exact active-set polish does that job.
                polishing=False,
                max_iter=20_000,
                warm_starting=True,
                time_limit=_NO_TIME_LIMIT,
            )
        self._time_limit = _NO_TIME_LIMIT
        self._solver = solver
        self._G = p.G.copy()

    def _update(self, p: QPProblem, lb: FloatArray, ub: FloatArray) -> None:
        assert self._tril is not None
        if p.m and (self._G is None or not np.array_equal(p.G, self._G)):
            # New row values: A's entries change; set up afresh (a dense update would need the same
            # sparsity pattern, which zero entries of G do not guarantee).
            self._setup(p, lb, ub)
            return
        lo, hi = self._stack(p, lb, ub)
        self._solver.update(Px=p.H[self._tril], q=p.f, l=lo, u=hi)

    def _solve(self, p: QPProblem, x0: FloatArray | None, time_limit: float | None) -> tuple[Any, bool, str, int]:
        solver = self._solver
        limit = _NO_TIME_LIMIT if time_limit is None else max(time_limit, 1e-6)
        if limit != self._time_limit:
            solver.update_settings(time_limit=limit)
            self._time_limit = limit
        if x0 is not None and x0.shape == (p.nx,):
            solver.warm_start(x=x0)
        result = solver.solve(raise_error=False)
        info = result.info
        ok = info.status_val == 1  # OSQP_SOLVED (not "solved inaccurate")
        return result.x, ok, str(info.status), int(info.iter)

    def _drop(self) -> None:
        self._solver = None
