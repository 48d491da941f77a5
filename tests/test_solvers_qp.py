"""Tests of qpservo.solvers.qp: the bounded least-squares QP on every backend, against scipy's BVLS.

The reference for ``min ½‖Z dq − dU‖² + ½ρ‖dq‖²  s.t.  lb <= dq <= ub`` is
``scipy.optimize.lsq_linear`` (bounded-variable least squares) on ``A = [Z; √ρ I]``, ``b = [dU; 0]``:
an exact active-set method on the well-conditioned stacked system.
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st
from scipy.optimize import lsq_linear

from qpservo.bounds import Bounds, joint_step_bounds
from qpservo.camera import Camera
from qpservo.errors import QpservoError, ShapeError, SolverError, UnknownBackendError
from qpservo.models import pa10, pa10_camera
from qpservo.robot import Robot
from qpservo.solvers import (
    QP,
    BackendResult,
    DampedLeastSquares,
    LinearInequality,
    PseudoInverse,
    QPProblem,
    QuadraticTerm,
    StepSolver,
    StepStatus,
    available_backends,
    least_norm_step,
    regularization_weight,
    task_objective,
)
from qpservo.task import image_task

DIRECT_BACKENDS = [name for name in ("daqp", "proxqp", "osqp") if name in available_backends()]
QPSOLVERS_BACKENDS = [name for name in ("qpsolvers:daqp",) if name in available_backends()]
BACKENDS = DIRECT_BACKENDS + QPSOLVERS_BACKENDS
N_JOINTS = 7
DQ_TOL = 1e-6  # rad: agreement with the reference


def test_the_backends_under_test_are_installed() -> None:
    assert DIRECT_BACKENDS == ["daqp", "proxqp", "osqp"]
    assert QPSOLVERS_BACKENDS == ["qpsolvers:daqp"]


# ----------------------------------------------------------------------------- reference and problems


def reference_step(Z: np.ndarray, dU: np.ndarray, lb: np.ndarray, ub: np.ndarray, regularization: float) -> np.ndarray:
    """BVLS on [Z; √ρ I] dq ≈ [dU; 0] within [lb, ub] (needs lb < ub)."""
    n = Z.shape[1]
    rho = regularization_weight(Z, regularization)
    A = np.vstack((Z, np.sqrt(rho) * np.eye(n)))
    b = np.concatenate((dU, np.zeros(n)))
    # BVLS's default iteration limit (n) is too small for these problems: it stops early, status 0.
    result = lsq_linear(A, b, bounds=(lb, ub), method="bvls", tol=1e-15, max_iter=1000)
    assert result.status > 0, result.message
    return result.x


@dataclass(frozen=True)
class StepProblem:
    Z: np.ndarray
    dU: np.ndarray
    bounds: Bounds
    reference: np.ndarray = field(repr=False)


def random_problems(seed: int, count: int, regularization: float = 1e-9) -> list[StepProblem]:
    """Gaussian Z (2×7 or 6×7, ~1e3 px/rad), dU of 1..100 px, boxes tight (active) or loose (inactive)."""
    rng = np.random.default_rng(seed)
    problems = []
    for k in range(count):
        rows = (2, 6)[k % 2]
        Z = rng.normal(size=(rows, N_JOINTS)) * 1e3
        dU = rng.uniform(1.0, 100.0, size=rows) * rng.choice([-1.0, 1.0], size=rows)
        kind = (k // 2) % 4
        if kind == 0:  # loose: the unconstrained step is inside
            lb, ub = np.full(N_JOINTS, -10.0), np.full(N_JOINTS, 10.0)
        elif kind == 1:  # tight and symmetric, like a short control period
            width = rng.uniform(0.001, 0.05, size=N_JOINTS)
            lb, ub = -width, width
        elif kind == 2:  # tight and lopsided
            width = rng.uniform(0.001, 0.05, size=N_JOINTS)
            lb, ub = -width * rng.uniform(0.1, 1.0, N_JOINTS), width * rng.uniform(0.1, 1.0, N_JOINTS)
        else:  # some joints may move one way only (a joint on or beyond a position limit)
            width = rng.uniform(0.005, 0.05, size=N_JOINTS)
            lb, ub = -width, width.copy()
            one_way = rng.random(N_JOINTS) < 0.3
            side = rng.random(N_JOINTS) < 0.5
            lb[one_way & side] = 0.0
            ub[one_way & ~side] = 0.0
        problems.append(StepProblem(Z, dU, Bounds(lb, ub), reference_step(Z, dU, lb, ub, regularization)))
    return problems


def pa10_problems(robot: Robot, camera: Camera, seed: int, count: int, regularization: float) -> list[StepProblem]:
    """Real image tasks: q near Home, 3 points 0.1 m apart 0.5 m in front, depth 0.5, step bounds."""
    rng = np.random.default_rng(seed)
    points_camera = np.array([[0.0, 0.0, 0.5], [0.1, 0.0, 0.5], [0.0, 0.1, 0.5]])
    problems = []
    for k in range(count):
        q = np.array(robot.home) + rng.normal(scale=0.1, size=N_JOINTS)
        T = robot.camera_pose(q)
        offset = rng.normal(scale=0.01, size=3)  # the marker a little off the optical axis
        points_world = (points_camera + offset) @ T[:3, :3].T + T[:3, 3]
        task = image_task(robot, camera, q, points_world, depth=0.5)
        # The marker's pixel motion: a common shift of the pattern and a little deformation (the
        # deformation needs large joint motion: Z is ill-conditioned, cond ≈ 3600).
        dU = np.tile(rng.uniform(-20.0, 20.0, size=2), 3) + rng.normal(scale=0.1, size=6)
        bounds = joint_step_bounds(robot, q, dt=(0.005, 0.01, 0.05)[k % 3])
        reference = reference_step(task.Z, dU, bounds.lb, bounds.ub, regularization)
        problems.append(StepProblem(task.Z, dU, bounds, reference))
    return problems


@functools.cache
def random_set(regularization: float) -> list[StepProblem]:
    """400 random problems, their references for the solver's ``regularization``."""
    return random_problems(seed=2016, count=400, regularization=regularization)


