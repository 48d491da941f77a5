"""ProxQP (ProxSuite, dense backend) with box constraints, updated and warm-started each step."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..._validation import FloatArray
from ..problem import QPProblem
from .base import BackendResult

__all__ = ["ProxqpBackend"]


class ProxqpBackend:
    """ProxQP dense with ``box_constraints=True``: one workspace, ``update`` then ``solve`` each step.

    Parameters
    ----------
    tolerance
        Absolute primal/dual tolerance ``eps_abs``.
    """

    name = "proxqp"

    def __init__(self, *, tolerance: float = 1e-10) -> None:
        import proxsuite

        self._proxsuite = proxsuite
        self.tolerance = tolerance
        self._qp: Any = None
        self._shape: tuple[int, int] | None = None

    def _setup(self, p: QPProblem) -> None:
        px = self._proxsuite.proxqp
        qp = px.dense.QP(p.n, 0, p.m, True)
        qp.settings.eps_abs = self.tolerance
        qp.settings.eps_rel = 0.0
        qp.settings.verbose = False
        qp.settings.max_iter = 10_000
        qp.settings.initial_guess = px.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        C, u = (p.G, p.h) if p.m else (None, None)
        lo = np.full(p.m, -1e30) if p.m else None
        qp.init(p.H, p.f, None, None, C, lo, u, p.lb, p.ub)
        self._qp = qp
        self._shape = (p.n, p.m)
        self._ok = px.QPSolverOutput.PROXQP_SOLVED

    def solve(self, problem: QPProblem, *, x0: FloatArray | None = None) -> BackendResult:
        """Solve ``problem``, warm-started from the previous result."""
        p = problem
        if self._qp is None or self._shape != (p.n, p.m):
            self._setup(p)
        elif p.m:
            self._qp.update(H=p.H, g=p.f, C=p.G, u=p.h, l_box=p.lb, u_box=p.ub)
        else:
            self._qp.update(H=p.H, g=p.f, l_box=p.lb, u_box=p.ub)
        qp = self._qp
        qp.solve()
        info = qp.results.info
        ok = info.status == self._ok
        x = np.array(qp.results.x)
        if not ok:
            self.reset()
        return BackendResult(x, ok, str(info.status).rsplit(".", 1)[-1], int(info.iter))

    def reset(self) -> None:
        """Drop the workspace."""
        self._qp = None
        self._shape = None
