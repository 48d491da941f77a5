"""Tests of qpservo.terms: the posture term's formula, its optimum against BVLS and quadprog, that it
acts where the camera (or the image) does not see, and that without a pull it changes nothing."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from reference import bvls, quadprog_step, stacked

from qpservo import pa10, pa10_camera
from qpservo.errors import JointLimitError, NonFiniteError, RangeError, ShapeError
from qpservo.limits import (
    AccelerationLimit,
    FieldOfView,
    JointDamper,
    PositionLimit,
    VelocityLimit,
    bounds_from_limits,
    make_context,
)
from qpservo.solvers import QP, regularization_weight
from qpservo.solvers.problem import QuadraticTerm, mean_diagonal
from qpservo.task import image_task
from qpservo.terms import Posture, null_space_basis

ROBOT = pa10()
CAMERA = pa10_camera()
N = ROBOT.n


def context(seed: int, points: int = 3, *, q: np.ndarray | None = None, dt: float = 0.05):  # type: ignore[no-untyped-def]
    """Points 0.5 m in front of the camera at ``q`` (default: near home, drawn from ``seed``)."""
    if q is None:
        rng = np.random.default_rng(seed)
        q = np.clip(ROBOT.home + rng.normal(scale=0.2, size=N), ROBOT.q_min, ROBOT.q_max)
    T = ROBOT.camera_pose(q)
    pts = np.array([[0.0, 0.0, 0.5], [0.1, 0.0, 0.5], [0.0, 0.1, 0.5]])[:points]
    task = image_task(ROBOT, CAMERA, q, pts @ T[:3, :3].T + T[:3, 3], depth=0.5)
    return make_context(ROBOT, q, dt=dt, camera=CAMERA, pixels=task.pixels, depths=task.depths, Z=task.Z)


def _projector(M: np.ndarray) -> np.ndarray:
    """An independent projector onto the null space of ``M`` (from the pseudo-inverse)."""
    return np.eye(M.shape[1]) - np.linalg.pinv(M) @ M


def test_posture_formula() -> None:
    ctx = context(0, points=1)
    assert ctx.Z is not None
    q_ref = np.clip(ROBOT.home + 0.1, ROBOT.q_min, ROBOT.q_max)
    w = 1e-3 * mean_diagonal(ctx.Z)
    g = 1.0 - np.exp(-2.0 * ctx.dt)  # rate 2 /s over dt = 50 ms
    J = ROBOT.camera_jacobian(ctx.q)
    for space, N in (("arm", _projector(J)), ("task", _projector(ctx.Z)), ("joint", np.eye(ROBOT.n))):
        posture = Posture(1e-3, q_ref=q_ref, rate=2.0, space=space)
        posture.check(ROBOT, CAMERA)
        term = posture.compute(ctx)
        np.testing.assert_allclose(term.P, np.full(N.shape[0], w))  # a ridge, as its diagonal
        np.testing.assert_allclose(term.r, -w * g * N @ (q_ref - ctx.q), atol=1e-12 * w)
        np.testing.assert_allclose(posture.reference_step(ctx), g * N @ (q_ref - ctx.q), atol=1e-15)
    # Default reference: the robot's home; default space: the arm's self-motion; default rate 1 /s.
    default = Posture(1e-3, rate=2.0)
    default.check(ROBOT, CAMERA)
    np.testing.assert_allclose(default.compute(ctx).r, -w * g * _projector(J) @ (ROBOT.home - ctx.q), atol=1e-12 * w)
    np.testing.assert_allclose(
        Posture().reference_step(ctx), (1.0 - np.exp(-ctx.dt)) * _projector(J) @ (ROBOT.home - ctx.q), atol=1e-15
    )
    # The fraction is of the control period ΔT, not of the time left for motion ΔT − τ.
    late = make_context(ROBOT, ctx.q, dt=0.05, tau=0.03, camera=CAMERA, pixels=ctx.pixels, depths=ctx.depths, Z=ctx.Z)
    np.testing.assert_allclose(Posture(rate=2.0, space="joint").reference_step(late), g * (ROBOT.home - ctx.q))
    # A period without Z (braking): the weight alone, and the task space falls back to the whole pull.
    still = make_context(ROBOT, ctx.q, dt=0.05)
    term = Posture(1e-3, q_ref=q_ref, rate=2.0, space="task").compute(still)
    np.testing.assert_allclose(term.P, np.full(ROBOT.n, 1e-3))
    np.testing.assert_allclose(term.r, -1e-3 * g * (q_ref - ctx.q))


@pytest.mark.parametrize("points", [1, 2, 3])
def test_the_postures_reference_moves_neither_camera_nor_image(points: int) -> None:
    """In the arm's space the reference step is self-motion: the camera does not move (J r = 0), so
    no pixel moves either; in the task's space no pixel moves (Z r = 0), though with fewer than three
    points the camera may."""
    for seed in range(4):
        ctx = context(seed, points)
        assert ctx.Z is not None
        J = ROBOT.camera_jacobian(ctx.q)
        arm = Posture(1e-3, rate=5.0).reference_step(ctx)
        task = Posture(1e-3, rate=5.0, space="task").reference_step(ctx)
        whole = Posture(1e-3, rate=5.0, space="joint").reference_step(ctx)
        size = np.linalg.norm(whole)
        assert np.linalg.norm(arm) > 1e-3 * size  # a 7-joint arm has one self-motion
        assert np.abs(J @ arm).max() <= 1e-12 * np.abs(J).max() * size
        assert np.abs(ctx.Z @ arm).max() <= 1e-10 * np.abs(ctx.Z).max() * size
        assert np.abs(ctx.Z @ task).max() <= 1e-10 * np.abs(ctx.Z).max() * size
        # The arm's space lies inside the task's: projecting the task's reference keeps the arm's.
        B = null_space_basis(J)
        np.testing.assert_allclose(B @ (B.T @ task), arm, atol=1e-12 * size)
        if points < 3:
            assert np.abs(J @ task).max() > 1e-6 * np.abs(J).max() * size  # moves the camera


def test_posture_arguments() -> None:
    with pytest.raises(RangeError, match="weight"):
        Posture(0.0)
    for rate in (0.0, -1.0):
        with pytest.raises(RangeError, match=r"rate: expected a rate > 0 1/s"):
            Posture(1e-3, rate=rate)
    with pytest.raises(NonFiniteError, match="rate"):
        Posture(1e-3, rate=float("nan"))
    for space in ("camera", "", None, 1):
        with pytest.raises(RangeError, match=r"space: expected one of \('arm', 'task', 'joint'\)"):
            Posture(space=space)  # type: ignore[arg-type]
    with pytest.raises(JointLimitError, match="q_ref"):
        Posture(1e-3, q_ref=ROBOT.q_max + 1.0).check(ROBOT, CAMERA)


def test_a_posture_without_a_pull_leaves_the_image_step() -> None:
    """Review finding: the former ``P = w N`` (weight 1e-4) weighed the null-space motion against
    the task where the box binds, and moved the image step by up to 8e-4 px on these problems with
    no pull at all; along a run such differences grew (24 runs of the sweep changed by 0.1 px or
    more at gain 1e-5, up to 6 px). The ridge toward a reference step of 0, at the default weight,
    keeps the image step to 1e-6 px (what it may change is a direction the image does not see)."""
    binding = 0
    for seed in range(12):
        ctx = context(seed, points=1)
        assert ctx.Z is not None
        tight = make_context(ROBOT, ctx.q, dt=0.002, camera=CAMERA, pixels=ctx.pixels, depths=ctx.depths, Z=ctx.Z)
        bounds, _, _ = bounds_from_limits((PositionLimit(), VelocityLimit()), tight)
        dU = np.random.default_rng(seed).uniform(-60.0, 60.0, size=2)
        plain = QP("daqp").solve(ctx.Z, dU, bounds)
        term = Posture(rate=1e-12).compute(tight)
        still = QP("daqp").solve(ctx.Z, dU, bounds, terms=[term])
        assert bounds.contains(still.dq, tol=0.0)
        assert np.abs(ctx.Z @ (still.dq - plain.dq)).max() < 1e-6  # px
        binding += plain.active_bounds > 0
    assert binding >= 8


@pytest.mark.parametrize("backend", ["daqp", "proxqp", "osqp"])
@pytest.mark.parametrize("points", [1, 3])
def test_posture_optimum_matches_bvls(backend: str, points: int) -> None:
    solver = QP(backend, regularization=1e-9)
    posture = Posture(1e-3, rate=10.0)
    posture.check(ROBOT, CAMERA)
    for seed in range(8):
        ctx = context(seed, points)
        assert ctx.Z is not None
        bounds, _, _ = bounds_from_limits((PositionLimit(), VelocityLimit()), ctx)
        dU = np.random.default_rng(seed).uniform(-40.0, 40.0, size=ctx.Z.shape[0])
        term = posture.compute(ctx)
        step = solver.solve(ctx.Z, dU, bounds, terms=[term])
        rho = regularization_weight(ctx.Z, 1e-9)
        A, b = stacked(ctx.Z, dU, rho, [(term.P, term.r)])
        np.testing.assert_allclose(step.dq, bvls(A, b, bounds.lb, bounds.ub), atol=1e-6)


def _objective(
    Z: np.ndarray, dU: np.ndarray, rho: float, term: QuadraticTerm, weight: float, dq: np.ndarray, slack: float
) -> float:
    """The step QP's objective with one term and one soft row set: ½‖Z dq − dU‖² + ½ρ‖dq‖² +
    ½ dqᵀP dq + rᵀdq + ½ weight σ²."""
    P = term.P if term.P.ndim == 2 else np.diag(term.P)
    task = 0.5 * float(np.sum((Z @ dq - dU) ** 2)) + 0.5 * rho * float(dq @ dq)
    return task + 0.5 * float(dq @ P @ dq) + float(term.r @ dq) + 0.5 * weight * slack**2


@pytest.mark.parametrize("backend", ["daqp", "proxqp", "osqp"])
@pytest.mark.parametrize("soft", [True, False], ids=["soft", "hard"])
def test_posture_with_every_limit_and_field_of_view_rows_matches_quadprog(backend: str, soft: bool) -> None:
    """The posture term together with every built-in limit: the velocity, braking position,
    acceleration and damper boxes and the field of view's rows (which bind: the task asks for a
    large motion toward a corner), against quadprog on the same objective.

    The objective is compared (within 1e-9 relative, the QP's promise), not the step: with the
    posture's null-space pull and the rows, the optimum can be flat along a direction, where
    quadprog's own answer lies 2.7e-8 of the objective above the QP's and 3e-4 rad away from it
    (seed 0, hard rows)."""
    solver = QP(backend, regularization=1e-9)
    posture = Posture(0.1, rate=10.0, space="task")  # strong enough to move the answer
    posture.check(ROBOT, CAMERA)
    fov = FieldOfView(margin=10.0, soft=soft, weight=10.0)
    limits = (VelocityLimit(), PositionLimit(braking=True), AccelerationLimit(), JointDamper(), fov)
    limits = tuple(sorted(limits, key=lambda lim: -lim.priority))
    binding = 0
    for seed in range(10):
        rng = np.random.default_rng(seed)
        q = np.clip(ROBOT.home + rng.normal(scale=0.05, size=N), ROBOT.q_min, ROBOT.q_max)
        T = ROBOT.camera_pose(q)
        # Points near the image's lower-right corner (u ≈ 990, v ≈ 715 px of 1024 × 768), the camera
        # slow: the box holds the still step, and the rows decide how far toward the corner to go.
        corner = np.array([[0.29, 0.2, 0.5], [0.27, 0.2, 0.5], [0.29, 0.18, 0.5]])
        pts = corner + rng.normal(scale=0.003, size=3)
        task = image_task(ROBOT, CAMERA, q, pts @ T[:3, :3].T + T[:3, 3], depth=0.5)
        v_prev = rng.uniform(-0.05, 0.05, size=N) * ROBOT.v_max
        ctx = make_context(
            ROBOT, q, dt=0.05, v_prev=v_prev, camera=CAMERA, pixels=task.pixels, depths=task.depths, Z=task.Z
        )
        Z = ctx.Z
        assert Z is not None
        bounds, rows, _ = bounds_from_limits(limits, ctx)
        term = posture.compute(ctx)
        dU = np.tile([700.0, 500.0], 3)
        step = solver.solve(Z, dU, bounds, constraints=rows, terms=[term])
        assert step.status.value == "optimal"
        assert bounds.contains(step.dq, tol=0.0)
        rho = regularization_weight(Z, 1e-9)
        (c,) = rows

        if soft:
            dq_ref, slack_ref = quadprog_step(
                Z, dU, rho, bounds.lb, bounds.ub, soft=[(c.G, c.h, c.weight)], terms=[(term.P, term.r)]
            )
            reference = _objective(Z, dU, rho, term, c.weight, dq_ref, float(slack_ref[0]))
            assert (c.G @ step.dq <= c.h + step.slack + 1e-7).all()
            mine = _objective(Z, dU, rho, term, c.weight, step.dq, step.slack)
        else:
            dq_ref, _ = quadprog_step(Z, dU, rho, bounds.lb, bounds.ub, G=c.G, h=c.h, terms=[(term.P, term.r)])
            reference = _objective(Z, dU, rho, term, 0.0, dq_ref, 0.0)
            assert (c.G @ step.dq <= c.h + 1e-7).all()
            mine = _objective(Z, dU, rho, term, 0.0, step.dq, 0.0)
        assert mine <= reference + 1e-9 * abs(reference)  # the QP is no worse than quadprog
        assert reference <= mine + 1e-7 * abs(reference)  # and quadprog close (a check of the reference)
        binding += step.active_rows > 0
    assert binding >= 5


def test_posture_moves_the_self_motion_and_not_the_image() -> None:
    """The posture's step: along the arm's self-motion it is the reference's (the task does not see
    it), the camera's twist and the image step are unchanged; in the task's space with one point
    the step's whole null-space part is the reference's; a heavy whole pull trades image error."""
    ctx = context(4, points=1)
    assert ctx.Z is not None
    loose = bounds_from_limits((PositionLimit(),), ctx)[0]
    dU = np.array([10.0, -5.0])
    q_ref = np.clip(ctx.q + 0.05, ROBOT.q_min, ROBOT.q_max)
    J = ROBOT.camera_jacobian(ctx.q)
    plain = QP("daqp").solve(ctx.Z, dU, loose)
    for space, N in (("arm", _projector(J)), ("task", _projector(ctx.Z))):
        posture = Posture(q_ref=q_ref, rate=100.0, space=space)  # g = 0.993 of the way at 50 ms
        posture.check(ROBOT, CAMERA)
        pulled = QP("daqp").solve(ctx.Z, dU, loose, terms=[posture.compute(ctx)])
        goal = posture.reference_step(ctx)
        assert np.linalg.norm(goal) > 1e-3
        # All of it, but for the QP's own ridge: w / (w + ρ) = 1e-9 / (1e-9 + 1e-13) of the reference.
        np.testing.assert_allclose(N @ pulled.dq, goal, atol=2e-4 * np.linalg.norm(goal))
        assert np.abs(ctx.Z @ (pulled.dq - plain.dq)).max() < 1e-6  # px: the image step is the same
        if space == "arm":
            np.testing.assert_allclose(J @ pulled.dq, J @ plain.dq, atol=1e-9)  # the camera's too
    assert np.linalg.norm(_projector(ctx.Z) @ plain.dq) < 1e-6  # the least-norm step has none
    heavy = Posture(1e-2, q_ref=q_ref, rate=100.0, space="joint")
    heavy.check(ROBOT, CAMERA)
    damped = QP("daqp").solve(ctx.Z, dU, loose, terms=[heavy.compute(ctx)])
    assert 1e-6 < np.abs(ctx.Z @ (damped.dq - plain.dq)).max() < 1.0


@given(
    rows=st.integers(0, 8),
    cols=st.integers(1, 8),
    rank=st.integers(0, 8),
    seed=st.integers(0, 2**32 - 1),
)
@settings(max_examples=60, deadline=None)
def test_the_null_space_basis_is_orthonormal_and_unseen(rows: int, cols: int, rank: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    r = min(rank, rows, cols)
    Z = rng.normal(size=(rows, r)) @ rng.normal(size=(r, cols)) * 300.0
    B = null_space_basis(Z)
    assert B.shape == (cols, cols - r)
    np.testing.assert_allclose(B.T @ B, np.eye(cols - r), atol=1e-9)
    assert np.abs(Z @ B).max(initial=0.0) <= 1e-8 * np.abs(Z).max(initial=1.0)


@pytest.mark.parametrize(
    ("Z", "error"),
    [(np.zeros(7), ShapeError), (np.zeros((2, 7, 1)), ShapeError), (np.full((2, 7), np.nan), NonFiniteError)],
)
def test_the_null_space_basis_refuses_bad_input(Z: np.ndarray, error: type) -> None:
    with pytest.raises(error, match="Z"):
        null_space_basis(Z)


@given(
    seed=st.integers(0, 2**32 - 1),
    points=st.sampled_from([1, 2, 3]),
    weight=st.floats(1e-12, 1.0),
    rate=st.floats(1e-6, 1e6),
    space=st.sampled_from(["arm", "task", "joint"]),
    backend=st.sampled_from(["daqp", "proxqp", "osqp"]),
)
@settings(max_examples=40, deadline=None)
def test_a_step_with_the_posture_is_finite_and_inside_its_bounds(
    seed: int, points: int, weight: float, rate: float, space: str, backend: str
) -> None:
    ctx = context(seed % 1000, points)
    assert ctx.Z is not None
    bounds, _, _ = bounds_from_limits((PositionLimit(), VelocityLimit()), ctx)
    dU = np.random.default_rng(seed).uniform(-300.0, 300.0, size=ctx.Z.shape[0])
    term = Posture(weight, rate=rate, space=space).compute(ctx)
    step = QP(backend).solve(ctx.Z, dU, bounds, terms=[term])
    assert np.isfinite(step.dq).all()
    assert bounds.contains(step.dq, tol=0.0)


def test_the_null_space_of_a_huge_but_finite_jacobian_is_its_own() -> None:
    from qpservo.terms import null_space_basis

    Z = np.full((4, 7), 1e308)  # rank 1: the SVD's singular values overflowed, and rank came out 0
    B = null_space_basis(Z)
    assert B.shape == (7, 6)
    np.testing.assert_allclose(B.T @ B, np.eye(6), atol=1e-12)
    assert np.abs((Z / 1e308) @ B).max() < 1e-12


def test_a_posture_shared_by_two_servos_pulls_each_toward_its_own_robots_home() -> None:
    """Review defect: `check` kept one ``q_ref`` (the last robot's home), so a Posture shared by
    two servos pulled the first one's robot toward the second one's home; a new ``robot.home`` was
    not seen either."""
    from qpservo import ImageServo

    first, second = pa10(), pa10()
    second.home = ROBOT.home + 0.05
    shared = Posture(1e-3, rate=10.0)
    ctx_first = context(0)
    ctx_second = make_context(
        second, ctx_first.q, dt=0.05, camera=CAMERA, pixels=ctx_first.pixels, depths=ctx_first.depths, Z=ctx_first.Z
    )
    ctx_first = make_context(
        first, ctx_first.q, dt=0.05, camera=CAMERA, pixels=ctx_first.pixels, depths=ctx_first.depths, Z=ctx_first.Z
    )
    target = ctx_first.pixels
    assert target is not None
    ImageServo(first, CAMERA, QP("daqp"), target=target, terms=(shared,))
    ImageServo(second, CAMERA, QP("daqp"), target=target, terms=(shared,))
    for ctx, robot in ((ctx_first, first), (ctx_second, second), (ctx_first, first)):
        own = Posture(1e-3, rate=10.0)
        own.check(robot, CAMERA)
        np.testing.assert_array_equal(shared.compute(ctx).r, own.compute(ctx).r)
    first.home = ROBOT.home - 0.03  # a new home is the new default reference
    own = Posture(1e-3, rate=10.0)
    own.check(first, CAMERA)
    np.testing.assert_array_equal(shared.compute(ctx_first).r, own.compute(ctx_first).r)


@pytest.mark.parametrize(("setting", "value"), [("weight", -1.0), ("rate", 5.0), ("space", "task")])
def test_the_postures_settings_are_fixed_once_built(setting: str, value: object) -> None:
    posture = Posture(1e-3)
    with pytest.raises(AttributeError, match=f"{setting}: fixed when the Posture is built"):
        setattr(posture, setting, value)


def test_the_arm_posture_of_a_robot_without_redundancy_is_a_ridge_toward_no_motion() -> None:
    """A free camera (six joints, J = I) has no self-motion: the arm's space is empty, the reference
    step 0, and the term only the ridge (its weight alone without Z); the joint space pulls home, on
    the pose's group (nq = 7, a quaternion; n = 6)."""
    from qpservo import free_camera

    camera_robot = free_camera()
    turn = np.array([0.05, -0.12, 0.3])  # a rotation vector [rad] and a translation [m] from home
    q = camera_robot.integrate(camera_robot.home, np.concatenate(([0.02, -0.01, 0.03], turn)))
    ctx = make_context(camera_robot, q, dt=0.05)
    arm = Posture(1e-3, rate=5.0)
    term = arm.compute(ctx)
    np.testing.assert_array_equal(arm.reference_step(ctx), np.zeros(6))
    np.testing.assert_allclose(term.P, np.full(6, 1e-3))
    np.testing.assert_array_equal(term.r, np.zeros(6))
    whole = Posture(1e-3, rate=5.0, space="joint").reference_step(ctx)
    g = 1.0 - np.exp(-5.0 * 0.05)
    np.testing.assert_allclose(whole, g * camera_robot.difference(q, camera_robot.home), atol=1e-15)
    np.testing.assert_allclose(camera_robot.integrate(q, whole / g), camera_robot.home, atol=1e-12)
    assert np.linalg.norm(whole[3:]) > 0.05  # g = 0.22 of a 0.34 rad turn back


@given(
    seed=st.integers(0, 2**32 - 1),
    rate=st.floats(1e-300, 1e300),
    dt=st.floats(1e-9, 1e3),
    space=st.sampled_from(["arm", "task", "joint"]),
    edge=st.sampled_from(["inside", "lower", "upper"]),
)
@settings(max_examples=80, deadline=None)
def test_the_reference_step_is_finite_and_no_longer_than_the_way_home(
    seed: int, rate: float, dt: float, space: str, edge: str
) -> None:
    """Any rate, any period, any configuration within the limits (on them too): the reference step is
    finite, no longer than the whole way to q_ref, and in the arm's space unseen by the camera; a
    servo step with it is finite and inside its box."""
    from qpservo import ImageServo

    rng = np.random.default_rng(seed)
    q = rng.uniform(ROBOT.q_min, ROBOT.q_max)
    if edge != "inside":
        joints = rng.random(N) < 0.5
        q[joints] = (ROBOT.q_min if edge == "lower" else ROBOT.q_max)[joints]
    ctx = context(seed, q=q, dt=dt)
    assert ctx.Z is not None and ctx.pixels is not None
    posture = Posture(rate=rate, space=space)
    ref = posture.reference_step(ctx)
    whole = ROBOT.difference(q, ROBOT.home)
    assert np.isfinite(ref).all()
    assert np.linalg.norm(ref) <= np.linalg.norm(whole) * (1.0 + 1e-12)
    if space == "arm":
        J = ROBOT.camera_jacobian(q)
        assert np.abs(J @ ref).max() <= 1e-9 * np.abs(J).max() * max(np.linalg.norm(whole), 1e-300)
    if space == "task":
        assert np.abs(ctx.Z @ ref).max() <= 1e-9 * np.abs(ctx.Z).max() * max(np.linalg.norm(whole), 1e-300)
    target = ctx.pixels + rng.uniform(-50.0, 50.0, size=(3, 2))
    servo = ImageServo(ROBOT, CAMERA, QP("daqp"), target=target, terms=(posture,))
    out = servo.step(q, ctx.pixels, dt=max(dt, 1e-3))
    assert np.isfinite(out.step.dq).all()
    assert out.bounds.contains(out.step.dq, tol=0.0)


def test_the_arm_space_is_the_null_space_of_the_periods_own_jacobian() -> None:
    """A servo stepped with its own camera Jacobian (a calibrated one, a driver's) forms Z with it:
    the posture's self-motion is that Jacobian's, carried in the context, not the model's."""
    from qpservo import ImageServo

    ctx = context(3)
    assert ctx.Z is not None and ctx.pixels is not None
    other = ROBOT.camera_jacobian(np.clip(ctx.q + 0.2, ROBOT.q_min, ROBOT.q_max))  # not the model's at q
    given = make_context(
        ROBOT, ctx.q, dt=0.05, camera=CAMERA, pixels=ctx.pixels, depths=ctx.depths, Z=ctx.Z, jacobian=other
    )
    ref = Posture(rate=5.0).reference_step(given)
    model = Posture(rate=5.0).reference_step(ctx)
    assert np.abs(other @ ref).max() <= 1e-12 * np.linalg.norm(ref) * np.abs(other).max()
    assert np.abs(other @ model).max() > 1e-3 * np.linalg.norm(model) * np.abs(other).max()
    servo = ImageServo(ROBOT, CAMERA, QP("daqp"), target=ctx.pixels + 5.0, terms=(Posture(rate=5.0),))
    out = servo.step(ctx.q, ctx.pixels, dt=0.05, jacobian=other)
    assert out.context.jacobian is not None
    np.testing.assert_array_equal(out.context.jacobian, other)
    with pytest.raises(ShapeError, match="jacobian"):
        make_context(ROBOT, ctx.q, dt=0.05, jacobian=np.zeros((5, N)))


@given(
    rate=st.one_of(st.floats(max_value=0.0), st.just(math.inf), st.just(math.nan), st.text(max_size=3), st.none()),
    space=st.one_of(st.text(max_size=6).filter(lambda t: t not in ("arm", "task", "joint")), st.integers(), st.none()),
    shape=st.sampled_from([(5, N), (6, N - 1), (6,), (6, N, 1)]),
    bad=st.sampled_from([0.0, math.nan, math.inf]),
)
@settings(max_examples=60, deadline=None)
def test_bad_posture_settings_and_jacobians_raise_typed_errors_naming_them(
    rate: object, space: object, shape: tuple[int, ...], bad: float
) -> None:
    """A rate that is not a finite number > 0, a space not among POSTURE_SPACES, a context Jacobian
    of the wrong shape or not finite: each a typed error naming the argument."""
    with pytest.raises((RangeError, NonFiniteError, ShapeError), match="rate"):
        Posture(rate=rate)  # type: ignore[arg-type]
    with pytest.raises(RangeError, match="space"):
        Posture(space=space)  # type: ignore[arg-type]
    with pytest.raises(ShapeError, match="jacobian"):
        make_context(ROBOT, ROBOT.home, dt=0.05, jacobian=np.zeros(shape))
    if bad != 0.0:
        J = ROBOT.camera_jacobian(ROBOT.home)
        J[2, 3] = bad
        with pytest.raises(NonFiniteError, match="jacobian"):
            make_context(ROBOT, ROBOT.home, dt=0.05, jacobian=J)
