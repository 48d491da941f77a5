"""DAQP (dual active set) through its persistent ``daqp.Model`` workspace."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..._validation import FloatArray
from ..problem import QPProblem
from .base import BackendResult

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
}


class DaqpBackend:
    """DAQP with one workspace, updated each step; its active set carries over (warm start).

    Parameters
    ----------
    tolerance
        Primal feasibility tolerance [rad].
    """

    name = "daqp"

    def __init__(self, *, tolerance: float = 1e-10) -> None:
        import daqp

        self._daqp = daqp
        self.tolerance = tolerance
        self._model: Any = None
        self._shape: tuple[int, int] | None = None

    def _setup(self, p: QPProblem) -> None:
        model = self._daqp.Model()
        # eps_prox = 0: H is positive definite already (qpservo regularises), no hidden proximal term.
        model.settings = {"primal_tol": self.tolerance, "eps_prox": 0.0, "iter_limit": 2000}
        bu, bl = self._stack(p)
        flag, _ = model.setup(p.H, p.f, p.G, bu, bl)
        self._model = model if flag >= 0 else None
        self._shape = (p.n, p.m) if flag >= 0 else None

    @staticmethod
    def _stack(p: QPProblem) -> tuple[FloatArray, FloatArray]:
        if p.m == 0:
            return p.ub, p.lb
        return np.concatenate((p.ub, p.h)), np.concatenate((p.lb, np.full(p.m, -1e30)))

    def solve(self, problem: QPProblem, *, x0: FloatArray | None = None) -> BackendResult:
        """Solve ``problem``; daqp warm-starts from its previous active set, so ``x0`` is not needed."""
        p = problem
        shape = (p.f.shape[0], p.h.shape[0])
        if self._model is None or self._shape != shape:
            self._setup(p)
            if self._model is None:
                return BackendResult(None, False, "setup failed", 0)
        else:
            bu, bl = self._stack(p)
            if shape[1]:
                flag = self._model.update(H=p.H, f=p.f, A=p.G, bupper=bu, blower=bl)
            else:
                flag = self._model.update(H=p.H, f=p.f, bupper=bu, blower=bl)
            if flag is not None and flag < 0:
                self.reset()
                return BackendResult(None, False, f"update failed ({flag})", 0)
        x, _fval, flag, info = self._model.solve()
        ok = flag in _OK_FLAGS
        if not ok:
            # A failed solve can leave a bad working set behind: start cold next time.
            self.reset()
        return BackendResult(x, ok, _FLAG_TEXT.get(flag, f"exit flag {flag}"), int(info["iterations"]))

    def reset(self) -> None:
        """Drop the workspace."""
        self._model = None
        self._shape = None
