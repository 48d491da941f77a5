"""Any solver qpsolvers knows, through ``qpsolvers.solve_problem`` (one-shot, no persistent workspace)."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..._validation import FloatArray
from ..problem import QPProblem
from .base import Backend, silenced_stdout

__all__ = ["QpsolversBackend"]

# Tolerance keywords per qpsolvers backend (each solver names its own).
_TOLERANCES: dict[str, tuple[str, ...]] = {
    "osqp": ("eps_abs", "eps_rel"),
    "proxqp": ("eps_abs",),
    "daqp": ("primal_tol",),
    "clarabel": ("tol_gap_abs", "tol_gap_rel", "tol_feas"),
    "piqp": ("eps_abs", "eps_rel"),
    "highs": ("primal_feasibility_tolerance", "dual_feasibility_tolerance"),
    "scs": ("eps_abs", "eps_rel"),
    "ecos": ("abstol", "reltol", "feastol"),
    "cvxopt": ("abstol", "reltol", "feastol"),
    "hpipm": ("tol_stat", "tol_eq", "tol_ineq", "tol_comp"),
    "qpalm": ("eps_abs", "eps_rel"),
    "qpswift": ("RELTOL", "ABSTOL"),
}
#: Solvers that read a big number, not inf, as "no bound".
_FINITE_INFINITY = {"daqp": 1e30, "proxqp": 1e20, "quadprog": 1e20, "qpswift": 1e20, "hpipm": 1e20}


class QpsolversBackend(Backend):
    """A qpsolvers solver by name, called once per step with tight tolerances where it has them.

    Parameters
    ----------
    solver
        A name from ``qpsolvers.available_solvers``.
    tolerance
        Applied to the solver's own tolerance options.
    """

    def __init__(self, solver: str, *, tolerance: float = 1e-10) -> None:
        import qpsolvers

        super().__init__(tolerance=tolerance)
        self._qpsolvers = qpsolvers
        self.solver = solver
        self.name = f"qpsolvers:{solver}"
        self.infinity = _FINITE_INFINITY.get(solver, np.inf)
        self.options: dict[str, float | bool] = {key: tolerance for key in _TOLERANCES.get(solver, ())}
        if solver == "osqp":
            self.options.update({"polishing": False, "max_iter": 20_000})
        self._bounds_now: tuple[FloatArray, FloatArray] | None = None

    def _setup(self, p: QPProblem, lb: FloatArray, ub: FloatArray) -> None:
        self._bounds_now = (lb, ub)

    _update = _setup

    def _solve(self, p: QPProblem, x0: FloatArray | None, time_limit: float | None) -> tuple[Any, bool, str, int]:
        assert self._bounds_now is not None
        lb, ub = self._bounds_now
        qp = self._qpsolvers.Problem(P=p.H, q=p.f, G=p.G if p.m else None, h=p.h if p.m else None, lb=lb, ub=ub)
        with silenced_stdout():
            sol = self._qpsolvers.solve_problem(qp, solver=self.solver, initvals=x0, verbose=False, **self.options)
        return sol.x, bool(sol.found), "found" if sol.found else "not found", 0
