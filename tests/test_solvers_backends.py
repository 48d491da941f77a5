"""Tests of qpservo.solvers.backends and the QP's safety around them: the defects a fuzz campaign
found in 0.1.0 (issue 13), each with a regression test, and the per-step deadline."""

from __future__ import annotations

import logging
import time

import numpy as np
import pytest

from qpservo.bounds import Bounds
from qpservo.errors import SolverError
from qpservo.solvers import QP, BackendResult, QPProblem, StepStatus, least_norm_step
from qpservo.solvers.backends import make_backend

N = 7


def problem(seed: int = 0, rows: int = 6) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return rng.normal(size=(rows, N)) * 1e3, rng.uniform(-80.0, 80.0, size=rows)


@pytest.mark.parametrize("backend", ["daqp", "proxqp", "osqp"])
def test_infinite_bounds_after_an_active_set_do_not_stick_the_backend(backend: str) -> None:
    """0.1.0: daqp got ±inf raw, returned NaN flagged optimal, and every later step fell back."""
    Z, dU = problem(1)
    solver = QP(backend, warm_active_set=False)
    tight = Bounds(np.full(N, -1e-3), np.full(N, 1e-3))
    assert solver.solve(Z, 100.0 * dU, tight).active_bounds == N  # all seven bounds active
    lb, ub = tight.lb.copy(), tight.ub.copy()
    lb[0], ub[0] = -np.inf, np.inf
    for k in range(5):
        step = solver.solve(Z, (1.0 + 0.1 * k) * 100.0 * dU, Bounds(lb, ub))
        assert step.status in (StepStatus.OPTIMAL, StepStatus.POLISHED), step.message
        assert not step.fallback
        fresh = QP(backend, warm_active_set=False).solve(Z, (1.0 + 0.1 * k) * 100.0 * dU, Bounds(lb, ub))
        np.testing.assert_allclose(step.dq, fresh.dq, atol=1e-9)


def _break(backend_name: str, how: str):  # type: ignore[no-untyped-def]
    """A direct backend whose solver call raises, returns None, or returns a non-array."""
    backend = make_backend(backend_name, tolerance=1e-10)
    original = backend._solve  # type: ignore[attr-defined]

    def broken(p, x0, time_limit):  # type: ignore[no-untyped-def]
        original(p, x0, time_limit)
        if how == "raises":
            raise RuntimeError("solver crashed")
        if how == "none":
            return None, True, "optimal", 1
        if how == "string":
            return "not an array", True, "optimal", 1
        return np.zeros(N - 2), True, "optimal", 1  # wrong shape

    backend._solve = broken  # type: ignore[attr-defined]
    return backend


@pytest.mark.parametrize("how", ["raises", "none", "string", "shape"])
@pytest.mark.parametrize("backend", ["daqp", "proxqp", "osqp"])
def test_a_direct_backend_that_misbehaves_falls_back(backend: str, how: str, caplog: pytest.LogCaptureFixture) -> None:
    """0.1.0: a direct backend that raised or returned None/garbage crashed solve and simulate."""
    Z, dU = problem(2)
    bounds = Bounds(np.full(N, -4e-3), np.full(N, 6e-3))
    solver = QP(_break(backend, how), warm_active_set=False)
    with caplog.at_level(logging.WARNING, logger="qpservo"):
        step = solver.solve(Z, dU, bounds)
    assert step.status is StepStatus.FALLBACK and step.fallback
    assert np.isfinite(step.dq).all() and bounds.contains(step.dq, tol=0.0)
    np.testing.assert_array_equal(step.dq, bounds.clip(least_norm_step(Z, dU)))
    assert caplog.records
    strict = QP(_break(backend, how), warm_active_set=False, strict=True)
    with pytest.raises(SolverError) as info:
        strict.solve(Z, dU, bounds)
    assert isinstance(info.value.problem, QPProblem)


