"""Any solver qpsolvers knows, through ``qpsolvers.solve_problem`` (one-shot, no persistent workspace)."""

from __future__ import annotations

import numpy as np

from ..._validation import FloatArray
from ..problem import QPProblem
from .base import BackendResult, silenced_stdout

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


class QpsolversBackend:
    """A qpsolvers solver by name, called once per step with tight tolerances where it has them.

    Parameters
    ----------
    solver
        A name from ``qpsolvers.available_solvers``.
    tolerance
        Applied to the solver's own tolerance options (see ``_TOLERANCES``).
    """

    def __init__(self, solver: str, *, tolerance: float = 1e-10) -> None:
        import qpsolvers

        self._qpsolvers = qpsolvers
        self.solver = solver
        self.name = f"qpsolvers:{solver}"
        self.options: dict[str, float | bool] = {key: tolerance for key in _TOLERANCES.get(solver, ())}
        if solver == "osqp":
            self.options.update({"polishing": False, "max_iter": 20_000})

    def solve(self, problem: QPProblem, *, x0: FloatArray | None = None) -> BackendResult:
        """Solve ``problem`` through ``qpsolvers.solve_problem`` (initial guess ``x0`` where supported)."""
        p = problem
        qp = self._qpsolvers.Problem(P=p.H, q=p.f, G=p.G if p.m else None, h=p.h if p.m else None, lb=p.lb, ub=p.ub)
        with silenced_stdout():
            try:
                sol = self._qpsolvers.solve_problem(qp, solver=self.solver, initvals=x0, verbose=False, **self.options)
            except Exception as exc:  # solvers raise their own types; report, don't crash
                return BackendResult(None, False, f"{type(exc).__name__}: {exc}", 0)
        x = None if sol.x is None else np.asarray(sol.x, dtype=float)
        return BackendResult(x, bool(sol.found), "found" if sol.found else "not found", 0)

    def reset(self) -> None:
        """Nothing persistent to drop."""