@functools.cache
def pa10_set(regularization: float) -> list[StepProblem]:
    """90 PA10 problems, their references for the solver's ``regularization``."""
    return pa10_problems(pa10(), pa10_camera(), seed=7, count=90, regularization=regularization)


DEFAULT_REGULARIZATION = QP("daqp").regularization


def worst_error(solver: QP, problems: list[StepProblem]) -> tuple[float, int]:
    worst, index = 0.0, -1
    for i, problem in enumerate(problems):
        step = solver.solve(problem.Z, problem.dU, problem.bounds)
        assert problem.bounds.contains(step.dq, tol=0.0)
        error = float(np.abs(step.dq - problem.reference).max())
        if error > worst:
            worst, index = error, i
    return worst, index


# ----------------------------------------------------------------------------- against the reference


def on_bound(p: StepProblem) -> int:
    return int(np.count_nonzero((p.reference <= p.bounds.lb + 1e-12) | (p.reference >= p.bounds.ub - 1e-12)))


def test_random_set_has_active_and_inactive_boxes() -> None:
    active = [on_bound(p) for p in random_set(DEFAULT_REGULARIZATION)]
    assert sum(a == 0 for a in active) >= 100
    assert sum(a >= 2 for a in active) >= 100


def backend_params(failing: dict[str, pytest.MarkDecorator]) -> list[object]:
    return [pytest.param(name, marks=failing[name]) if name in failing else name for name in BACKENDS]


@pytest.mark.parametrize("warm_active_set", [True, False], ids=["check", "no-check"])
@pytest.mark.parametrize("backend", BACKENDS)
def test_qp_matches_bvls_on_random_problems(backend: str, warm_active_set: bool) -> None:
    solver = QP(backend, warm_active_set=warm_active_set)
    worst, index = worst_error(solver, random_set(solver.regularization))
    assert worst <= DQ_TOL, f"problem {index}: max |dq - reference| = {worst:.3g} rad"


@pytest.mark.parametrize("warm_active_set", [True, False], ids=["check", "no-check"])
@pytest.mark.parametrize("backend", BACKENDS)
def test_qp_matches_bvls_on_pa10_problems(backend: str, warm_active_set: bool) -> None:
    solver = QP(backend, warm_active_set=warm_active_set)
    worst, index = worst_error(solver, pa10_set(solver.regularization))
    assert worst <= DQ_TOL, f"problem {index}: max |dq - reference| = {worst:.3g} rad"


@pytest.mark.parametrize("warm_active_set", [True, False], ids=["check", "no-check"])
@pytest.mark.parametrize("backend", BACKENDS)
def test_qp_is_close_to_bvls_on_pa10_problems(backend: str, warm_active_set: bool) -> None:
    # What holds today while the 1e-6 test above is expected to fail: a guard against regressions.
    solver = QP(backend, warm_active_set=warm_active_set)
    worst, index = worst_error(solver, pa10_set(solver.regularization))
    assert worst <= 10 * DQ_TOL, f"problem {index}: max |dq - reference| = {worst:.3g} rad"


def test_pa10_set_binds_at_short_periods() -> None:
    problems = pa10_set(DEFAULT_REGULARIZATION)
    assert sum(on_bound(p) >= 1 for p in problems[0::3]) >= 25  # dt = 5 ms: almost always bound
    assert sum(on_bound(p) == 0 for p in problems[2::3]) >= 5  # dt = 50 ms: often free


@pytest.mark.parametrize("backend", BACKENDS)
def test_cold_solver_matches_warm_solver(backend: str) -> None:
    warm = QP(backend, warm_active_set=False)
    problems = random_set(warm.regularization)
    for problem in problems[:40]:
        warm_step = warm.solve(problem.Z, problem.dU, problem.bounds)
        cold = QP(backend, warm_active_set=False)
        cold_step = cold.solve(problem.Z, problem.dU, problem.bounds)
        np.testing.assert_allclose(warm_step.dq, cold_step.dq, rtol=0, atol=DQ_TOL)
    warm.reset()
    problem = problems[1]
    np.testing.assert_allclose(warm.solve(problem.Z, problem.dU, problem.bounds).dq, problem.reference, atol=DQ_TOL)


# ----------------------------------------------------------------------------- flags and status


def regularized_least_norm(Z: np.ndarray, dU: np.ndarray, regularization: float) -> np.ndarray:
    """Zᵀ (Z Zᵀ + ρ I)⁻¹ dU, computed as the least-squares answer of [Z; √ρ I] dq = [dU; 0]."""
    n = Z.shape[1]
    rho = regularization_weight(Z, regularization)
    A = np.vstack((Z, np.sqrt(rho) * np.eye(n)))
    return np.linalg.lstsq(A, np.concatenate((dU, np.zeros(n))), rcond=None)[0]


