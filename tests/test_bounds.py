"""Tests of qpservo.bounds: the per-step joint box from velocity and position limits."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qpservo.bounds import Bounds, joint_step_bounds, motion_time
from qpservo.errors import BoundsError, NonFiniteError, ShapeError, TimingError
from qpservo.robot import Robot

PA10_Q_MAX = np.deg2rad([180.0, 94.0, 180.0, 143.0, 270.0, 120.0, 360.0])
PA10_V_MAX = np.deg2rad([90.0, 94.0, 180.0, 143.0, 270.0, 120.0, 360.0])


# ----------------------------------------------------------------------------- formula


@pytest.mark.parametrize(("dt", "tau"), [(0.005, 0.0), (0.05, 0.0), (1.0, 0.0), (0.05, 0.02), (0.02, 0.0199)])
def test_joint_step_bounds_formula(robot: Robot, dt: float, tau: float) -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        q = rng.uniform(-PA10_Q_MAX, PA10_Q_MAX)
        b = joint_step_bounds(robot, q, dt=dt, tau=tau)
        velocity = PA10_V_MAX * (dt - tau)
        np.testing.assert_allclose(b.lb, np.maximum(-velocity, -PA10_Q_MAX - q), rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(b.ub, np.minimum(velocity, PA10_Q_MAX - q), rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(b.velocity_lb, -velocity, rtol=1e-12)
        np.testing.assert_allclose(b.velocity_ub, velocity, rtol=1e-12)
        assert b.n == 7


def test_joint_step_bounds_near_a_limit(robot: Robot) -> None:
    q = np.array(robot.home)
    q[1] = robot.q_max[1] - 0.001  # 1 mrad below joint 2's upper limit
    b = joint_step_bounds(robot, q, dt=0.05)
    assert b.ub[1] == pytest.approx(0.001, rel=1e-9)
    assert b.lb[1] == pytest.approx(-PA10_V_MAX[1] * 0.05, rel=1e-12)
    q[1] = robot.q_max[1]  # on the limit: may only move back
    b = joint_step_bounds(robot, q, dt=0.05)
    assert b.ub[1] == 0.0
    assert b.lb[1] < 0.0


def test_motion_time() -> None:
    assert motion_time(0.05) == pytest.approx(0.05)
    assert motion_time(0.05, 0.02) == pytest.approx(0.03)


@pytest.mark.parametrize(
    ("dt", "tau", "name"),
    [(0.01, 0.01, "dt, tau"), (0.01, 0.02, "dt, tau"), (0.0, 0.0, "dt"), (-0.01, 0.0, "dt"), (0.05, -0.001, "tau")],
)
def test_joint_step_bounds_rejects_bad_timing(robot: Robot, dt: float, tau: float, name: str) -> None:
    with pytest.raises(TimingError, match=name) as info:
        joint_step_bounds(robot, robot.home, dt=dt, tau=tau)
    assert isinstance(info.value, ValueError)


@pytest.mark.parametrize(("dt", "tau"), [(math.nan, 0.0), (math.inf, 0.0), (0.05, math.nan)])
def test_joint_step_bounds_rejects_non_finite_timing(robot: Robot, dt: float, tau: float) -> None:
    with pytest.raises(NonFiniteError, match=r"^dt" if not math.isfinite(dt) else r"^tau"):
        joint_step_bounds(robot, robot.home, dt=dt, tau=tau)


def test_joint_step_bounds_rejects_a_configuration_of_the_wrong_length(robot: Robot) -> None:
    with pytest.raises(ShapeError, match="q"):
        joint_step_bounds(robot, np.zeros(6), dt=0.05)


# ----------------------------------------------------------------------------- outside the limits


@settings(max_examples=150, deadline=None)
@given(
    relative=st.lists(st.floats(-1.5, 1.5), min_size=7, max_size=7),
    dt=st.sampled_from([0.005, 0.01, 0.05, 1.0]),
)
def test_a_joint_outside_its_limits_may_move_back_never_further_out(
    robot: Robot, relative: list[float], dt: float
) -> None:
    # relative = ±1 is on a limit; |relative| > 1 outside it, by up to half the range.
    q = np.asarray(relative) * robot.q_max
    b = joint_step_bounds(robot, q, dt=dt)
    assert (b.lb <= b.ub).all()  # never empty
    assert b.contains(np.zeros(7), tol=0.0)  # staying put is always allowed
    above, below = q > robot.q_max, q < robot.q_min
    inside = ~(above | below)
    # Never further out: the outward bound is 0 for joints outside, the limit for joints inside.
    np.testing.assert_array_equal(b.ub[above], 0.0)
    np.testing.assert_array_equal(b.lb[below], 0.0)
    assert (q + b.ub <= np.maximum(q, robot.q_max) + 1e-12).all()
    assert (q + b.lb >= np.minimum(q, robot.q_min) - 1e-12).all()
    assert (q[inside] + b.ub[inside] <= robot.q_max[inside] + 1e-12).all()
    assert (q[inside] + b.lb[inside] >= robot.q_min[inside] - 1e-12).all()
    # Moving back in is allowed, at the velocity limit or as far as the far limit.
    velocity = robot.v_max * dt
    np.testing.assert_allclose(b.lb[above], -velocity[above], rtol=1e-12)
    np.testing.assert_allclose(b.ub[below], velocity[below], rtol=1e-12)
    # And never faster than the velocity limit.
    assert (b.lb >= -velocity * (1 + 1e-12)).all()
    assert (b.ub <= velocity * (1 + 1e-12)).all()
    np.testing.assert_allclose(b.velocity_ub, velocity, rtol=1e-12)


# ----------------------------------------------------------------------------- the Bounds type


def test_bounds_keeps_a_separate_velocity_box() -> None:
    b = Bounds(lb=[-0.1, 0.0], ub=[0.2, 0.3], velocity_lb=[-0.5, -0.5], velocity_ub=[0.5, 0.5])
    np.testing.assert_array_equal(b.lb, [-0.1, 0.0])
    np.testing.assert_array_equal(b.ub, [0.2, 0.3])
    np.testing.assert_array_equal(b.velocity_lb, [-0.5, -0.5])
    np.testing.assert_array_equal(b.velocity_ub, [0.5, 0.5])
    assert b.lb.dtype == np.float64
    assert b.n == 2


def test_bounds_velocity_box_defaults_to_the_box() -> None:
    b = Bounds(lb=[-0.1, -0.2], ub=[0.2, 0.3])
    np.testing.assert_array_equal(b.velocity_lb, b.lb)
    np.testing.assert_array_equal(b.velocity_ub, b.ub)


def test_bounds_accepts_infinite_sides() -> None:
    b = Bounds(lb=[-np.inf, -1.0], ub=[np.inf, 1.0])
    assert b.contains([1e300, 0.5])


def test_bounds_contains_and_clip() -> None:
    b = Bounds(lb=[-0.1, 0.0, -1.0], ub=[0.1, 0.3, -0.5])
    assert b.contains([0.1, 0.0, -0.5])
    assert b.contains([0.1 + 1e-10, 0.0, -0.5])  # within the default tolerance
    assert not b.contains([0.1 + 1e-6, 0.0, -0.5])
    np.testing.assert_array_equal(b.clip([0.5, -0.2, -0.7]), [0.1, 0.0, -0.7])
    # Non-finite entries become the point of the box nearest 0.
    np.testing.assert_array_equal(b.clip([np.nan, np.inf, -np.inf]), [0.0, 0.0, -0.5])


def test_bounds_with_lb_above_ub_is_rejected() -> None:
    with pytest.raises(BoundsError, match=r"lb, ub.*joints \[1\]"):
        Bounds(lb=[-0.1, 0.2], ub=[0.1, 0.1])
    with pytest.raises(BoundsError, match="velocity_lb, velocity_ub"):
        Bounds(lb=[-0.1, -0.1], ub=[0.1, 0.1], velocity_lb=[0.5, -0.5], velocity_ub=[0.4, 0.5])


@pytest.mark.parametrize("field", ["lb", "ub", "velocity_lb", "velocity_ub"])
def test_bounds_with_nan_is_rejected(field: str) -> None:
    values = {"lb": [-0.1, -0.1], "ub": [0.1, 0.1], "velocity_lb": [-0.2, -0.2], "velocity_ub": [0.2, 0.2]}
    values[field] = [0.0, np.nan]
    with pytest.raises(BoundsError, match=field):
        Bounds(**values)


def test_bounds_with_mismatched_shapes_is_rejected() -> None:
    with pytest.raises(ShapeError, match="ub"):
        Bounds(lb=[-0.1, -0.1], ub=[0.1, 0.1, 0.1])
    with pytest.raises(ShapeError, match="lb"):
        Bounds(lb=[[-0.1, -0.1]], ub=[0.1, 0.1])
    with pytest.raises(ShapeError, match="velocity_ub"):
        Bounds(lb=[-0.1], ub=[0.1], velocity_ub=[0.2, 0.2])


def test_an_infinite_bound_on_the_wrong_side_is_refused() -> None:
    with pytest.raises(BoundsError, match="lb"):
        Bounds([np.inf], [np.inf])
    with pytest.raises(BoundsError, match="ub"):
        Bounds([-np.inf], [-np.inf])
    b = Bounds([-np.inf], [np.inf])  # unbounded is fine
    assert b.contains([1e300])


def test_bounds_copy_their_arrays() -> None:
    lb, ub = -np.ones(3), np.ones(3)
    b = Bounds(lb, ub)
    lb[0] = 5.0
    assert b.lb[0] == -1.0


def test_bounds_accept_array_likes_and_store_read_only_float_arrays() -> None:
    """Review defect: fields typed FloatArray held whatever was passed (lists)."""
    b = Bounds([-1, -2], [1, 2])
    for name in ("lb", "ub", "velocity_lb", "velocity_ub", "acceleration_lb", "acceleration_ub", "previous"):
        arr = getattr(b, name)
        assert isinstance(arr, np.ndarray) and arr.dtype == np.float64 and arr.shape == (2,)
        assert not arr.flags.writeable
    with pytest.raises(AttributeError):
        b.lb = np.zeros(2)  # type: ignore[misc]
    np.testing.assert_array_equal(b.acceleration_lb, -np.inf)
    np.testing.assert_array_equal(b.previous, 0.0)


def test_less_than_a_nanosecond_left_for_motion_is_refused() -> None:
    from qpservo.bounds import MIN_SPAN

    assert motion_time(MIN_SPAN) == MIN_SPAN
    for dt, tau in ((5e-324, 0.0), (1e-10, 0.0), (0.01, 0.01 - 1e-12)):
        with pytest.raises(TimingError, match="left for motion"):
            motion_time(dt, tau)
    with pytest.raises(NonFiniteError, match="dt"):
        motion_time(10**400)  # an int beyond float range


def test_contains_and_clip_name_a_step_of_the_wrong_length() -> None:
    b = Bounds(-np.ones(7), np.ones(7))
    for call in (b.contains, b.clip):
        with pytest.raises(ShapeError, match=r"dq: expected shape \(7,\)"):
            call(np.zeros(3))
    with pytest.raises(ShapeError, match="tol"):
        b.contains(np.zeros(7), tol=None)  # type: ignore[arg-type]


def test_joint_step_bounds_names_a_robot_that_is_not_one() -> None:
    with pytest.raises(ShapeError, match=r"robot: expected a qpservo\.Robot"):
        joint_step_bounds(None, np.zeros(7), dt=0.01)
