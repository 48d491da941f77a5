"""Tests of qpservo.limits: each limit's formula, the braking bound against the discrete dynamics, the
priority of boxes, and every limit (alone and combined) solved by the QP against independent solvers."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from reference import bvls, quadprog_step

from qpservo import Camera, Robot, pa10, pa10_camera
from qpservo.errors import BoundsError, NonFiniteError, RangeError, ShapeError, TimingError
from qpservo.limits import (
    AccelerationLimit,
    Constraint,
    FieldOfView,
    JointDamper,
    Limit,
    PositionLimit,
    StepContext,
    VelocityLimit,
    bounds_from_limits,
    braking_velocity,
    make_context,
)
from qpservo.models import panda
from qpservo.solvers import QP, regularization_weight
from qpservo.task import image_task

ROBOT = pa10()
CAMERA = pa10_camera()
N = ROBOT.n


def pa10_context(seed: int, *, dt: float = 0.01, tau: float = 0.002, spread: float = 0.2) -> StepContext:
    """A PA10 context near Home: 3 points 0.5 m ahead, a previous velocity, the image task."""
    rng = np.random.default_rng(seed)
    q = np.clip(ROBOT.home + rng.normal(scale=spread, size=N), ROBOT.q_min, ROBOT.q_max)
    T = ROBOT.camera_pose(q)
    points = np.array([[0.0, 0.0, 0.5], [0.1, 0.0, 0.5], [0.0, 0.1, 0.5]]) + rng.normal(scale=0.05, size=3)
    task = image_task(ROBOT, CAMERA, q, points @ T[:3, :3].T + T[:3, 3], depth=0.5)
    v_prev = rng.uniform(-0.5, 0.5, size=N) * ROBOT.v_max
    return make_context(
        ROBOT, q, dt=dt, tau=tau, v_prev=v_prev, camera=CAMERA, pixels=task.pixels, depths=task.depths, Z=task.Z
    )


# ----------------------------------------------------------------------------- formulas


def test_velocity_limit_is_the_velocity_box() -> None:
    ctx = pa10_context(0)
    c = VelocityLimit().compute(ctx)
    np.testing.assert_allclose(c.ub, ROBOT.v_max * (ctx.dt - ctx.tau), rtol=1e-15)
    np.testing.assert_allclose(c.lb, -c.ub)
    half = VelocityLimit(scale=0.5).compute(ctx)
    np.testing.assert_allclose(half.ub, 0.5 * c.ub)
    for bad in (0.0, 1.5, -1.0):
        with pytest.raises(RangeError, match="scale"):
            VelocityLimit(scale=bad)


def test_limits_reused_across_periods_and_robots_give_what_fresh_ones_give() -> None:
    """The velocity and acceleration limits keep their boxes for the last timing and robot: a limit
    reused with another ΔT, τ or robot gives what a fresh one gives, and its kept arrays cannot be
    changed by a caller."""
    velocity, acceleration = VelocityLimit(scale=0.8), AccelerationLimit(scale=0.9)
    for seed, (dt, tau) in enumerate(((0.01, 0.002), (0.05, 0.0), (0.01, 0.002), (0.005, 0.004), (0.01, 0.0))):
        ctx = pa10_context(seed, dt=dt, tau=tau)
        for limit, fresh in ((velocity, VelocityLimit(scale=0.8)), (acceleration, AccelerationLimit(scale=0.9))):
            got, want = limit.compute(ctx), fresh.compute(ctx)
            assert got.lb is not None and got.ub is not None and want.lb is not None and want.ub is not None
            np.testing.assert_array_equal(got.lb, want.lb)
            np.testing.assert_array_equal(got.ub, want.ub)
    box = velocity.compute(pa10_context(0))
    assert box.ub is not None
    with pytest.raises(ValueError):
        box.ub[0] = 1.0
    other = panda()  # another arm of 7 joints, with its own limits
    ctx = make_context(other, other.home, dt=0.01, v_prev=np.zeros(other.n))
    for limit, fresh in ((velocity, VelocityLimit(scale=0.8)), (acceleration, AccelerationLimit(scale=0.9))):
        np.testing.assert_array_equal(limit.compute(ctx).ub, fresh.compute(ctx).ub)  # type: ignore[arg-type]


def test_position_limit_is_the_position_box_and_never_pushes_further_out() -> None:
    q = np.array(ROBOT.home)
    q[1] = ROBOT.q_max[1] + 0.1  # outside: may come back or stay, never go further
    q[3] = ROBOT.q_min[3] - 0.2
    ctx = make_context(ROBOT, q, dt=0.01)
    c = PositionLimit().compute(ctx)
    expected_lb = np.minimum(ROBOT.q_min - q, 0.0)
    expected_ub = np.maximum(ROBOT.q_max - q, 0.0)
    np.testing.assert_array_equal(c.lb, expected_lb)
    np.testing.assert_array_equal(c.ub, expected_ub)
    assert c.ub[1] == 0.0 and c.lb[1] < 0.0
    assert c.lb[3] == 0.0 and c.ub[3] > 0.0


def test_acceleration_limit_is_a_box_around_the_previous_velocity() -> None:
    ctx = pa10_context(1)
    span = ctx.dt - ctx.tau
    c = AccelerationLimit().compute(ctx)
    np.testing.assert_allclose(c.lb, (ctx.v_prev - ROBOT.a_max * ctx.dt) * span, rtol=1e-12)
    np.testing.assert_allclose(c.ub, (ctx.v_prev + ROBOT.a_max * ctx.dt) * span, rtol=1e-12)


def test_limits_that_need_acceleration_limits_refuse_a_robot_without_them() -> None:
    model = ROBOT.model
    free = Robot(model, camera_frame="camera", home=ROBOT.home)  # limits from the URDF: no accelerations
    assert not np.isfinite(free.a_max).any()
    with pytest.raises(RangeError, match="acceleration"):
        AccelerationLimit().check(free, CAMERA)
    with pytest.raises(RangeError, match="acceleration"):
        PositionLimit(braking=True).check(free, CAMERA)
    PositionLimit().check(free, CAMERA)  # the plain box needs none


# ----------------------------------------------------------------------------- braking (viability)


def stopping_distance(v: float, accel: float, dt: float, span: float) -> float:
    """Distance travelled from velocity v > 0 this period (span) and then braking at accel each later period (dt)."""
    distance = v * span
    A = accel * dt
    while v > 0.0:
        v = max(v - A, 0.0)
        distance += v * dt
    return distance


@settings(max_examples=300, deadline=None)
@given(
    distance=st.floats(1e-4, 3.0),
    accel=st.floats(0.5, 20.0),
    dt=st.floats(0.001, 0.2),
    ratio=st.floats(0.0, 0.9),
)
def test_braking_velocity_is_the_largest_velocity_that_can_still_stop(
    distance: float, accel: float, dt: float, ratio: float
) -> None:
    span = dt * (1.0 - ratio)
    v = braking_velocity(distance, accel, dt, span)
    assert v > 0.0
    # From v the joint stops within the distance (to rounding); 0.1 % faster, it cannot.
    assert stopping_distance(v, accel, dt, span) <= distance * (1.0 + 1e-9) + 1e-15
    assert stopping_distance(v * 1.001, accel, dt, span) > distance


def test_braking_velocity_tends_to_the_continuous_bound() -> None:
    # Small periods: v² = 2 a d (the continuous-time viability bound).
    for d, a in ((0.1, 3.0), (1.0, 10.0)):
        v = braking_velocity(d, a, 1e-4, 1e-4)
        assert v == pytest.approx(math.sqrt(2 * a * d), rel=1e-2)
    assert braking_velocity(0.0, 3.0, 0.01, 0.01) == 0.0
    assert braking_velocity(-0.1, 3.0, 0.01, 0.01) == 0.0


def test_braking_position_limit_is_inside_the_position_box() -> None:
    for seed in range(20):
        ctx = pa10_context(seed, spread=0.8)
        plain = PositionLimit().compute(ctx)
        braking = PositionLimit(braking=True).compute(ctx)
        assert (braking.lb >= plain.lb - 1e-15).all() and (braking.ub <= plain.ub + 1e-15).all()
        assert (braking.lb <= 0.0).all() and (braking.ub >= 0.0).all()


def test_a_joint_driven_into_its_limit_stops_inside_it_with_braking_and_not_without() -> None:
    """One joint commanded toward its upper limit at full speed, accelerations bounded: the braking
    box stops it inside its limit; the plain position box lets it arrive too fast to stop."""
    dt, vmax = 0.01, ROBOT.v_max[0]
    limit = ROBOT.q_max[0]
    for braking, must_stay in ((True, True), (False, False)):
        q, v = limit - 0.3, 0.0
        position = PositionLimit(braking=braking)
        worst = -np.inf
        for _ in range(400):
            qv = np.array(ROBOT.home)
            qv[0] = q
            vp = np.zeros(N)
            vp[0] = v
            ctx = make_context(ROBOT, qv, dt=dt, v_prev=vp)
            box = position.compute(ctx)
            acc = AccelerationLimit().compute(ctx)
            lo, hi = max(box.lb[0], acc.lb[0], -vmax * dt), min(box.ub[0], acc.ub[0], vmax * dt)
            # Accelerations win a conflict (as bounds_from_limits does): physics first.
            if lo > hi:
                lo, hi = (acc.ub[0], acc.ub[0]) if acc.ub[0] < lo else (acc.lb[0], acc.lb[0])
            step = hi  # always push toward the limit as hard as allowed
            q, v = q + step, step / dt
            worst = max(worst, q)
        assert (worst <= limit + 1e-12) == must_stay, (braking, worst - limit)


# ----------------------------------------------------------------------------- dampers


def test_joint_damper_formula_and_arguments() -> None:
    damper = JointDamper(influence=0.3, safety=0.05, gain=1.0)
    q = np.array(ROBOT.home)
    q[0] = ROBOT.q_min[0] + 0.2  # inside the influence distance of the lower limit
    q[1] = ROBOT.q_max[1] - 0.1  # inside the influence distance of the upper limit
    ctx = make_context(ROBOT, q, dt=0.01, tau=0.0)
    c = damper.compute(ctx)
    rate = min(1.0 / (0.3 - 0.05), 1.0 / 0.01)
    assert c.lb[0] == pytest.approx(-rate * (0.2 - 0.05) * 0.01)
    assert c.ub[1] == pytest.approx(rate * (0.1 - 0.05) * 0.01)
    assert c.ub[0] == math.inf and c.lb[1] == -math.inf  # far sides are free
    assert c.lb[2] == -math.inf and c.ub[2] == math.inf
    with pytest.raises(RangeError, match="influence"):
        JointDamper(influence=0.05, safety=0.05)
    with pytest.raises(RangeError, match="safety"):
        JointDamper(influence=0.3, safety=-0.1)
    with pytest.raises(RangeError, match="gain"):
        JointDamper(gain=0.0)
    with pytest.raises(NonFiniteError, match="influence"):
        JointDamper(influence=float("nan"))
    with pytest.raises(ShapeError, match="influence"):
        JointDamper(influence=[0.3, 0.3]).check(ROBOT, CAMERA)


@pytest.mark.parametrize("gain", [0.5, 5.0, 100.0])
def test_joint_damper_approaches_its_safety_distance_monotonically(gain: float) -> None:
    """Pushed toward a limit as hard as the damper allows, the distance falls monotonically to ρ_s."""
    damper = JointDamper(influence=0.3, safety=0.05, gain=gain)
    q = np.array(ROBOT.home)
    q[0] = ROBOT.q_min[0] + 0.29
    distances = []
    for _ in range(500):
        c = damper.compute(make_context(ROBOT, q, dt=0.01))
        q = q.copy()
        q[0] += c.lb[0]
        distances.append(q[0] - ROBOT.q_min[0])
    d = np.array(distances)
    assert (np.diff(d) <= 1e-15).all()
    assert d.min() >= 0.05 - 1e-12


# ----------------------------------------------------------------------------- field of view


def test_field_of_view_rows_keep_the_predicted_pixels_inside_the_image() -> None:
    ctx = pa10_context(3)
    fov = FieldOfView(margin=10.0)
    fov.check(ROBOT, CAMERA)
    rows = fov.compute(ctx).rows
    assert rows is not None and rows.soft and rows.G.shape == (12, N)
    rng = np.random.default_rng(0)
    assert ctx.Z is not None and ctx.pixels is not None
    for _ in range(200):
        dq = rng.normal(scale=0.02, size=N)
        predicted = ctx.pixels + (ctx.Z @ dq).reshape(-1, 2)
        inside = bool(CAMERA.in_image(predicted, margin=10.0).all())
        assert inside == bool((rows.G @ dq <= rows.h + 1e-9).all())
    # Without a measurement (a braking step) there are no rows.
    braking = StepContext(ctx.q, ctx.v_prev, ctx.dt, ctx.tau, None, None, None, ROBOT, CAMERA, None)
    assert fov.compute(braking).rows is None


def test_field_of_view_braking_rows_scale_the_prediction_by_the_stopping_time() -> None:
    """With braking, ``G = (1 + T_max / (2 (dt − tau))) [Z; −Z]``, ``T_max = max_i (|v_prev,i| +
    a_max,i dt) / a_max,i``, and ``h = [hi − s; s − lo]`` from `FieldOfView.image_box`."""
    fov = FieldOfView(margin=12.0, braking=True)
    fov.check(ROBOT, CAMERA)
    hi, lo = fov.image_box(CAMERA, 3)
    np.testing.assert_array_equal(hi, np.tile([CAMERA.width - 12.5, CAMERA.height - 12.5], 3))
    np.testing.assert_array_equal(lo, np.full(6, 11.5))
    for seed in range(5):
        ctx = pa10_context(seed)
        assert ctx.Z is not None and ctx.pixels is not None
        rows = fov.compute(ctx).rows
        assert rows is not None
        stop = float(np.max((np.abs(ctx.v_prev) + ROBOT.a_max * ctx.dt) / ROBOT.a_max))
        factor = 1.0 + stop / (2.0 * (ctx.dt - ctx.tau))
        np.testing.assert_allclose(rows.G, np.vstack((factor * ctx.Z, -factor * ctx.Z)), rtol=1e-14)
        s = ctx.pixels.ravel()
        np.testing.assert_allclose(rows.h, np.concatenate((hi - s, s - lo)), rtol=1e-14)


def test_limits_shared_by_two_robots_use_each_robots_own_limits() -> None:
    """A limit object in a tuple shared by two servos (same joint count, other limits) must not keep
    the first robot's numbers: the braking field of view's a_max, the velocity box, the acceleration
    change. A built-in limit's settings are fixed once built (a servo checks them together, as
    `check_braking` does): assigning one raises, and a new limit is how to change it."""
    other = panda()  # 7 joints too, with other velocity and acceleration limits
    shared = (FieldOfView(margin=10.0, braking=True), VelocityLimit(), AccelerationLimit())
    for limit in shared:
        limit.check(ROBOT, CAMERA)
    for robot in (ROBOT, other, ROBOT):
        ctx = pa10_context(1)
        ctx = make_context(
            robot,
            ctx.q if robot is ROBOT else robot.home,
            dt=ctx.dt,
            tau=ctx.tau,
            v_prev=ctx.v_prev,
            camera=CAMERA,
            pixels=ctx.pixels,
            depths=ctx.depths,
            Z=ctx.Z,
        )
        fresh = (FieldOfView(margin=10.0, braking=True), VelocityLimit(), AccelerationLimit())
        for used, new in zip(shared, fresh, strict=True):
            got, want = used.compute(ctx), new.compute(ctx)
            if got.rows is not None:
                assert want.rows is not None
                np.testing.assert_array_equal(got.rows.G, want.rows.G)
                np.testing.assert_array_equal(got.rows.h, want.rows.h)
            else:
                np.testing.assert_array_equal(got.ub, want.ub)  # type: ignore[arg-type]
    velocity = shared[1]
    assert isinstance(velocity, VelocityLimit)
    with pytest.raises(AttributeError, match="scale: fixed"):
        velocity.scale = 0.5
    assert velocity.scale == 1.0
    velocity.extra = "a new attribute"  # only the settings are fixed  # type: ignore[attr-defined]


def test_field_of_view_arguments() -> None:
    with pytest.raises(RangeError, match="margin"):
        FieldOfView(margin=-1.0)
    with pytest.raises(RangeError, match="margin"):
        FieldOfView(margin=384.0).check(ROBOT, CAMERA)  # half of the 768 px height
    with pytest.raises(RangeError, match="image size"):
        FieldOfView().check(ROBOT, Camera.normalized())
    with pytest.raises(RangeError, match="weight"):
        FieldOfView(weight=0.0)


# ----------------------------------------------------------------------------- priorities


class Box(Limit):
    """A fixed box, for the priority tests."""

    trusted = False

    def __init__(self, name: str, priority: int, lb: float, ub: float) -> None:
        self.name, self.priority, self.lo, self.hi = name, priority, lb, ub

    def compute(self, context: StepContext) -> Constraint:
        return Constraint(np.full(N, self.lo), np.full(N, self.hi))


def test_boxes_intersect_and_a_lower_priority_box_is_relaxed_toward_the_higher() -> None:
    ctx = make_context(ROBOT, ROBOT.home, dt=0.01)
    high, low_above, low_below = Box("high", 30, -1.0, 1.0), Box("above", 10, 2.0, 3.0), Box("below", 10, -3.0, -2.0)
    bounds, _, relaxed = bounds_from_limits((high, Box("inside", 10, -0.5, 2.0)), ctx)
    np.testing.assert_array_equal(bounds.lb, -0.5)
    np.testing.assert_array_equal(bounds.ub, 1.0)
    assert relaxed == []
    bounds, _, relaxed = bounds_from_limits((high, low_above), ctx)
    np.testing.assert_array_equal(bounds.lb, 1.0)  # the point of [-1, 1] nearest [2, 3]
    np.testing.assert_array_equal(bounds.ub, 1.0)
    assert relaxed and "above" in relaxed[0]
    bounds, _, relaxed = bounds_from_limits((high, low_below), ctx)
    np.testing.assert_array_equal(bounds.lb, -1.0)
    np.testing.assert_array_equal(bounds.ub, -1.0)


def test_a_user_limit_with_a_bad_box_is_named() -> None:
    class Bad(Limit):
        name = "mine"

        def compute(self, context: StepContext) -> Constraint:
            return Constraint(np.full(N, np.nan), np.zeros(N))

    with pytest.raises(NonFiniteError, match="mine"):  # a value: NaN, not a shape
        bounds_from_limits((Bad(),), make_context(ROBOT, ROBOT.home, dt=0.01))

    class Crossed(Limit):
        name = "crossed"

        def compute(self, context: StepContext) -> Constraint:
            return Constraint(np.ones(N), np.zeros(N))

    with pytest.raises(BoundsError, match="crossed"):  # lb > ub
        bounds_from_limits((Crossed(),), make_context(ROBOT, ROBOT.home, dt=0.01))

    class Misshapen(Limit):
        name = "misshapen"

        def compute(self, context: StepContext) -> Constraint:
            return Constraint(np.zeros(N + 1), np.ones(N + 1))

    with pytest.raises(ShapeError, match="misshapen"):
        bounds_from_limits((Misshapen(),), make_context(ROBOT, ROBOT.home, dt=0.01))


def test_make_context_checks_its_arguments() -> None:
    with pytest.raises(TimingError):
        make_context(ROBOT, ROBOT.home, dt=0.01, tau=0.02)
    with pytest.raises(ShapeError, match="v_prev"):
        make_context(ROBOT, ROBOT.home, dt=0.01, v_prev=np.zeros(3))
    with pytest.raises(ShapeError, match="Z"):
        make_context(ROBOT, ROBOT.home, dt=0.01, pixels=np.zeros((3, 2)), Z=np.zeros((4, N)))


# ----------------------------------------------------------------------------- solved against independent solvers

#: The QP's ridge in these tests: large enough for quadprog's Cholesky of H (ρ = 1e-7 × the mean
#: diagonal of ZᵀZ), which changes nothing in what is compared.
REG = 1e-7

BOX_LIMITS = {
    "velocity": VelocityLimit(),
    "position": PositionLimit(),
    "braking": PositionLimit(braking=True),
    "acceleration": AccelerationLimit(),
    "damper": JointDamper(),
}


def combinations() -> list[tuple[str, ...]]:
    names = list(BOX_LIMITS)
    return [c for k in range(1, len(names) + 1) for c in itertools.combinations(names, k)]


@pytest.mark.parametrize("names", combinations(), ids="+".join)
def test_every_box_limit_alone_and_combined_gives_the_exact_optimum(names: tuple[str, ...]) -> None:
    limits = sorted((BOX_LIMITS[n] for n in names), key=lambda lim: -lim.priority)
    solver = QP("daqp", regularization=REG)
    for seed in range(12):
        ctx = pa10_context(seed, spread=0.9)
        bounds, rows, _ = bounds_from_limits(limits, ctx)
        assert not rows
        assert ctx.Z is not None and ctx.target is None
        dU = np.random.default_rng(seed).uniform(-60.0, 60.0, size=ctx.Z.shape[0])
        step = solver.solve(ctx.Z, dU, bounds)
        assert bounds.contains(step.dq, tol=0.0)
        rho = regularization_weight(ctx.Z, REG)
        lb, ub = bounds.lb, bounds.ub
        fixed = lb >= ub  # a relaxed joint is pinned: BVLS needs lb < ub
        A = np.vstack((ctx.Z, np.sqrt(rho) * np.eye(N)))
        b = np.concatenate((dU, np.zeros(N)))
        reference = lb.copy()
        if (~fixed).any():
            reference[~fixed] = bvls(A[:, ~fixed], b - A[:, fixed] @ lb[fixed], lb[~fixed], ub[~fixed])
        np.testing.assert_allclose(step.dq, reference, atol=1e-6)


@pytest.mark.parametrize("backend", ["daqp", "proxqp", "osqp"])
@pytest.mark.parametrize("soft", [True, False], ids=["soft", "hard"])
def test_field_of_view_rows_give_the_exact_optimum(backend: str, soft: bool) -> None:
    """Rows that bind: targets near the border, a box loose enough that only the rows stop the step."""
    solver = QP(backend, regularization=REG)
    fov = FieldOfView(margin=10.0, soft=soft, weight=10.0)
    binding = 0
    for seed in range(10):
        ctx = pa10_context(seed, dt=0.05, tau=0.0, spread=0.05)
        assert ctx.Z is not None and ctx.pixels is not None
        bounds, rows, _ = bounds_from_limits((PositionLimit(), VelocityLimit(), fov), ctx)
        # Ask for a large image motion toward a corner: the rows bind.
        dU = np.tile([700.0, 500.0], 3)
        step = solver.solve(ctx.Z, dU, bounds, constraints=rows)
        rho = regularization_weight(ctx.Z, REG)
        c = rows[0]
        if soft:
            dq_ref, slack_ref = quadprog_step(ctx.Z, dU, rho, bounds.lb, bounds.ub, soft=[(c.G, c.h, c.weight)])
            assert step.slack == pytest.approx(float(slack_ref[0]), abs=1e-6)
        else:
            dq_ref, _ = quadprog_step(ctx.Z, dU, rho, bounds.lb, bounds.ub, G=c.G, h=c.h)
            assert (c.G @ step.dq <= c.h + 1e-7).all()
        np.testing.assert_allclose(step.dq, dq_ref, atol=1e-6)
        assert bounds.contains(step.dq, tol=0.0)
        binding += step.active_rows > 0
    assert binding >= 5


def test_a_joint_faster_than_its_velocity_limit_toward_a_limit_brakes_as_hard_as_it_may() -> None:
    """A measured previous velocity beyond the velocity limit (here 1.5 v_max, toward q_max, from
    farther than the joint could need at v_max): braking must still be computed for it, and the
    acceleration box then wins, so the step slows the joint by the full a_max dt."""
    dt, tau = 0.01, 0.002
    span = dt - tau
    j = 0
    a, vmax = float(ROBOT.a_max[j]), float(ROBOT.v_max[j])
    cap = vmax + a * dt
    within_vmax = cap * span + cap * cap / (2.0 * a)  # the farthest a joint at v_max could need
    q = np.array(ROBOT.home)
    q[j] = ROBOT.q_max[j] - 1.1 * within_vmax
    v_prev = np.zeros(N)
    v_prev[j] = 1.5 * vmax
    ctx = make_context(ROBOT, q, dt=dt, tau=tau, v_prev=v_prev)
    limits = (AccelerationLimit(), PositionLimit(braking=True), VelocityLimit())
    bounds, _, relaxed = bounds_from_limits(limits, ctx)
    stopping = braking_velocity(1.1 * within_vmax, a, dt, span)
    assert stopping < v_prev[j] - a * dt  # it cannot stop in time: the hardest braking is all it has
    assert bounds.ub[j] == pytest.approx((v_prev[j] - a * dt) * span, rel=1e-12)
    assert any("position" in r for r in relaxed)


def test_a_braking_limit_reused_across_period_lengths_gives_what_a_fresh_one_gives() -> None:
    """The braking bound's one-pass skip depends on the period: a limit that served short periods
    must not skip a joint that, over a long period, needs its braking bound."""
    reused = PositionLimit(braking=True)
    for seed in range(40):
        for dt in (0.005, 0.05, 0.2):
            q = np.array(ROBOT.home)
            rng = np.random.default_rng(seed)
            j = int(rng.integers(N))
            toward = 1.0 if seed % 2 else -1.0  # toward q_max, or toward q_min
            distance = rng.uniform(0.05, 1.0)
            q[j] = ROBOT.q_max[j] - distance if toward > 0 else ROBOT.q_min[j] + distance
            v_prev = np.zeros(N)
            v_prev[j] = toward * ROBOT.v_max[j] * rng.uniform(0.5, 1.0)
            ctx = make_context(ROBOT, q, dt=dt, tau=0.1 * dt, v_prev=v_prev)
            fresh = PositionLimit(braking=True).compute(ctx)
            again = reused.compute(ctx)
            assert again.ub is not None and fresh.ub is not None
            assert again.lb is not None and fresh.lb is not None
            np.testing.assert_array_equal(again.ub, fresh.ub)
            np.testing.assert_array_equal(again.lb, fresh.lb)
            # The side approached: the braking velocity's step wherever the joint could get near
            # enough to need it (a stopping distance from the fastest it can go), else the distance.
            a, vmax, span = float(ROBOT.a_max[j]), float(ROBOT.v_max[j]), 0.9 * dt
            cap = max(vmax, abs(v_prev[j]) + a * dt)
            needs = distance < cap * span + cap * cap / (2.0 * a)
            bound = braking_velocity(distance, a, dt, span) * span
            side = fresh.ub[j] if toward > 0 else -fresh.lb[j]
            assert side == pytest.approx(min(distance, bound) if needs else distance, rel=1e-12)


def test_the_braking_box_uses_the_braking_velocity_on_both_sides() -> None:
    """Together with the velocity and acceleration boxes (where the joint can reach), the braking box is
    the braking velocity on both sides of every joint: the bound is skipped only where it cannot bind.
    The same limit objects serve periods of different lengths and previous velocities beyond the
    velocity limits (a user's measured ``v_prev``), which its one-pass skip must not take for safe."""
    limits = (AccelerationLimit(), PositionLimit(braking=True), VelocityLimit())
    plain_limits = (AccelerationLimit(), PositionLimit(), VelocityLimit())
    rng = np.random.default_rng(7)
    for seed in range(60):
        dt = (0.01, 0.005, 0.05)[seed % 3]
        ctx = pa10_context(seed, spread=1.2, dt=dt, tau=0.2 * dt)
        if seed >= 30:
            v_prev = rng.uniform(-3.0, 3.0, size=N) * ROBOT.v_max
            ctx = make_context(
                ROBOT,
                ctx.q,
                dt=dt,
                tau=ctx.tau,
                v_prev=v_prev,
                camera=CAMERA,
                pixels=ctx.pixels,
                depths=ctx.depths,
                Z=ctx.Z,
            )
        bounds = bounds_from_limits(limits, ctx)[0]
        plain = bounds_from_limits(plain_limits, ctx)[0]
        position = PositionLimit().compute(ctx)
        span = ctx.dt - ctx.tau
        for i in range(N):
            up = braking_velocity(position.ub[i], ROBOT.a_max[i], ctx.dt, span) * span
            down = braking_velocity(-position.lb[i], ROBOT.a_max[i], ctx.dt, span) * span
            expected_ub = min(plain.ub[i], up) if min(plain.ub[i], up) >= plain.lb[i] else None
            expected_lb = max(plain.lb[i], -down) if max(plain.lb[i], -down) <= plain.ub[i] else None
            if expected_ub is not None and expected_lb is not None:
                assert bounds.ub[i] == pytest.approx(expected_ub, rel=1e-12, abs=1e-16)
                assert bounds.lb[i] == pytest.approx(expected_lb, rel=1e-12, abs=1e-16)


@given(
    st.integers(16, 4000),
    st.integers(16, 4000),
    st.floats(0.0, 1.0),
    st.integers(1, 12),
)
def test_field_of_view_image_box_is_inside_the_image(width: int, height: int, share: float, points: int) -> None:
    """For any image, margin and number of points: ``(2N,)`` read-only bounds, lo <= hi, inside the image."""
    margin = share * (0.5 * min(width, height) - 1e-6)
    camera = Camera(fx=500.0, fy=500.0, cx=width / 2, cy=height / 2, width=width, height=height)
    fov = FieldOfView(margin=margin)
    fov.check(ROBOT, camera)
    hi, lo = fov.image_box(camera, points)
    assert hi.shape == lo.shape == (2 * points,)
    assert np.isfinite(hi).all() and np.isfinite(lo).all()
    assert (lo <= hi).all() and (lo >= -0.5).all()
    np.testing.assert_array_equal(hi[0::2], width - 0.5 - margin)
    np.testing.assert_array_equal(hi[1::2], height - 0.5 - margin)
    assert not hi.flags.writeable and not lo.flags.writeable


@pytest.mark.parametrize("bad", [0, -2, 1.5, True, None])
def test_field_of_view_image_box_refuses_a_bad_number_of_points(bad: object) -> None:
    with pytest.raises(RangeError, match="n_points"):
        FieldOfView().image_box(CAMERA, bad)  # type: ignore[arg-type]
    with pytest.raises(RangeError, match="camera"):
        FieldOfView().image_box(object(), 3)


@pytest.mark.parametrize(
    ("bad", "error"),
    [(0.0, RangeError), (-0.5, RangeError), (1.5, RangeError), (math.nan, NonFiniteError), (math.inf, NonFiniteError)],
)
def test_a_braking_deceleration_is_a_fraction_of_the_acceleration_limits(bad: float, error: type) -> None:
    with pytest.raises(error, match="deceleration"):
        PositionLimit(braking=True, deceleration=bad)
    with pytest.raises(error, match="deceleration"):
        FieldOfView(braking=True, deceleration=bad)


@given(
    r=st.floats(0.05, 1.0),
    distance=st.floats(1e-4, 0.5),
    v_frac=st.floats(0.0, 1.0),
    dt=st.sampled_from([0.005, 0.01, 0.05]),
)
@settings(max_examples=80, deadline=None)
def test_braking_at_a_fraction_of_a_max_is_the_viability_bound_of_that_deceleration(
    r: float, distance: float, v_frac: float, dt: float
) -> None:
    """PositionLimit(braking=True, deceleration=r) bounds each joint as braking_velocity at r a_max."""
    j = 1
    q = np.array(ROBOT.home)
    q[j] = ROBOT.q_max[j] - distance
    v_prev = np.zeros(N)
    v_prev[j] = v_frac * ROBOT.v_max[j]
    ctx = make_context(ROBOT, q, dt=dt, v_prev=v_prev)
    box = PositionLimit(braking=True, deceleration=r).compute(ctx)
    assert box.ub is not None
    a = float(ROBOT.a_max[j])
    expected = min(distance, braking_velocity(distance, r * a, dt, dt) * dt)
    # Where no feasible step can reach the bound (faster than v_max and than v_prev + a_max dt), the
    # limit may leave it out: compare within the fastest step the arm can take.
    fastest = max(float(ROBOT.v_max[j]), v_prev[j] + a * dt) * dt
    assert min(box.ub[j], fastest) == pytest.approx(min(expected, fastest), rel=1e-12, abs=1e-15)
    full = PositionLimit(braking=True).compute(ctx)
    assert full.ub is not None and min(box.ub[j], fastest) <= min(full.ub[j], fastest) + 1e-15  # more room


def test_the_field_of_view_leaves_room_for_a_gentler_stop() -> None:
    rng = np.random.default_rng(2)
    q = np.clip(ROBOT.home + rng.normal(0.0, 0.1, N), ROBOT.q_min, ROBOT.q_max)
    T = ROBOT.camera_pose(q)
    points = np.array([[0.0, 0.0, 0.5], [0.05, 0.0, 0.5]]) @ T[:3, :3].T + T[:3, 3]
    task = image_task(ROBOT, CAMERA, q, points, depth=0.5)
    v_prev = rng.uniform(-0.3, 0.3, N) * ROBOT.v_max
    ctx = make_context(
        ROBOT, q, dt=0.01, v_prev=v_prev, camera=CAMERA, pixels=task.pixels, depths=task.depths, Z=task.Z
    )
    gentle = FieldOfView(braking=True, deceleration=0.5).compute(ctx).rows
    full = FieldOfView(braking=True).compute(ctx).rows
    assert gentle is not None and full is not None
    t_full = float(np.max((np.abs(ctx.v_prev) + ROBOT.a_max * ctx.dt) / ROBOT.a_max))
    ratio = (1.0 + 2.0 * t_full / (2.0 * ctx.dt)) / (1.0 + t_full / (2.0 * ctx.dt))  # T_max doubles
    np.testing.assert_allclose(gentle.G, full.G * ratio, rtol=1e-12)
    np.testing.assert_array_equal(gentle.h, full.h)


def test_a_servo_refuses_braking_harder_than_its_acceleration_limit_allows() -> None:
    from qpservo import ImageServo
    from qpservo.limits import check_braking

    for braking in (PositionLimit(braking=True), FieldOfView(braking=True, deceleration=0.6)):
        limits = (VelocityLimit(), braking, AccelerationLimit(scale=0.5))
        with pytest.raises(RangeError, match=r"deceleration.*AccelerationLimit\(scale=0.5\)"):
            check_braking(limits)
        with pytest.raises(RangeError, match="deceleration"):
            ImageServo(ROBOT, CAMERA, QP("daqp"), target=np.array([[512.0, 384.0]]), limits=limits)
    check_braking((PositionLimit(braking=True, deceleration=0.5), AccelerationLimit(scale=0.5)))  # equal: fine
    check_braking((PositionLimit(braking=False), AccelerationLimit(scale=0.1)))  # no braking: nothing to match
    check_braking((PositionLimit(braking=True),))  # no acceleration limit: a_max is the bound
    assert "deceleration=0.5" in repr(PositionLimit(braking=True, deceleration=0.5))
    assert "deceleration" not in repr(PositionLimit(braking=True))


def test_a_braking_limits_deceleration_is_fixed_once_built() -> None:
    """The braking limits keep constants per timing, robot and deceleration, and a servo checks the
    deceleration against its acceleration limit when it is built (`check_braking`): assigning a new
    deceleration later would bypass that check, so it raises; a new limit (given to the servo's
    ``limits``, which checks it) is the way."""
    from qpservo import QP, ImageServo

    for limit in (PositionLimit(braking=True), FieldOfView(braking=True)):
        with pytest.raises(AttributeError, match="deceleration: fixed"):
            limit.deceleration = 0.2
        assert limit.deceleration == 1.0
    servo = ImageServo(
        ROBOT, CAMERA, QP("daqp"), target=[[512.0, 384.0]], limits=(VelocityLimit(), AccelerationLimit(scale=0.5))
    )
    with pytest.raises(RangeError, match="deceleration"):
        servo.limits = (VelocityLimit(), AccelerationLimit(scale=0.5), PositionLimit(braking=True))
    servo.limits = (VelocityLimit(), AccelerationLimit(scale=0.5), PositionLimit(braking=True, deceleration=0.5))


def _stopping_distance_closed(v: float, accel: float, dt: float, span: float) -> float:
    """`stopping_distance` in closed form, ``v span + dt Σ_j max(v − jA, 0)``, in 60-digit decimals
    (no loop over the periods, and no overflow however many there are)."""
    from decimal import Decimal, localcontext

    with localcontext() as c:
        c.prec = 60
        V, S, T = Decimal(v), Decimal(span), Decimal(dt)
        A = Decimal(accel) * T
        k = int(V / A)  # the periods with a positive velocity left
        return float(V * S + T * (k * V - A * k * (k + 1) / 2))


@settings(max_examples=300, deadline=None)
@given(
    exp_d=st.floats(-300.0, 300.0),
    exp_a=st.floats(-200.0, 200.0),
    dt=st.floats(1e-9, 1e6),
    ratio=st.floats(0.0, 0.999),
)
@example(exp_d=141.0, exp_a=143.0, dt=600696.0, ratio=0.0)  # the integral bound's cancellation (2e-6 over)
def test_braking_velocity_is_safe_at_the_ends_of_float_range(
    exp_d: float, exp_a: float, dt: float, ratio: float
) -> None:
    """Far from the limit, with a deceleration that underflows or a stop over more periods than a loop
    could count: a finite bound at once (no endless correction loop), from which the joint still stops."""
    distance, accel, span = 10.0**exp_d, 10.0**exp_a, dt * (1.0 - ratio)
    v = braking_velocity(distance, accel, dt, span)
    assert math.isfinite(v) and v >= 0.0
    if v > 0.0 and math.isfinite(accel * dt * v):
        assert _stopping_distance_closed(v, accel, dt, span) <= distance * (1.0 + 1e-6)


def test_braking_with_a_joint_far_outside_its_limits_at_an_absurd_speed_ends() -> None:
    """A joint 1e100 rad outside its limits moving at 1e100 rad/s: the braking box comes at once and
    still lets the joint come back (the estimate of the braking periods was stepped by one, forever)."""
    from qpservo import QP, ImageServo

    servo = ImageServo(
        ROBOT, CAMERA, QP("daqp"), target=[[500.0, 380.0]], limits=(VelocityLimit(), PositionLimit(braking=True))
    )
    q = np.full(N, 1e100)
    out = servo.brake(q, dt=0.01, v_prev=np.full(N, 1e100))
    assert np.isfinite(out.bounds.lb).all() and np.isfinite(out.bounds.ub).all()
    assert (out.bounds.ub <= 0.0).all()  # never further out
    assert np.isfinite(out.step.dq).all()


def test_a_joint_damper_takes_distances_per_joint_not_matrices() -> None:
    for influence in (np.full((7, 7), 0.3), [[0.3]]):
        with pytest.raises(ShapeError, match="influence"):
            JointDamper(influence=influence)
    with pytest.raises(ShapeError, match="safety"):
        JointDamper(safety=np.full((7, 1), 0.01))


@pytest.mark.parametrize(
    ("make", "setting", "value"),
    [
        (VelocityLimit, "scale", 2.0),
        (AccelerationLimit, "scale", 2.0),
        (lambda: PositionLimit(braking=True), "braking", False),
        (lambda: PositionLimit(braking=True), "deceleration", 0.5),
        (JointDamper, "influence", 0.01),
        (JointDamper, "safety", 0.5),
        (JointDamper, "gain", 10.0),
        (FieldOfView, "margin", -5.0),
        (FieldOfView, "soft", False),
        (FieldOfView, "weight", 0.0),
        (FieldOfView, "braking", True),
        (FieldOfView, "deceleration", 2.0),
    ],
)
def test_a_built_in_limits_settings_are_fixed_once_built(make, setting: str, value: object) -> None:  # type: ignore[no-untyped-def]
    """Its constructor checks every setting (``scale`` in (0, 1], ``margin`` >= 0, ...) and a servo
    checks them together; assigning one afterwards would skip both (``scale = 2.0`` would allow
    twice the velocity limits), so it raises and the limit keeps its value."""
    limit = make()
    before = getattr(limit, setting)
    with pytest.raises(AttributeError, match=f"{setting}: fixed when the {type(limit).__name__} is built"):
        setattr(limit, setting, value)
    assert getattr(limit, setting) == before


@pytest.mark.parametrize(
    ("make", "name"),
    [
        (lambda v: PositionLimit(braking=v), "braking"),
        (lambda v: FieldOfView(soft=v), "soft"),
        (lambda v: FieldOfView(braking=v), "braking"),
    ],
)
@pytest.mark.parametrize("value", ["no", 0, None])
def test_a_limits_switches_are_bools(make, name: str, value: object) -> None:  # type: ignore[no-untyped-def]
    """``PositionLimit(braking="no")`` was truthy: braking on, where the caller asked for it off."""
    with pytest.raises(ShapeError, match=f"{name}: expected True or False"):
        make(value)