@pytest.mark.parametrize("backend", BACKENDS)
def test_unconstrained_case_is_the_regularized_least_norm_step(backend: str) -> None:
    rng = np.random.default_rng(1)
    Z = rng.normal(size=(6, N_JOINTS)) * 1e3
    dU = rng.uniform(-50.0, 50.0, size=6)
    loose = Bounds(np.full(N_JOINTS, -10.0), np.full(N_JOINTS, 10.0))
    solver = QP(backend)
    expected = regularized_least_norm(Z, dU, solver.regularization)
    step = solver.solve(Z, dU, loose)
    np.testing.assert_allclose(step.dq, expected, rtol=1e-10, atol=1e-15)
    assert step.iterations == 0  # the backend was not called
    assert step.status is StepStatus.OPTIMAL
    assert not step.fallback
    assert not step.saturated
    assert step.message == ""
    assert step.active_bounds == 0
    assert step.objective == pytest.approx(task_objective(Z, dU, step.dq), rel=1e-12)
    # ρ is tiny: the step is the least-norm (pseudo-inverse) step to many digits.
    np.testing.assert_allclose(step.dq, np.linalg.pinv(Z) @ dU, rtol=1e-6)
    # Without the check the backend is called and finds the same step.
    unchecked = QP(backend, warm_active_set=False).solve(Z, dU, loose)
    np.testing.assert_allclose(unchecked.dq, expected, rtol=0, atol=1e-9)
    assert unchecked.status is StepStatus.OPTIMAL
    # After a step on its bounds the solver may skip the check; the answer must not change.
    solver.solve(Z, 100.0 * dU, Bounds(np.full(N_JOINTS, -1e-3), np.full(N_JOINTS, 1e-3)))
    again = solver.solve(Z, dU, loose)
    np.testing.assert_allclose(again.dq, expected, rtol=0, atol=1e-9)
    assert again.status is StepStatus.OPTIMAL


@pytest.mark.parametrize("backend", BACKENDS)
def test_constrained_case_flags(backend: str) -> None:
    rng = np.random.default_rng(2)
    Z = rng.normal(size=(6, N_JOINTS)) * 1e3
    dU = rng.uniform(-80.0, 80.0, size=6)
    tight = Bounds(np.full(N_JOINTS, -0.004), np.full(N_JOINTS, 0.004))
    for check in (True, False):
        solver = QP(backend, warm_active_set=check)
        step = solver.solve(Z, dU, tight)
        expected = reference_step(Z, dU, tight.lb, tight.ub, solver.regularization)
        np.testing.assert_allclose(step.dq, expected, atol=DQ_TOL)
        assert step.status is StepStatus.OPTIMAL
        assert not step.fallback
        assert step.message == ""
        on_bound = np.count_nonzero((step.dq <= tight.lb + 1e-9) | (step.dq >= tight.ub - 1e-9))
        assert step.active_bounds == on_bound >= 1
        assert step.objective == pytest.approx(task_objective(Z, dU, step.dq), rel=1e-12)
        if backend in DIRECT_BACKENDS:
            assert step.iterations >= 1  # the backend ran and reports its iterations


def test_regularization_weight_scales_with_z() -> None:
    rng = np.random.default_rng(3)
    Z = rng.normal(size=(6, N_JOINTS)) * 1e3
    assert regularization_weight(Z, 1e-9) == pytest.approx(1e-9 * np.sum(Z * Z) / N_JOINTS, rel=1e-12)
    assert regularization_weight(10.0 * Z, 1e-9) == pytest.approx(100.0 * regularization_weight(Z, 1e-9))
    assert regularization_weight(np.zeros((6, N_JOINTS)), 1e-9) == pytest.approx(1e-9)  # floor


def test_built_problem_is_the_scaled_objective() -> None:
    rng = np.random.default_rng(4)
    Z = rng.normal(size=(6, N_JOINTS)) * 1e3
    dU = rng.uniform(-50.0, 50.0, size=6)
    bounds = Bounds(np.full(N_JOINTS, -0.01), np.full(N_JOINTS, 0.02))
    problem = QP("daqp").build(Z, dU, bounds)
    assert isinstance(problem, QPProblem)
    assert problem.rho > 0.0
    np.testing.assert_array_equal(problem.lb, bounds.lb)
    np.testing.assert_array_equal(problem.ub, bounds.ub)
    assert (problem.n, problem.m) == (N_JOINTS, 0)
    assert problem.scale == pytest.approx(np.sum(Z * Z) / N_JOINTS, rel=1e-12)  # the mean diagonal of ZᵀZ
    np.testing.assert_allclose(problem.H * problem.scale, Z.T @ Z + problem.rho * np.eye(N_JOINTS), rtol=1e-12)
    np.testing.assert_allclose(problem.f * problem.scale, -Z.T @ dU, rtol=1e-12)
    for _ in range(5):
        x = rng.normal(size=N_JOINTS) * 0.01
        stated = task_objective(Z, dU, x) + 0.5 * problem.rho * x @ x
        assert problem.objective(x) * problem.scale + 0.5 * dU @ dU == pytest.approx(stated, rel=1e-9)


@pytest.mark.parametrize("backend", BACKENDS)
def test_posture_term(backend: str) -> None:
    rng = np.random.default_rng(5)
    Z = rng.normal(size=(2, N_JOINTS)) * 1e3
    dU = rng.uniform(-50.0, 50.0, size=2)
    lb, ub = np.full(N_JOINTS, -0.05), np.full(N_JOINTS, 0.05)
    # A posture term ½ w ‖dq − target‖² pulls the null space; the reference stacks √w I, √w target.
    w, target = 1e4, rng.uniform(-0.02, 0.02, size=N_JOINTS)
    solver = QP(backend)
    step = solver.solve(Z, dU, Bounds(lb, ub), terms=[QuadraticTerm(w * np.eye(N_JOINTS), -w * target)])
    rho = regularization_weight(Z, solver.regularization)
    A = np.vstack((Z, np.sqrt(rho) * np.eye(N_JOINTS), np.sqrt(w) * np.eye(N_JOINTS)))
    b = np.concatenate((dU, np.zeros(N_JOINTS), np.sqrt(w) * target))
    result = lsq_linear(A, b, bounds=(lb, ub), method="bvls", tol=1e-15, max_iter=1000)
    assert result.status > 0
    np.testing.assert_allclose(step.dq, result.x, atol=DQ_TOL)
    assert np.linalg.norm(step.dq - target) < np.linalg.norm(QP(backend).solve(Z, dU, Bounds(lb, ub)).dq - target)


