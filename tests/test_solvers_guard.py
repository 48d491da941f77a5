"""The servo's guard around a step solver of the user's (`qpservo.solvers.guard`): whatever the solver
returns or raises, the period ends in a finite step inside its bounds, and the step says how."""

from __future__ import annotations

import logging
import time
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qpservo import QP, DampedLeastSquares, ImageServo, PseudoInverse, StepStatus, pa10, pa10_camera
from qpservo.errors import SolverError
from qpservo.solvers import Predictive, Step
from qpservo.solvers.guard import is_builtin
from qpservo.solvers.pinv import least_norm_step

ROBOT, CAMERA = pa10(), pa10_camera()
Q = np.array(ROBOT.home)
PIXELS = np.array([[500.0, 380.0], [540.0, 380.0], [500.0, 420.0]])


class Scripted:
    """A user's solver (only ``solve``) that returns, or raises, what it was given."""

    name = "scripted"

    def __init__(self, answer: Any, *, delay: float = 0.0) -> None:
        self.answer = answer
        self.delay = delay

    def solve(self, Z, dU, bounds, *, constraints=(), terms=(), deadline=None):  # type: ignore[no-untyped-def]
        if self.delay:
            time.sleep(self.delay)
        if isinstance(self.answer, BaseException):
            raise self.answer
        if callable(self.answer):
            return self.answer(Z, dU, bounds)
        return self.answer

    def reset(self) -> None:
        pass


def _step(dq: Any) -> Step:
    return Step(dq, StepStatus.OPTIMAL, 0.0, 0.0, 0)


def _run(solver: Any, **kwargs: Any) -> Any:
    servo = ImageServo(ROBOT, CAMERA, solver, target=PIXELS + 5.0)
    return servo.step(Q, PIXELS, dt=0.01, **kwargs)


@pytest.mark.parametrize(
    ("answer", "status", "reason"),
    [
        (_step(np.full(7, np.nan)), StepStatus.FALLBACK, "not finite"),
        (_step(np.full(7, np.inf)), StepStatus.FALLBACK, "not finite"),
        (None, StepStatus.FALLBACK, "NoneType"),
        ((np.zeros(7), "optimal"), StepStatus.FALLBACK, "tuple"),
        (_step(np.zeros(2)), StepStatus.FALLBACK, "(7,)"),
        (_step(np.zeros(7, dtype=np.float32)), StepStatus.FALLBACK, "float64"),
        (_step([0.0] * 7), StepStatus.FALLBACK, "float64"),
        (RuntimeError("boom"), StepStatus.FALLBACK, "raised RuntimeError: boom"),
        (ZeroDivisionError("division by zero"), StepStatus.FALLBACK, "raised ZeroDivisionError"),
    ],
)
def test_a_bad_answer_from_a_users_solver_ends_in_the_safe_step(answer: Any, status: StepStatus, reason: str) -> None:
    out = _run(Scripted(answer), deadline=None)
    step = out.step
    assert step.status is status and step.fallback
    assert reason in step.message
    assert np.isfinite(step.dq).all() and step.dq.shape == (7,)
    assert out.bounds.contains(step.dq, tol=0.0)
    # the safe step is the clipped least-norm step (the three-point task is nearly singular: the
    # documented least-norm step, not another method's answer, which differs by ~4e-7 here)
    np.testing.assert_array_equal(step.dq, out.bounds.clip(least_norm_step(out.Z, out.dU)))


def test_a_step_outside_its_bounds_is_clipped_into_them_and_says_so(caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.WARNING, logger="qpservo"):
        out = _run(Scripted(lambda Z, dU, bounds: _step(bounds.ub + 0.5)), deadline=None)
    step = out.step
    assert step.status is StepStatus.PROJECTED and not step.fallback
    assert "leaves its bounds by 0.5 rad" in step.message
    np.testing.assert_array_equal(step.dq, out.bounds.ub)
    assert step.objective == pytest.approx(0.5 * float(np.sum((out.Z @ step.dq - out.dU) ** 2)))
    assert "leaves its bounds" in caplog.text


def test_a_good_answer_passes_unchanged() -> None:
    dq = np.full(7, 1e-4)
    out = _run(Scripted(_step(dq)), deadline=None)
    assert out.step.status is StepStatus.OPTIMAL
    assert out.step.dq is dq


def test_a_users_solver_past_its_deadline_gives_the_safe_step() -> None:
    out = _run(Scripted(_step(np.zeros(7)), delay=0.02), deadline=0.005)
    assert out.step.status is StepStatus.DEADLINE and out.step.fallback
    assert "missed the deadline of 5 ms" in out.step.message
    assert out.bounds.contains(out.step.dq, tol=0.0)


