"""Step solvers: ``solver.solve(Z, dU, bounds, *, constraints=(), terms=()) -> Step``.

- `PseudoInverse`: the 2016 baseline (least-norm step, then saturation).
- `DampedLeastSquares`: damped least squares, then saturation.
- `QP`: qpservo's controller, a bounded least-squares QP on a real QP backend, exact by its KKT
  conditions (`qpservo.solvers.active_set`).
- `Predictive`: the next N periods planned as one QP (model predictive control), the first step
  applied; through `qpservo.ImageServo`, which hands it the whole period. By default N follows the
  period: at least `DEFAULT_HORIZON` periods spanning at least `DEFAULT_LOOKAHEAD` seconds.
"""

from __future__ import annotations

from .backends import Backend, BackendResult, QPBackend, available_backends, make_backend
from .base import Step, StepSolver, StepStatus, task_objective
from .pinv import DampedLeastSquares, PseudoInverse, least_norm_step, saturate
from .predictive import DEFAULT_HORIZON, DEFAULT_LOOKAHEAD, Predictive
from .problem import (
    LeastSquaresQP,
    LinearInequality,
    QPProblem,
    QuadraticTerm,
    assemble,
    build_qp,
    regularization_weight,
)
from .qp import QP

__all__ = [
    "DEFAULT_HORIZON",
    "DEFAULT_LOOKAHEAD",
    "QP",
    "Backend",
    "BackendResult",
    "DampedLeastSquares",
    "LeastSquaresQP",
    "LinearInequality",
    "Predictive",
    "PseudoInverse",
    "QPBackend",
    "QPProblem",
    "QuadraticTerm",
    "Step",
    "StepSolver",
    "StepStatus",
    "assemble",
    "available_backends",
    "build_qp",
    "least_norm_step",
    "make_backend",
    "regularization_weight",
    "saturate",
    "task_objective",
]