@pytest.mark.parametrize("backend", BACKENDS)
def test_inequality_row_acts_like_a_bound(backend: str) -> None:
    rng = np.random.default_rng(5)
    Z = rng.normal(size=(2, N_JOINTS)) * 1e3
    dU = rng.uniform(-50.0, 50.0, size=2)
    lb, ub = np.full(N_JOINTS, -0.05), np.full(N_JOINTS, 0.05)
    # A row dq_j <= c, below the unconstrained answer, acts like a tighter upper bound on joint j.
    free = QP(backend).solve(Z, dU, Bounds(lb, ub)).dq
    joint = int(np.argmax(free))
    c = free[joint] - 0.01
    row = LinearInequality(G=np.eye(N_JOINTS)[joint : joint + 1], h=np.array([c]))
    solver = QP(backend)
    constrained = solver.solve(Z, dU, Bounds(lb, ub), constraints=[row])
    assert constrained.dq[joint] <= c + 1e-9
    ub_row = ub.copy()
    ub_row[joint] = c
    expected = reference_step(Z, dU, lb, ub_row, solver.regularization)
    np.testing.assert_allclose(constrained.dq, expected, atol=DQ_TOL)


def test_qp_is_a_step_solver() -> None:
    solver = QP("daqp")
    assert isinstance(solver, StepSolver)
    assert solver.name == "qp-daqp"
    assert repr(solver).startswith("QP(backend='daqp'")


# ----------------------------------------------------------------------------- properties


StepInputs = tuple[np.ndarray, np.ndarray, np.ndarray, float]
FULL_RANK = ("random", "zero")
RANK_DEFICIENT = ("rank-1", "rank-3", "duplicate-rows")