def test_a_user_backend_that_raises_falls_back_and_the_next_step_recovers() -> None:
    class Flaky:
        name = "flaky"

        def __init__(self) -> None:
            self.calls = 0
            self.real = make_backend("daqp", tolerance=1e-10)

        def solve(self, problem: QPProblem, *, x0=None, time_limit=None) -> BackendResult:  # type: ignore[no-untyped-def]
            self.calls += 1
            if self.calls == 1:
                raise ValueError("bad day")
            return self.real.solve(problem, x0=x0, time_limit=time_limit)

        def reset(self) -> None:
            self.real.reset()

    Z, dU = problem(3)
    bounds = Bounds(np.full(N, -4e-3), np.full(N, 6e-3))
    solver = QP(Flaky(), warm_active_set=False)
    first = solver.solve(Z, dU, bounds)
    assert first.status is StepStatus.FALLBACK and "flaky raised ValueError" in first.message
    second = solver.solve(Z, dU, bounds)
    assert second.status is StepStatus.OPTIMAL
    np.testing.assert_allclose(second.dq, QP("daqp").solve(Z, dU, bounds).dq, atol=1e-9)


def test_an_internal_error_still_ends_in_a_step(monkeypatch: pytest.MonkeyPatch) -> None:
    import qpservo.solvers.qp as qp_module

    def boom(*args, **kwargs):  # type: ignore[no-untyped-def]
        raise ZeroDivisionError("float division by zero")

    monkeypatch.setattr(qp_module, "try_working_set", boom)
    Z, dU = problem(4)
    bounds = Bounds(np.full(N, -4e-3), np.full(N, 6e-3))
    step = QP("daqp").solve(Z, dU, bounds)
    assert step.status is StepStatus.FALLBACK and "ZeroDivisionError" in step.message
    assert bounds.contains(step.dq, tol=0.0)


class Slow:
    """A backend that takes ``delay`` seconds, then answers correctly."""

    name = "slow"

    def __init__(self, delay: float) -> None:
        self.delay = delay
        self.real = make_backend("daqp", tolerance=1e-10)
        self.limits: list[float | None] = []

    def solve(self, problem: QPProblem, *, x0=None, time_limit=None) -> BackendResult:  # type: ignore[no-untyped-def]
        self.limits.append(time_limit)
        time.sleep(self.delay)
        return self.real.solve(problem, x0=x0)

    def reset(self) -> None:
        self.real.reset()


def test_a_solve_past_its_deadline_ends_in_the_safe_step_with_status_deadline() -> None:
    Z, dU = problem(5)
    bounds = Bounds(np.full(N, -4e-3), np.full(N, 6e-3))
    slow = Slow(0.02)
    solver = QP(slow, warm_active_set=False)
    step = solver.solve(Z, dU, bounds, deadline=0.005)
    assert step.status is StepStatus.DEADLINE and step.fallback
    assert "deadline" in step.message
    np.testing.assert_array_equal(step.dq, bounds.clip(least_norm_step(Z, dU)))
    assert slow.limits[-1] is not None and slow.limits[-1] <= 0.005  # the backend was given the budget
    # Without a deadline the same backend's answer is used.
    on_time = solver.solve(Z, dU, bounds)
    assert on_time.status is StepStatus.OPTIMAL


@pytest.mark.parametrize("backend", ["daqp", "proxqp", "osqp"])
def test_each_backend_takes_its_time_budget(backend: str) -> None:
    """The budget reaches the solver's own limit (daqp and OSQP time_limit, ProxQP max_iter)."""
    Z, dU = problem(6)
    solver = QP(backend, warm_active_set=False)
    bounds = Bounds(np.full(N, -4e-3), np.full(N, 6e-3))
    step = solver.solve(Z, dU, bounds, deadline=1.0)
    assert step.status in (StepStatus.OPTIMAL, StepStatus.POLISHED)
    b = solver.backend
    if backend == "daqp" or backend == "osqp":
        assert 0.0 < b._time_limit <= 1.0  # type: ignore[attr-defined]
    else:
        assert b._qp.settings.max_iter <= b.max_iter  # type: ignore[attr-defined]


def test_deadline_argument_is_checked() -> None:
    from qpservo.errors import RangeError

    Z, dU = problem(7)
    bounds = Bounds(np.full(N, -4e-3), np.full(N, 6e-3))
    for bad in (0.0, -1.0):
        with pytest.raises(RangeError, match="deadline"):
            QP("daqp").solve(Z, dU, bounds, deadline=bad)
    QP("daqp").solve(Z, dU, bounds, deadline=float("inf"))  # inf: no limit
