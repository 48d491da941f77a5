"""ProxQP (ProxSuite, dense backend) with box constraints, updated and warm-started each step."""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from ..._validation import FloatArray
from ..problem import QPProblem
from .base import Backend

__all__ = ["ProxqpBackend"]

#: What ProxQP is given for "no bound".
_PROXQP_INF = 1e20


class ProxqpBackend(Backend):
    """ProxQP dense with ``box_constraints=True``: one workspace, ``update`` then ``solve`` each step.

    ProxQP has no time limit of its own. With a time budget, its outer and inner iteration limits are
    the budget over the measured time of one iteration (from earlier solves), at least 5; without
    one, ``max_iter`` (and ProxQP's own 1,500 inner iterations). The budget is then a target, not a
    bound: the servo checks the time after the solve and falls back (status ``deadline``).
    It is warm-started from ``x0`` (the last period's answer) when given, else cold: never from an
    unrelated previous result.

    Parameters
    ----------
    tolerance
        Absolute primal/dual tolerance ``eps_abs``.
    max_iter
        Iteration limit without a time budget.
    """

    name = "proxqp"
    infinity = _PROXQP_INF

    def __init__(self, *, tolerance: float = 1e-10, max_iter: int = 1000) -> None:
        import proxsuite

        super().__init__(tolerance=tolerance)
        self._proxsuite = proxsuite
        self.max_iter = int(max_iter)
        self._qp: Any = None
        self._per_iteration = 2e-5  # a first guess on the slow side [s]; measured from the solves

    def _setup(self, p: QPProblem, lb: FloatArray, ub: FloatArray) -> None:
        px = self._proxsuite.proxqp
        qp = px.dense.QP(p.nx, 0, p.m, True)
        qp.settings.eps_abs = self.tolerance
        qp.settings.eps_rel = 0.0
        qp.settings.verbose = False
        qp.settings.max_iter = self.max_iter
        # ProxQP's infeasibility certificates fire falsely on rows whose entries differ by orders of
        # magnitude (field-of-view rows of ~1e3 px/rad beside a slack's -1): ask for stronger evidence.
        qp.settings.eps_primal_inf = 1e-9
        qp.settings.eps_dual_inf = 1e-9
        qp.settings.initial_guess = px.InitialGuess.WARM_START
        C, u = (p.G, p.h) if p.m else (None, None)
        lo = np.full(p.m, -_PROXQP_INF) if p.m else None
        qp.init(p.H, p.f, None, None, C, lo, u, lb, ub)
        self._qp = qp
        self._ok = px.QPSolverOutput.PROXQP_SOLVED

    def _update(self, p: QPProblem, lb: FloatArray, ub: FloatArray) -> None:
        if p.m:
            self._qp.update(H=p.H, g=p.f, C=p.G, u=p.h, l_box=lb, u_box=ub)
        else:
            self._qp.update(H=p.H, g=p.f, l_box=lb, u_box=ub)

    def _solve(self, p: QPProblem, x0: FloatArray | None, time_limit: float | None) -> tuple[Any, bool, str, int]:
        qp = self._qp
        limit = (
            self.max_iter if time_limit is None else max(5, min(self.max_iter, int(time_limit / self._per_iteration)))
        )
        qp.settings.max_iter = limit
        # max_iter bounds the outer iterations only; each may run up to max_iter_in inner ones (1,500
        # by default: one solve took 20 s against a 5 ms budget). Bound those too, so that their
        # product stays near the budget's count.
        qp.settings.max_iter_in = 1500 if time_limit is None else max(5, math.isqrt(limit))
        t0 = time.perf_counter()
        if x0 is not None and x0.shape == (p.nx,):
            qp.solve(x0, None, None)
        else:
            qp.settings.initial_guess = self._proxsuite.proxqp.InitialGuess.NO_INITIAL_GUESS
            qp.solve()
            qp.settings.initial_guess = self._proxsuite.proxqp.InitialGuess.WARM_START
        info = qp.results.info
        iterations = int(info.iter)
        if iterations > 0:
            self._per_iteration = 0.5 * self._per_iteration + 0.5 * (time.perf_counter() - t0) / iterations
        return np.array(qp.results.x), info.status == self._ok, str(info.status).rsplit(".", 1)[-1], iterations

    def _drop(self) -> None:
        self._qp = None