@st.composite
def step_inputs(draw: st.DrawFn, kinds: tuple[str, ...] = FULL_RANK + RANK_DEFICIENT) -> StepInputs:
    """(Z, dU, q as a fraction of the PA10 limits, dt): Z random, rank-deficient or zero; dU up to 1e6 px."""
    seed = draw(st.integers(0, 2**32 - 1))
    rng = np.random.default_rng(seed)
    rows = draw(st.sampled_from([2, 6]))
    kind = draw(st.sampled_from(kinds))
    if kind == "random":
        Z = rng.normal(size=(rows, N_JOINTS)) * 1e3
    elif kind.startswith("rank-"):
        rank = min(int(kind[-1]), rows)
        Z = rng.normal(size=(rows, rank)) @ rng.normal(size=(rank, N_JOINTS)) * 1e3
    elif kind == "zero":
        Z = np.zeros((rows, N_JOINTS))
    else:
        Z = np.repeat(rng.normal(size=(rows // 2, N_JOINTS)) * 1e3, 2, axis=0)
    magnitude = draw(st.sampled_from([0.0, 1.0, 100.0, 1e4, 1e6]))
    dU = rng.uniform(-1.0, 1.0, size=rows) * magnitude
    relative = np.array(draw(st.lists(st.floats(-1.3, 1.3), min_size=N_JOINTS, max_size=N_JOINTS)))
    dt = draw(st.sampled_from([0.005, 0.01, 0.05]))
    return Z, dU, relative, dt


QP_SOLVERS = [QP(name, warm_active_set=check) for name in BACKENDS for check in (True, False)]
BASELINES = [PseudoInverse("scale"), PseudoInverse("clip"), DampedLeastSquares(10.0)]


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(inputs=step_inputs())
def test_every_solver_gives_a_finite_step_inside_its_box(robot: Robot, inputs: StepInputs) -> None:
    Z, dU, relative, dt = inputs
    q = relative * robot.q_max  # |relative| > 1: outside the limits
    bounds = joint_step_bounds(robot, q, dt=dt)
    for solver in QP_SOLVERS:
        step = solver.solve(Z, dU, bounds)
        assert np.isfinite(step.dq).all(), solver.name
        assert bounds.contains(step.dq, tol=0.0), solver.name
        assert np.isfinite(step.objective)
    velocity = Bounds(bounds.velocity_lb, bounds.velocity_ub)
    for solver in BASELINES:
        step = solver.solve(Z, dU, bounds)
        assert np.isfinite(step.dq).all(), solver.name
        assert velocity.contains(step.dq, tol=0.0), solver.name
    assert np.isfinite(PseudoInverse("none").solve(Z, dU, bounds).dq).all()


def assert_qp_not_worse_than_feasible_baselines(robot: Robot, inputs: StepInputs) -> None:
    """The QP minimises the same task error (plus ½ρ‖dq‖²): a baseline step inside [lb, ub] is never better."""
    Z, dU, relative, dt = inputs
    bounds = joint_step_bounds(robot, relative * robot.q_max, dt=dt)
    for baseline in BASELINES:
        base = baseline.solve(Z, dU, bounds)
        if not bounds.contains(base.dq, tol=0.0):
            continue  # infeasible for the QP: no comparison
        for solver in QP_SOLVERS:
            rho = regularization_weight(Z, solver.regularization)
            allowance = rho * float(base.dq @ base.dq) + 1e-9 * (base.objective + 1.0)
            step = solver.solve(Z, dU, bounds)
            assert step.objective <= base.objective + allowance, (solver.name, baseline.name)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(inputs=step_inputs(FULL_RANK))
def test_qp_objective_is_never_above_a_feasible_baseline(robot: Robot, inputs: StepInputs) -> None:
    assert_qp_not_worse_than_feasible_baselines(robot, inputs)


def rank_one_example() -> StepInputs:
    rng = np.random.default_rng(2)
    Z = rng.normal(size=(6, 1)) @ rng.normal(size=(1, N_JOINTS)) * 1e3
    return Z, rng.uniform(-1.0, 1.0, size=6) * 100.0, np.zeros(N_JOINTS), 0.05


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(inputs=step_inputs(RANK_DEFICIENT))
@example(inputs=rank_one_example())
def test_qp_objective_is_never_above_a_feasible_baseline_for_rank_deficient_z(robot: Robot, inputs: StepInputs) -> None:
    assert_qp_not_worse_than_feasible_baselines(robot, inputs)


@pytest.mark.parametrize("backend", BACKENDS)
def test_unconstrained_step_for_a_rank_deficient_z_reaches_the_least_squares_minimum(backend: str) -> None:
    Z, dU, _, _ = rank_one_example()  # rank 1: dU is not reachable, the task error has a floor
    loose = Bounds(np.full(N_JOINTS, -10.0), np.full(N_JOINTS, 10.0))
    solver = QP(backend)
    step = solver.solve(Z, dU, loose)
    floor = task_objective(Z, dU, np.linalg.pinv(Z) @ dU)
    rho = regularization_weight(Z, solver.regularization)
    assert step.objective <= floor * (1.0 + 1e-9) + rho * float(step.dq @ step.dq)
    # (Not "dq equals pinv(Z) dU": the rounding of a rank-1 product leaves singular values ~1e-13
    # that the ρ-regularised step does not cut, so the two differ by ~1e-3 relative.)


# ----------------------------------------------------------------------------- safety and fallback


class FakeBackend:
    """A backend that returns whatever it is told to."""

    name = "fake"

    def __init__(self, x: np.ndarray | None, ok: bool = True, status: str = "fake status") -> None:
        self.x, self.ok, self.status = x, ok, status
        self.calls = 0

    def solve(
        self, problem: QPProblem, *, x0: np.ndarray | None = None, time_limit: float | None = None
    ) -> BackendResult:
        self.calls += 1
        return BackendResult(None if self.x is None else self.x.copy(), self.ok, self.status, 3)

    def reset(self) -> None:
        pass


@pytest.fixture
def tight_problem() -> Iterator[StepProblem]:
    rng = np.random.default_rng(6)
    Z = rng.normal(size=(6, N_JOINTS)) * 1e3
    dU = rng.uniform(-80.0, 80.0, size=6)
    lb, ub = np.full(N_JOINTS, -0.004), np.full(N_JOINTS, 0.006)
    yield StepProblem(Z, dU, Bounds(lb, ub), reference_step(Z, dU, lb, ub, DEFAULT_REGULARIZATION))


# (x, ok, backend status, what the message must say, polish)
BROKEN_ANSWERS = {
    "nan": (np.full(N_JOINTS, np.nan), True, "optimal", "non-finite", True),
    "inf": (np.full(N_JOINTS, np.inf), True, "optimal", "non-finite", True),
    "nan-not-ok": (np.full(N_JOINTS, np.nan), False, "iteration limit", "iteration limit", True),
    "not-ok-no-answer": (None, False, "infeasible", "infeasible", True),
    "not-ok-unpolished": (np.zeros(N_JOINTS), False, "infeasible", "infeasible", False),
    "none": (None, True, "no answer", "no answer", True),
    "wrong-shape": (np.zeros(N_JOINTS - 1), True, "short answer", "short answer", True),
}


@pytest.mark.parametrize("case", list(BROKEN_ANSWERS))
def test_a_broken_backend_falls_back_to_the_clipped_baseline(
    tight_problem: StepProblem, case: str, caplog: pytest.LogCaptureFixture
) -> None:
    x, ok, status, reason, polish = BROKEN_ANSWERS[case]
    solver = QP("daqp", polish=polish)
    fake = FakeBackend(x, ok, status)
    solver.backend = fake
    p = tight_problem
    with caplog.at_level(logging.WARNING, logger="qpservo"):
        step = solver.solve(p.Z, p.dU, p.bounds)
    assert fake.calls == 1
    assert np.isfinite(step.dq).all()
    assert p.bounds.contains(step.dq, tol=0.0)
    assert step.status is StepStatus.FALLBACK
    assert step.fallback
    assert "fake" in step.message
    assert reason in step.message
    np.testing.assert_array_equal(step.dq, p.bounds.clip(least_norm_step(p.Z, p.dU)))
    assert step.objective == pytest.approx(task_objective(p.Z, p.dU, step.dq))
    assert any("falling back" in record.getMessage() for record in caplog.records)


@pytest.mark.parametrize("case", ["nan", "nan-not-ok", "not-ok-no-answer", "not-ok-unpolished", "none"])
def test_strict_qp_raises_with_the_problem(tight_problem: StepProblem, case: str) -> None:
    x, ok, status, reason, polish = BROKEN_ANSWERS[case]
    solver = QP("daqp", strict=True, polish=polish)
    solver.backend = FakeBackend(x, ok, status)
    p = tight_problem
    with pytest.raises(SolverError, match=reason) as info:
        solver.solve(p.Z, p.dU, p.bounds)
    assert isinstance(info.value, QpservoError)
    assert isinstance(info.value.problem, QPProblem)
    expected = solver.build(p.Z, p.dU, p.bounds)
    np.testing.assert_array_equal(info.value.problem.H, expected.H)
    np.testing.assert_array_equal(info.value.problem.f, expected.f)
    np.testing.assert_array_equal(info.value.problem.ub, p.bounds.ub)


def test_a_short_stopped_answer_is_verified_by_the_polish(tight_problem: StepProblem) -> None:
    # A backend that stopped short ("solved inaccurate") with a finite answer: the exact polish
    # completes it, or the step falls back.
    p = tight_problem
    answer = p.reference + np.random.default_rng(9).normal(scale=1e-4, size=N_JOINTS)
    for strict in (False, True):
        solver = QP("daqp", strict=strict)
        solver.backend = FakeBackend(answer, ok=False, status="solved inaccurate")
        step = solver.solve(p.Z, p.dU, p.bounds)
        assert step.status is StepStatus.POLISHED
        assert not step.fallback
        assert "solved inaccurate" in step.message
        assert "verified" in step.message
        np.testing.assert_allclose(step.dq, p.reference, atol=DQ_TOL)


def test_an_overshooting_backend_is_projected(tight_problem: StepProblem) -> None:
    p = tight_problem
    answer = p.reference.copy()
    answer[2] = p.bounds.ub[2] + 1e-3
    answer[4] = p.bounds.lb[4] - 1e-3
    solver = QP("daqp", polish=False)
    solver.backend = FakeBackend(answer)
    step = solver.solve(p.Z, p.dU, p.bounds)
    assert step.status is StepStatus.PROJECTED
    assert not step.fallback
    assert "overshot" in step.message
    assert "0.001" in step.message
    assert p.bounds.contains(step.dq, tol=0.0)
    np.testing.assert_allclose(step.dq, np.clip(answer, p.bounds.lb, p.bounds.ub), atol=0)


def test_polish_repairs_an_overshooting_backend(tight_problem: StepProblem) -> None:
    p = tight_problem
    answer = p.reference + np.random.default_rng(7).normal(scale=1e-3, size=N_JOINTS)
    solver = QP("daqp")  # polish on by default
    solver.backend = FakeBackend(answer)
    step = solver.solve(p.Z, p.dU, p.bounds)
    assert p.bounds.contains(step.dq, tol=0.0)
    np.testing.assert_allclose(step.dq, p.reference, atol=DQ_TOL)
    assert step.status is StepStatus.POLISHED  # what happened: the backend overshot, the polish repaired it
    assert "overshot" in step.message


def test_a_tiny_overshoot_is_not_reported(tight_problem: StepProblem) -> None:
    p = tight_problem
    answer = np.clip(p.reference, p.bounds.lb, p.bounds.ub)
    answer[int(np.argmax(answer))] += 1e-12  # within the 1e-9 rad projection tolerance
    solver = QP("daqp", polish=False)
    solver.backend = FakeBackend(answer)
    step = solver.solve(p.Z, p.dU, p.bounds)
    assert step.status is StepStatus.OPTIMAL
    assert p.bounds.contains(step.dq, tol=0.0)


def test_solver_recovers_after_a_fallback(tight_problem: StepProblem) -> None:
    p = tight_problem
    solver = QP("daqp")
    real = solver.backend
    solver.backend = FakeBackend(np.full(N_JOINTS, np.nan))
    assert solver.solve(p.Z, p.dU, p.bounds).status is StepStatus.FALLBACK
    solver.backend = real
    step = solver.solve(p.Z, p.dU, p.bounds)
    assert step.status is StepStatus.OPTIMAL
    np.testing.assert_allclose(step.dq, p.reference, atol=DQ_TOL)


@pytest.mark.parametrize("delta", [1e-4, 1e-3])
@pytest.mark.parametrize("joint", [0, 3, 6])
def test_polish_releases_a_bound_that_is_not_active(joint: int, delta: float) -> None:
    # The backend's answer sits on a bound `delta` rad beyond the (inactive) optimum, in a box of a
    # short control period: the exact active-set polish must release it and return the optimum.
    rng = np.random.default_rng(8)
    Z = rng.normal(size=(2, N_JOINTS)) * 1e3
    dU = np.array([40.0, -70.0])
    optimum = regularized_least_norm(Z, dU, DEFAULT_REGULARIZATION)
    lb, ub = np.full(N_JOINTS, -0.1), np.full(N_JOINTS, 0.1)
    answer = optimum.copy()
    if optimum[joint] > 0:
        ub[joint] = answer[joint] = optimum[joint] + delta
    else:
        lb[joint] = answer[joint] = optimum[joint] - delta
    solver = QP("daqp", warm_active_set=False)
    solver.backend = FakeBackend(answer)
    step = solver.solve(Z, dU, Bounds(lb, ub))
    np.testing.assert_allclose(reference_step(Z, dU, lb, ub, DEFAULT_REGULARIZATION), optimum, atol=1e-9)
    np.testing.assert_allclose(step.dq, optimum, atol=DQ_TOL)


def test_polish_checks_multipliers_when_a_bound_is_infinite() -> None:
    rng = np.random.default_rng(6)
    Z = rng.normal(size=(6, N_JOINTS)) * 1e3
    dU = rng.uniform(-80.0, 80.0, size=6)
    lb, ub = np.full(N_JOINTS, -0.01), np.full(N_JOINTS, 0.015)
    reference = reference_step(Z, dU, lb, ub, DEFAULT_REGULARIZATION)
    active = (reference <= lb + 1e-9) | (reference >= ub - 1e-9)
    inactive = np.flatnonzero((reference > lb + 1e-6) & (reference < ub - 1e-6))
    assert active.any()
    assert inactive.size >= 2
    lb[inactive[0]] = -np.inf  # an inactive side: the optimum does not change
    answer = reference.copy()
    answer[inactive[-1]] = ub[inactive[-1]]  # a wrong active set: an inactive joint on its bound
    solver = QP("daqp", warm_active_set=False)
    solver.backend = FakeBackend(answer)
    step = solver.solve(Z, dU, Bounds(lb, ub))
    np.testing.assert_allclose(step.dq, reference, atol=DQ_TOL)


def test_unbounded_qp_step_is_the_least_norm_step_up_to_the_stated_shrink(robot: Robot) -> None:
    """With no bound active the QP answer is the pseudo-inverse step shrunk by ρ/(σ² + ρ) at most.

    The 2016 three-point task near Home (cond(Z) ≈ 3600 at Home, σ_min ≈ 1 px/rad, much smaller at
    some nearby configurations) with errors in every direction, the weak ones included; at Home the
    difference is below 1e-6 relative. The fast solve is the baseline's (the normal equations of
    ``Z Zᵀ``, accepted while LAPACK's estimate of their condition number is below 1e10): its rounding
    adds about 1e-16 cond(Z)² relative.
    """
    from qpservo.sequences import MARKER_START, marker_points

    camera = pa10_camera()
    rng = np.random.default_rng(11)
    solver = QP("daqp")
    world = marker_points(3) @ MARKER_START[:3, :3].T + MARKER_START[:3, 3]
    box = Bounds(np.full(N_JOINTS, -1e6), np.full(N_JOINTS, 1e6))
    for k in range(100):
        q = robot.home + (rng.normal(size=N_JOINTS) * 0.05 if k else 0.0)
        Z = image_task(robot, camera, q, world, depth=0.5).Z
        dU = rng.normal(size=6) * 20.0
        reference = np.linalg.pinv(Z) @ dU
        step = solver.solve(Z, dU, box)
        assert step.iterations == 0 and step.active_bounds == 0
        rel = float(np.linalg.norm(step.dq - reference) / np.linalg.norm(reference))
        sigma_min = float(np.linalg.svd(Z, compute_uv=False)[-1])
        rho = regularization_weight(Z, solver.regularization)
        rounding = 4e-16 * np.linalg.cond(Z) ** 2
        assert rel <= rho / sigma_min**2 + rounding + 1e-9, (k, rel, sigma_min)
        if k == 0:
            assert rel <= 1e-6


def test_soft_rows_are_solved_exactly_even_when_the_backend_calls_them_infeasible() -> None:
    """Soft rows are always feasible: a backend's 'infeasible' (daqp has said it) is rescued by the
    exact active-set method from a feasible point, and the step says what happened."""
    from reference import quadprog_step

    rng = np.random.default_rng(12)
    Z = rng.normal(size=(6, N_JOINTS)) * 1e3
    dU = rng.uniform(-80.0, 80.0, size=6)
    lb, ub = np.full(N_JOINTS, -0.01), np.full(N_JOINTS, 0.01)
    G = rng.normal(size=(4, N_JOINTS)) * 1e3
    h = rng.uniform(-5.0, 5.0, size=4)
    row = LinearInequality(G, h, soft=True, weight=10.0)
    solver = QP("daqp", regularization=1e-7)
    solver.backend = FakeBackend(None, ok=False, status="infeasible")
    step = solver.solve(Z, dU, Bounds(lb, ub), constraints=[row])
    assert step.status is StepStatus.POLISHED
    assert "infeasible" in step.message and "feasible point" in step.message
    rho = regularization_weight(Z, 1e-7)
    dq_ref, slack = quadprog_step(Z, dU, rho, lb, ub, soft=[(G, h, 10.0)])
    np.testing.assert_allclose(step.dq, dq_ref, atol=1e-7)
    assert step.slack == pytest.approx(float(slack[0]), abs=1e-6)


@pytest.mark.parametrize("backend", ["daqp", "osqp"])
def test_one_warm_qp_over_problems_of_every_shape_stays_in_its_box(
    backend: str, caplog: pytest.LogCaptureFixture
) -> None:
    """Fuzz campaign finding (issue 13): a working set kept from a problem of another size was
    reused, so joints beyond its length were never checked (steps outside the box, reported
    optimal) and index errors ended in the last-resort fallback; and a projected backend answer
    could break a hard row. Every answer is now checked against its box and rows before it is
    applied."""
    from benchmarks.fuzz_problems import hard_row_violation
    from benchmarks.fuzz_solvers import problem_of

    qp = QP(backend)
    unexpected = 0
    with caplog.at_level(logging.CRITICAL, logger="qpservo"):
        for pid in range(3000 if backend == "daqp" else 800):
            p, _ = problem_of(0, pid)
            step = qp.solve(p.Z, p.dU, p.bounds, constraints=p.constraints, terms=p.terms)
            assert np.all(step.dq >= p.bounds.lb - 1e-9) and np.all(step.dq <= p.bounds.ub + 1e-9), pid
            unexpected += step.message.startswith("unexpected")
            if step.status in (StepStatus.OPTIMAL, StepStatus.POLISHED, StepStatus.PROJECTED):
                assert hard_row_violation(p, step.dq) <= 1e-7, pid  # relative to each row's scale
    assert unexpected == 0


@given(
    st.lists(
        st.tuples(
            st.floats(-10, 10) | st.just(float("nan")),
            st.floats(-5, 0),
            st.floats(0, 5) | st.just(float("inf")),
        ),
        min_size=1,
        max_size=9,
    )
)
def test_the_box_check_of_every_answer_matches_numpy(joints: list[tuple[float, float, float]]) -> None:
    """The float loop that checks every exact answer against its box: the largest excess past the box
    (negative inside) as numpy computes it, and infinite for NaN, which is never inside."""
    from qpservo.solvers.qp import _box_excess

    x, lb, ub = (np.array(v) for v in zip(*joints, strict=True))
    out, size = _box_excess(x, lb, ub)
    if np.isnan(x).any():
        assert out == np.inf
        return
    assert out == max(float((lb - x).max()), float((x - ub).max()))
    assert size == float(np.abs(x).max())


# numpy reports the overflow it meets on the way (as a RuntimeWarning); the answer is what is tested.
@pytest.mark.filterwarnings(
    "ignore:overflow encountered:RuntimeWarning", "ignore:invalid value encountered:RuntimeWarning"
)
@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize(
    ("Z", "dU", "box"),
    [
        (np.zeros((1, 1)), np.array([1e300]), 1.0),  # the task's numbers overflow: once NaN, "optimal"
        (np.array([[1e-8]]), np.array([1e300]), np.inf),  # the optimum itself is beyond float range
        (np.full((2, 3), 1e200), np.ones(2), 1.0),  # ‖Z‖² overflows
    ],
)
def test_a_problem_beyond_float_range_ends_in_the_safe_step_and_says_so(
    backend: str, Z: np.ndarray, dU: np.ndarray, box: float
) -> None:
    n = Z.shape[1]
    bounds = Bounds(np.full(n, -box), np.full(n, box))
    step = QP(backend).solve(Z, dU, bounds)
    assert step.status is StepStatus.FALLBACK and step.fallback
    assert "float range" in step.message
    assert np.isfinite(step.dq).all() and bounds.contains(step.dq, tol=0.0)
    with pytest.raises(SolverError, match="float range"):
        QP(backend, strict=True).solve(Z, dU, bounds)


@settings(max_examples=150, deadline=None, derandomize=True)
@given(
    seed=st.integers(0, 2**31 - 1),
    exponent=st.floats(0.0, 9.0),
    rows=st.sampled_from([2, 6]),
    backend=st.sampled_from(DIRECT_BACKENDS),
)
def test_the_steps_objective_is_the_task_error_of_its_dq_at_any_scale(
    seed: int, exponent: float, rows: int, backend: str
) -> None:
    """``Step.objective`` is ``½‖Z dq − dU‖²`` of the step taken, also for a Jacobian of 1e9 px/rad
    (the dual formula ``½ρ²‖y‖²`` was off by 1.5 % there; a rounding past the box was not re-evaluated)."""
    rng = np.random.default_rng(seed)
    Z = rng.normal(size=(rows, 7)) * 10.0**exponent
    dU = rng.normal(size=rows) * 10.0 ** rng.uniform(-2.0, 4.0)
    box = 10.0 ** rng.uniform(-4.0, -1.0, size=7)
    step = QP(backend).solve(Z, dU, Bounds(-box, box))
    r = Z @ step.dq - dU
    task = 0.5 * float(r @ r)
    assert step.objective == pytest.approx(task, rel=1e-9, abs=1e-12 * (1.0 + 0.5 * float(dU @ dU))), step.status


@pytest.mark.parametrize("pid", [8654, 14074, 15774])
def test_the_objective_of_campaign_problems_is_their_task_error(pid: int) -> None:
    from benchmarks.fuzz_solvers import problem_of

    p, _ = problem_of(0, pid)
    step = QP("daqp").solve(p.Z, p.dU, p.bounds, constraints=p.constraints, terms=p.terms)
    r = p.Z @ step.dq - p.dU
    assert step.objective == pytest.approx(0.5 * float(r @ r), rel=1e-9, abs=1e-15)


@pytest.mark.parametrize("name", ["regularization", "solver_regularization", "tolerance"])
def test_the_qps_weights_and_tolerance_cannot_be_reassigned(name: str) -> None:
    """Review defect: assigning ``tolerance`` (given to the backend when it is built) or
    ``regularization`` (the rows' and the backend's ridges are derived from it) was silently ignored
    or half taken."""
    qp = QP("daqp")
    with pytest.raises(AttributeError, match=f"{name}: fixed"):
        setattr(qp, name, getattr(qp, name))


def test_assigning_a_backend_checks_it_and_renames_the_solver(tight_problem: StepProblem) -> None:
    """Review defect: ``qp.backend`` was a plain attribute: anything was taken (the next solve then
    raised inside, into a logged fallback), and the solver kept the old backend's name."""
    p = tight_problem
    qp = QP("daqp", warm_active_set=False)
    qp.backend = FakeBackend(p.reference)  # type: ignore[assignment]
    assert (qp.backend_name, qp.name) == ("fake", "qp-fake")
    step = qp.solve(p.Z, p.dU, p.bounds)
    assert qp.backend.calls == 1 and step.status is StepStatus.OPTIMAL  # type: ignore[attr-defined]
    qp.backend = "osqp"  # type: ignore[assignment]
    assert qp.name == "qp-osqp" and type(qp.backend).__name__ == "OsqpBackend"
    for bad in (object(), None, 3):
        with pytest.raises(UnknownBackendError, match="backend: expected a backend name"):
            qp.backend = bad  # type: ignore[assignment]
    with pytest.raises(UnknownBackendError, match="unknown QP backend"):
        qp.backend = "nonesuch"  # type: ignore[assignment]
    assert qp.name == "qp-osqp"  # a refused backend leaves the solver as it was


@pytest.mark.parametrize("name", ["warm_active_set", "polish", "strict"])
def test_a_qps_switches_are_bools_when_built_and_when_assigned(name: str) -> None:
    """``QP(polish="no")`` was truthy, so the polish stayed on; now a switch is a bool."""
    for bad in ("no", 1, None):
        with pytest.raises(ShapeError, match=f"{name}: expected True or False"):
            QP("daqp", **{name: bad})
    qp = QP("daqp")
    setattr(qp, name, False)
    assert getattr(qp, name) is False
    with pytest.raises(ShapeError, match=f"{name}: expected True or False"):
        setattr(qp, name, "False")
    assert getattr(qp, name) is False