def test_qpservo_errors_of_a_users_solver_pass_through() -> None:
    with pytest.raises(SolverError, match="strict"):
        _run(Scripted(SolverError("strict: no step")), deadline=None)


def test_the_velocity_the_servo_remembers_is_that_of_the_safe_step() -> None:
    servo = ImageServo(ROBOT, CAMERA, Scripted(_step(np.full(7, np.nan))), target=PIXELS + 5.0)
    out = servo.step(Q, PIXELS, dt=0.01, deadline=None)
    np.testing.assert_allclose(servo.v_prev, out.step.dq / 0.01)
    assert np.isfinite(servo.v_prev).all()


def test_a_users_period_planner_is_guarded_too() -> None:
    class Planner(Scripted):
        def solve_period(self, context, dU, bounds, constraints, terms, *, limits, gain, deadline):  # type: ignore[no-untyped-def]
            return _step(np.full(7, np.nan))

    out = _run(Planner(None), deadline=None)
    assert out.step.status is StepStatus.FALLBACK and "not finite" in out.step.message
    assert out.bounds.contains(out.step.dq, tol=0.0)


def test_only_qpservos_own_solvers_go_unguarded() -> None:
    for solver in (QP("daqp"), Predictive(), PseudoInverse(), DampedLeastSquares(1.0)):
        assert is_builtin(solver)

    class MyQP(QP):
        pass

    assert not is_builtin(MyQP("daqp"))  # a subclass may override anything
    assert not is_builtin(Scripted(None))
    servo = ImageServo(ROBOT, CAMERA, QP("daqp"), target=PIXELS + 5.0)
    assert servo._solve == servo.solver.solve_trusted  # no wrapper on the hot path
    servo.solver = Scripted(_step(np.full(7, np.nan)))  # assigning rebinds, guard included
    assert servo.step(Q, PIXELS, dt=0.01, deadline=None).step.status is StepStatus.FALLBACK


@st.composite
def user_answers(draw: st.DrawFn) -> Any:
    """What a user's solver might hand back: a Step with any dq (shape, dtype, NaN, inf, huge, far out
    of its box), something that is not a Step, or an exception."""
    kind = draw(st.sampled_from(["step", "step", "step", "none", "tuple", "raise", "qpservo-raise"]))
    if kind == "none":
        return None
    if kind == "tuple":
        return (np.zeros(7), "optimal")
    if kind == "raise":
        return draw(st.sampled_from([RuntimeError("boom"), ValueError("bad"), ZeroDivisionError("0")]))
    if kind == "qpservo-raise":
        return SolverError("strict: no step")
    n = draw(st.sampled_from([7, 7, 7, 0, 2, 8]))
    values = draw(
        st.lists(
            st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-1.0, 1.0)),
            min_size=n,
            max_size=n,
        )
    )
    dtype = draw(st.sampled_from([np.float64, np.float64, np.float32]))
    with np.errstate(over="ignore"):  # float32 of a huge value is inf: one more bad answer
        return _step(np.asarray(values, dtype=dtype))


@settings(max_examples=200, deadline=None, derandomize=True)
@given(answer=user_answers(), limits=st.sampled_from(["default", "acceleration"]))
def test_whatever_a_users_solver_returns_the_command_is_finite_and_inside_its_bounds(answer: Any, limits: str) -> None:
    from qpservo import DEFAULT_LIMITS, AccelerationLimit, PositionLimit, VelocityLimit

    chosen = (
        DEFAULT_LIMITS if limits == "default" else (VelocityLimit(), PositionLimit(braking=True), AccelerationLimit())
    )
    servo = ImageServo(ROBOT, CAMERA, Scripted(answer), target=PIXELS + 5.0, limits=chosen)
    for _ in range(2):  # a second period starts from the velocity the first one left
        try:
            out = servo.step(Q, PIXELS, dt=0.01, deadline=None)
        except SolverError:
            assert isinstance(answer, SolverError)  # qpservo's own typed errors pass through
            return
        dq = out.step.dq
        assert isinstance(dq, np.ndarray) and dq.dtype == np.float64 and dq.shape == (7,)
        assert np.isfinite(dq).all()
        assert out.bounds.contains(dq, tol=0.0), (out.step.status, out.step.message)
        assert out.step.fallback == (out.step.status in (StepStatus.FALLBACK, StepStatus.DEADLINE))
        if out.step.status in (StepStatus.FALLBACK, StepStatus.PROJECTED):
            assert out.step.message.startswith("solver scripted")
        assert np.isfinite(servo.v_prev).all()
