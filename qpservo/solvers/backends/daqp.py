"""DAQP (dual active set) through its persistent ``daqp.Model`` workspace."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..._validation import FloatArray
from ..problem import QPProblem
from .base import Backend

__all__ = ["DaqpBackend"]

# daqp exit flags: 1 optimal, 2 soft optimal; negative values are failures.
_OK_FLAGS = (1, 2)
_FLAG_TEXT = {
    1: "optimal",
    2: "soft optimal",
    -1: "infeasible",
    -2: "cycling",
    -3: "unbounded",
    -4: "iteration limit",
    -5: "nonconvex",
    -6: "initial working set overdetermined",
    -7: "time limit",
}
#: What daqp reads as "no bound".
_DAQP_INF = 1e30


class DaqpBackend(Backend):
    """DAQP with one workspace, updated each step; its active set carries over (warm start).

    DAQP is an exact active-set solver: its answer has the right active set to rounding. Infinite
    bounds are passed as ±1e30 (what DAQP reads as no bound). A time budget becomes DAQP's own
    ``time_limit`` (and an iteration limit of 2000 always holds).

    Parameters
    ----------
    tolerance
        Primal feasibility tolerance [rad].
    """

    name = "daqp"
    infinity = _DAQP_INF

    def __init__(self, *, tolerance: float = 1e-10) -> None:
        import daqp

        super().__init__(tolerance=tolerance)
        self._daqp = daqp
        self._model: Any = None
        self._time_limit = 0.0

    def _stack(self, p: QPProblem, lb: FloatArray, ub: FloatArray) -> tuple[FloatArray, FloatArray]:
        if p.m == 0:
            return ub, lb
        return np.concatenate((ub, p.h)), np.concatenate((lb, np.full(p.m, -_DAQP_INF)))

    def _setup(self, p: QPProblem, lb: FloatArray, ub: FloatArray) -> None:
        model = self._daqp.Model()
        # eps_prox = 0: H is positive definite already (qpservo regularises), no hidden proximal term.
        model.settings = {"primal_tol": self.tolerance, "eps_prox": 0.0, "iter_limit": 2000, "time_limit": 0.0}
        self._time_limit = 0.0
        bu, bl = self._stack(p, lb, ub)
        flag, _ = model.setup(p.H, p.f, p.G, bu, bl)
        if flag < 0:
            raise RuntimeError(f"daqp setup failed (exit flag {flag})")
        self._model = model

    def _update(self, p: QPProblem, lb: FloatArray, ub: FloatArray) -> None:
        bu, bl = self._stack(p, lb, ub)
        if p.m:
            flag = self._model.update(H=p.H, f=p.f, A=p.G, bupper=bu, blower=bl)
        else:
            flag = self._model.update(H=p.H, f=p.f, bupper=bu, blower=bl)
        if flag is not None and flag < 0:
            raise RuntimeError(f"daqp update failed (exit flag {flag})")

    def _solve(self, p: QPProblem, x0: FloatArray | None, time_limit: float | None) -> tuple[Any, bool, str, int]:
        """Solve; daqp warm-starts from its previous active set, so ``x0`` is not needed."""
        limit = 0.0 if time_limit is None else max(time_limit, 1e-6)
        if limit != self._time_limit:
            self._model.settings = {"time_limit": limit}
            self._time_limit = limit
        x, _fval, flag, info = self._model.solve()
        return x, flag in _OK_FLAGS, _FLAG_TEXT.get(flag, f"exit flag {flag}"), int(info["iterations"])

    def _drop(self) -> None:
        self._model = None
