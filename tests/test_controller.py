"""ImageServo: one control period for a user's own loop."""

from __future__ import annotations

import numpy as np
import pytest

from qpservo.bounds import joint_step_bounds
from qpservo.controller import ImageServo
from qpservo.errors import DepthError, NonFiniteError, RangeError, ShapeError, TimingError
from qpservo.models import pa10, pa10_camera
from qpservo.sequences import MARKER_START, marker_points
from qpservo.solvers import QP, PseudoInverse
from qpservo.task import image_task


def _start_pixels() -> np.ndarray:
    robot, camera = pa10(), pa10_camera()
    world = marker_points(3) @ MARKER_START[:3, :3].T + MARKER_START[:3, 3]
    return image_task(robot, camera, robot.home, world).pixels


def test_step_matches_the_building_blocks() -> None:
    robot, camera = pa10(), pa10_camera()
    pixels = _start_pixels()
    target = pixels + np.array([[5.0, -3.0], [4.0, -2.0], [6.0, -1.0]])
    servo = ImageServo(robot, camera, PseudoInverse("none"), target=target, depth=0.5)
    out = servo.step(robot.home, pixels, dt=0.05)
    L = camera.interaction_matrix(pixels, 0.5)
    np.testing.assert_allclose(out.Z, L @ robot.camera_jacobian(robot.home), rtol=1e-12)
    np.testing.assert_allclose(out.dU, (target - pixels).ravel())
    ref = joint_step_bounds(robot, robot.home, dt=0.05)
    np.testing.assert_allclose(out.bounds.lb, ref.lb)
    np.testing.assert_allclose(out.step.dq, np.linalg.pinv(out.Z) @ out.dU, rtol=1e-7, atol=1e-12)


def test_servo_converges_on_a_still_marker() -> None:
    robot, camera = pa10(), pa10_camera()
    world = marker_points(3) @ MARKER_START[:3, :3].T + MARKER_START[:3, 3]
    target = image_task(robot, camera, robot.home, world).pixels
    q = robot.home + np.array([0.05, -0.03, 0.02, 0.04, -0.05, 0.03, 0.02])
    servo = ImageServo(robot, camera, QP("daqp"), target=target, depth="true")
    for _ in range(40):
        task = image_task(robot, camera, q, world)
        out = servo.step(q, task.pixels, dt=0.02, tau=0.005, depths=task.depths)
        assert out.bounds.contains(out.step.dq)
        q = q + out.step.dq
    final = image_task(robot, camera, q, world).pixels
    assert np.abs(final - target).max() < 1e-3


def test_bad_inputs() -> None:
    robot, camera = pa10(), pa10_camera()
    pixels = _start_pixels()
    servo = ImageServo(robot, camera, QP("daqp"), target=pixels)
    with pytest.raises(TimingError, match="dt"):
        servo.step(robot.home, pixels, dt=0.01, tau=0.02)
    with pytest.raises(ShapeError, match="pixels"):
        servo.step(robot.home, pixels[:2], dt=0.01)
    with pytest.raises(ShapeError, match="q"):
        servo.step(robot.home[:6], pixels, dt=0.01)
    with pytest.raises(ValueError, match="pixels"):
        servo.step(robot.home, np.full((3, 2), np.inf), dt=0.01)
    # NaN rows are points not found this period: with none found, the servo brakes.
    lost = servo.step(robot.home, np.full((3, 2), np.nan), dt=0.01)
    assert lost.step.status.value == "lost"
    assert lost.Z.shape == (0, robot.n)
    true_depth = ImageServo(robot, camera, QP("daqp"), target=pixels, depth="true")
    with pytest.raises(DepthError, match="depths"):
        true_depth.step(robot.home, pixels, dt=0.01)
    with pytest.raises(DepthError, match="depths"):
        true_depth.step(robot.home, pixels, dt=0.01, depths=[0.5, -0.1, 0.5])
    with pytest.raises(DepthError, match="depth"):
        ImageServo(robot, camera, QP("daqp"), target=pixels, depth=0.0)
    with pytest.raises(RangeError, match="gain"):
        ImageServo(robot, camera, QP("daqp"), target=pixels, gain=-1.0)


@pytest.mark.filterwarnings("ignore::RuntimeWarning")  # numpy's overflow warnings come before our error
def test_lists_and_overflowing_inputs_get_named_errors() -> None:
    robot, camera = pa10(), pa10_camera()
    pixels = _start_pixels()
    servo = ImageServo(robot, camera, QP("daqp"), target=pixels)
    out = servo.step(robot.home.tolist(), pixels.tolist(), dt=0.01)  # lists are fine
    assert out.bounds.contains(out.step.dq)
    with pytest.raises(NonFiniteError):
        servo.step(robot.home.tolist(), [[1e200, 1e200]] * 3, dt=0.01)
    with pytest.raises(NonFiniteError):
        servo.step(robot.home, np.full((3, 2), 1e200), dt=0.01)
    with pytest.raises(ShapeError, match="target"):
        ImageServo(robot, camera, QP("daqp"), target=np.zeros((0, 2)))
    with pytest.raises(ShapeError, match="solver"):
        ImageServo(robot, camera, None, target=pixels)  # type: ignore[arg-type]


# ----------------------------------------------------------------------------- per-period limits and terms


def _moving_marker_run(servo: ImageServo, steps: int = 40) -> list[np.ndarray]:
    """Steps of a servo following a marker that drifts, from the recorded start: (q, pixels) each period."""
    robot, camera = servo.robot, servo.camera
    world0 = marker_points(3) @ MARKER_START[:3, :3].T + MARKER_START[:3, 3]
    q = np.array(robot.home)
    out = []
    for k in range(steps):
        world = world0 + np.array([0.004 * k, -0.003 * k, 0.001 * k])
        task = image_task(robot, camera, q, world)
        step = servo.step(q, task.pixels, dt=0.01, tau=0.001, deadline=None).step
        out.append(step.dq)
        q = robot.integrate(q, step.dq)
    return out


class _Fresh:
    """A solver that builds a new QP for every period (no workspace, no warm start)."""

    name = "fresh"

    def __init__(self, backend: str) -> None:
        self.backend = backend

    def solve_trusted(self, *args):  # type: ignore[no-untyped-def]
        return QP(self.backend).solve_trusted(*args)

    def solve(self, *args, **kwargs):  # type: ignore[no-untyped-def]
        return QP(self.backend).solve(*args, **kwargs)

    def reset(self) -> None:
        pass


def test_limits_and_terms_that_change_every_period_match_a_fresh_solver_each_period() -> None:
    """No stale workspace: the warm solver's steps equal those of a new solver built every period."""
    from qpservo.limits import AccelerationLimit, FieldOfView, PositionLimit, VelocityLimit
    from qpservo.terms import Posture

    robot, camera = pa10(), pa10_camera()
    limits = (VelocityLimit(), PositionLimit(braking=True), AccelerationLimit(), FieldOfView(margin=300.0))
    # Without terms the QP first tries the box alone and checks the rows on its answer (and skips the
    # working set the rows refused): that path too must equal a fresh solve. With a margin of 150 px
    # this run takes it on 21 periods, where the rows refuse the box optimum on 2.
    inside = (*limits[:3], FieldOfView(margin=150.0))
    cases = (("daqp", (Posture(),), limits), ("proxqp", (Posture(),), limits), ("osqp", (Posture(),), limits))
    for backend, terms, limits in (*cases, ("daqp", (), inside), ("osqp", (), inside)):
        warm = ImageServo(robot, camera, QP(backend), target=_start_pixels(), limits=limits, terms=terms)
        fresh_servo = ImageServo(robot, camera, QP(backend), target=_start_pixels(), limits=limits, terms=terms)

        fresh_servo.solver = _Fresh(backend)  # type: ignore[assignment]
        a, b = _moving_marker_run(warm), _moving_marker_run(fresh_servo)
        for k, (x, y) in enumerate(zip(a, b, strict=True)):
            np.testing.assert_allclose(x, y, atol=1e-7, err_msg=f"{backend}, terms {terms}, period {k}")


def test_step_dq_is_the_callers_own_array() -> None:
    """Review defect: Step.dq was the solver's warm-start array (step.dq *= 0.5 changed the next solve)."""
    robot, camera = pa10(), pa10_camera()
    pixels = _start_pixels() + 30.0
    for solver in (QP("daqp"), QP("osqp"), PseudoInverse()):
        a = ImageServo(robot, camera, solver, target=_start_pixels())
        first = a.step(robot.home, pixels, dt=0.005)
        dq = first.step.dq
        dq *= 0.5  # the caller changes its own array in place
        first.Z[:] = 0.0
        second = a.step(robot.home, pixels, dt=0.005, v_prev=np.zeros(robot.n))
        fresh = ImageServo(
            robot,
            camera,
            type(solver)() if isinstance(solver, PseudoInverse) else QP(solver.backend_name),
            target=_start_pixels(),
        )
        fresh.step(robot.home, pixels, dt=0.005)
        reference = fresh.step(robot.home, pixels, dt=0.005, v_prev=np.zeros(robot.n))
        np.testing.assert_allclose(second.step.dq, reference.step.dq, atol=1e-12)


def test_assigning_a_solver_takes_effect() -> None:
    """Review defect: servo.solver = PseudoInverse() had no effect (the bound method was cached)."""
    robot, camera = pa10(), pa10_camera()
    servo = ImageServo(robot, camera, QP("daqp"), target=_start_pixels())
    pixels = _start_pixels() + 200.0
    assert servo.step(robot.home, pixels, dt=0.005).step.status.value == "optimal"
    servo.solver = PseudoInverse()
    step = servo.step(robot.home, pixels, dt=0.005).step
    assert step.status.value == "saturated"  # the baseline's status: the new solver ran
    with pytest.raises(ShapeError, match="solver"):
        servo.solver = object()  # type: ignore[assignment]


def test_assigning_a_feedforward_estimate_takes_effect() -> None:
    """Review defect: servo.feedforward = estimate after construction was silently ignored (the flag
    that makes the servo observe its own motion was set once, in __init__)."""
    from qpservo.estimation import FiniteDifference

    robot, camera = pa10(), pa10_camera()
    target = _start_pixels()
    servo = ImageServo(robot, camera, QP("daqp"), target=target)
    estimate = FiniteDifference()
    servo.feedforward = estimate
    q = robot.home.copy()
    drift = np.array([3.0, -2.0])  # the target's own image motion per period [px]
    pixels = target + 0.0
    for _ in range(4):
        out = servo.step(q, pixels, dt=0.05)
        q = robot.integrate(q, out.step.dq)
        pixels = pixels + drift + (out.Z.dot(out.step.dq)).reshape(-1, 2)
    predicted = estimate.predict()
    assert predicted is not None
    np.testing.assert_allclose(predicted, np.broadcast_to(drift, predicted.shape), atol=1e-9)
    with pytest.raises(ShapeError, match="feedforward"):
        servo.feedforward = object()  # type: ignore[assignment]


def test_assigning_limits_and_terms_checks_them_as_the_constructor_does() -> None:
    """Review defect: ``servo.limits = ...`` after construction skipped the checks (a limit's
    ``check``, the priority order, the braking rule) and kept the flag that let the rows of
    qpservo's own limits skip validation, so a user limit's malformed rows reached the solver
    (an unexpected ValueError inside it, and a fallback) instead of a ShapeError naming them."""
    from qpservo.limits import AccelerationLimit, Constraint, Limit, PositionLimit, VelocityLimit
    from qpservo.solvers.problem import LinearInequality
    from qpservo.terms import Posture

    class BadRows(Limit):
        name = "bad rows"

        def compute(self, context):  # type: ignore[no-untyped-def]
            return Constraint(rows=LinearInequality(np.ones((1, 3)), np.ones(1)))

    robot, camera = pa10(), pa10_camera()
    target = _start_pixels()
    pixels = target + 5.0
    servo = ImageServo(robot, camera, QP("daqp"), target=target)
    servo.limits = [VelocityLimit(), BadRows()]
    with pytest.raises(ShapeError, match=r"constraints\[0\]\.G"):
        servo.step(robot.home, pixels, dt=0.01)
    # Sorted by priority, as built: the same steps as a servo built with these limits.
    mine = (PositionLimit(braking=True), AccelerationLimit(), VelocityLimit())
    servo.limits = mine
    built = ImageServo(robot, camera, QP("daqp"), target=target, limits=mine)
    assert servo.limits == built.limits
    np.testing.assert_array_equal(
        servo.step(robot.home, pixels, dt=0.01).step.dq, built.step(robot.home, pixels, dt=0.01).step.dq
    )
    # The braking rule: braking on more deceleration than the acceleration limit allows is refused.
    with pytest.raises(RangeError, match="deceleration"):
        servo.limits = (PositionLimit(braking=True), AccelerationLimit(scale=0.5), VelocityLimit())
    with pytest.raises(ShapeError, match="limits"):
        servo.limits = VelocityLimit()  # type: ignore[assignment]
    # Terms: checked (Posture reads the robot's home) and in effect.
    servo.terms = (Posture(0.1),)
    servo.reset()  # the last period's velocity back to 0, as in the fresh servo
    with_posture = ImageServo(robot, camera, QP("daqp"), target=target, limits=mine, terms=(Posture(0.1),))
    np.testing.assert_array_equal(
        servo.step(robot.home, pixels, dt=0.01).step.dq, with_posture.step(robot.home, pixels, dt=0.01).step.dq
    )
    with pytest.raises(ShapeError, match=r"terms\[0\]"):
        servo.terms = (object(),)  # type: ignore[assignment]


def test_assigning_the_target_or_gain_checks_it_and_takes_effect() -> None:
    robot, camera = pa10(), pa10_camera()
    target = _start_pixels()
    pixels = target + 5.0
    for interaction in ("current", "desired", "mean"):
        servo = ImageServo(robot, camera, QP("daqp"), target=target, interaction=interaction, target_depth=0.5)
        moved = target + np.array([10.0, -4.0])
        servo.target = moved
        servo.gain = 0.5
        fresh = ImageServo(robot, camera, QP("daqp"), target=moved, gain=0.5, interaction=interaction, target_depth=0.5)
        a, b = servo.step(robot.home, pixels, dt=0.01), fresh.step(robot.home, pixels, dt=0.01)
        np.testing.assert_array_equal(a.Z, b.Z)  # "desired" and "mean": the matrix at the new target
        np.testing.assert_array_equal(a.step.dq, b.step.dq)
        assert not servo.target.flags.writeable
    with pytest.raises(ShapeError, match="target"):
        servo.target = target[:2]
    with pytest.raises(NonFiniteError, match="target"):
        servo.target = target * np.nan
    with pytest.raises(RangeError, match="gain"):
        servo.gain = -1.0


@pytest.mark.parametrize("name", ["robot", "camera", "depth", "depth_estimator", "interaction"])
def test_what_the_servo_is_built_on_cannot_be_reassigned(name: str) -> None:
    """The robot, camera, depth mode, depth estimator and interaction are read into the servo's
    workspace when it is built (intrinsics, dimensions, the depth estimate): assigning one was
    ignored, or worse: a depth estimator assigned to a servo of fixed depth with a feedforward
    estimate replaced its fixed depths by the estimator's."""
    robot, camera = pa10(), pa10_camera()
    servo = ImageServo(robot, camera, QP("daqp"), target=_start_pixels())
    with pytest.raises(AttributeError, match=f"{name}: fixed"):
        setattr(servo, name, getattr(servo, name))


def test_partial_detections_servo_on_the_points_found() -> None:
    robot, camera = pa10(), pa10_camera()
    target = _start_pixels()
    servo = ImageServo(robot, camera, QP("daqp"), target=target)
    pixels = target + 5.0
    pixels[1] = np.nan
    out = servo.step(robot.home, pixels, dt=0.02)
    assert out.Z.shape == (4, robot.n) and out.dU.shape == (4,)
    full = ImageServo(robot, camera, QP("daqp"), target=target[[0, 2]]).step(robot.home, pixels[[0, 2]], dt=0.02)
    np.testing.assert_allclose(out.step.dq, full.step.dq, atol=1e-12)
    lost = servo.step(robot.home, np.full((3, 2), np.nan), dt=0.02)
    assert lost.step.status.value == "lost"
    assert np.all(lost.step.dq == 0.0)  # velocity and position limits only: a full stop, as in 2016


def test_braking_with_acceleration_limits_slows_at_the_allowed_rate() -> None:
    from qpservo.limits import AccelerationLimit, PositionLimit, VelocityLimit

    robot, camera = pa10(), pa10_camera()
    limits = (VelocityLimit(), PositionLimit(braking=True), AccelerationLimit())
    servo = ImageServo(robot, camera, QP("daqp"), target=_start_pixels(), limits=limits)
    v = 0.5 * robot.v_max * np.array([1, -1, 1, -1, 1, -1, 1])
    dt = 0.01
    out = servo.brake(robot.home, dt=dt, v_prev=v)
    assert out.step.status.value == "lost"
    v_next = out.step.dq / dt
    # Each joint slows by exactly a_max dt (or stops): as hard as allowed, never harder.
    expected = np.sign(v) * np.maximum(np.abs(v) - robot.a_max * dt, 0.0)
    np.testing.assert_allclose(v_next, expected, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(servo.v_prev, v_next)


@pytest.mark.parametrize("interaction", ["current", "desired", "mean"])
def test_a_still_target_shows_no_motion_to_the_feedforward_whatever_the_interaction_matrix(interaction: str) -> None:
    """The estimators get the image motion the step caused by the current pixels' interaction matrix,
    not the servo's (L(s*) or the mean): the servo's model error must not read as target motion."""
    from benchmarks import cases
    from qpservo import Camera
    from qpservo.estimation import FiniteDifference
    from qpservo.limits import VelocityLimit
    from qpservo.models import free_camera

    camera = Camera.normalized()
    target, _ = cases.normalized_features(cases.inverse(cases.VISP_CDMO), cases.VISP_POINTS)
    robot = free_camera(cases.inverse(cases.VISP_CMO))
    servo = ImageServo(
        robot,
        camera,
        PseudoInverse("none"),
        target=target,
        gain=0.02,
        depth="true",
        limits=(VelocityLimit(),),
        interaction=interaction,  # type: ignore[arg-type]
        target_depth=None if interaction == "current" else 0.75,
        feedforward=FiniteDifference(),
    )
    q = robot.home.copy()
    largest = 0.0
    for _ in range(60):
        s, z = cases.normalized_features(robot.camera_pose(q), cases.VISP_POINTS)
        step = servo.step(q, s, dt=0.04, depths=z, deadline=None)
        assert servo.feedforward is not None
        predicted = servo.feedforward.predict()
        if predicted is not None:
            largest = max(largest, float(np.abs(predicted).max()))
        q = robot.integrate(q, step.step.dq)
    # A first-order model of a still scene: what is left is second order in the step (~1e-2 per period).
    assert largest < 1e-4


# numpy reports the overflow it meets on the way (as a RuntimeWarning); the answer is what is tested.
@pytest.mark.filterwarnings(
    "ignore:overflow encountered:RuntimeWarning", "ignore:invalid value encountered:RuntimeWarning"
)
def test_target_depth_gain_and_timing_are_named_when_wrong() -> None:
    robot, camera = pa10(), pa10_camera()
    px = np.array([[500.0, 380.0], [540.0, 380.0], [500.0, 420.0]])
    for bad in ("abc", [[0.5], [0.5, 1.0]], [0.5]):  # not a number, ragged, one depth for three points
        with pytest.raises(ShapeError, match="target_depth"):
            ImageServo(robot, camera, QP("daqp"), target=px, interaction="desired", target_depth=bad)
    with pytest.raises(NonFiniteError, match="gain"):
        ImageServo(robot, camera, QP("daqp"), target=px, gain=10**400)
    huge = ImageServo(robot, camera, QP("daqp"), target=px + 5.0, gain=1e308)
    with pytest.raises(NonFiniteError, match="gain"):  # the overflow names the gain too, not only the pixels
        huge.step(np.array(robot.home), px, dt=0.01)
    servo = ImageServo(robot, camera, QP("daqp"), target=px + 5.0)
    with pytest.raises(TimingError, match="left for motion"):
        servo.step(np.array(robot.home), px, dt=5e-324)


# -- periods without a step: what the estimators are told ------------------------------------------
def _camera_view(robot, q, pts):  # type: ignore[no-untyped-def]
    """The marker's points (at its start pose) in the camera at ``q``: pixels and depths."""
    from qpservo.measurement import marker_points_in_camera

    R, t, _ = robot.camera_kinematics(q)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    p = marker_points_in_camera(T, MARKER_START, pts)
    return pa10_camera().project(p)[0], p[:, 2]


@pytest.mark.parametrize(
    ("lose", "acceleration"),
    # Not a hold under acceleration limits: the arm then restarts from rest, and the two paths differ
    # by more than the bookkeeping this test is about.
    [("brake", False), ("brake", True), ("nan pixels", False), ("nan pixels", True), ("hold", False)],
)
def test_a_lost_period_keeps_the_cameras_motion_in_the_depth_estimate(lose: str, acceleration: bool) -> None:
    """A still marker, the target spread 1.6 × so that the servo closes in: with a period lost, the
    depth estimate still gets all of the camera's motion (the last step's and the braking step's).
    Before, both were dropped: 1.84 % off against 0.30 % without the loss. With acceleration limits
    the braking step still moves the camera."""
    from qpservo.estimation import DepthEstimator
    from qpservo.limits import AccelerationLimit, PositionLimit, VelocityLimit

    limits = (VelocityLimit(), PositionLimit(), *((AccelerationLimit(),) if acceleration else ()))

    robot, camera = pa10(), pa10_camera()
    pts = marker_points(4)

    def run(lost: tuple[int, ...]) -> float:
        q = robot.home.copy()
        uv0, z0 = _camera_view(robot, q, pts)
        c = uv0.mean(axis=0)
        servo = ImageServo(
            robot,
            camera,
            QP("daqp"),
            target=c + 1.6 * (uv0 - c),
            depth="estimated",
            gain=0.05,
            depth_estimator=DepthEstimator(z0.copy()),
            limits=limits,
        )
        for k in range(20):
            uv, z = _camera_view(robot, q, pts)
            if k not in lost:
                out = servo.step(q, uv, dt=0.05)
            elif lose == "hold":
                servo.hold()  # no command went out: the arm stands still this period
                continue
            elif lose == "brake":
                out = servo.brake(q, dt=0.05)
            else:
                out = servo.step(q, np.full_like(uv, np.nan), dt=0.05)
            q = robot.integrate(q, out.step.dq)
        assert out.step.status.value != "lost"
        d = servo.depth_estimator.depths
        return float(np.max(np.abs(d - z) / z))

    assert abs(run((10,)) - run(())) < 0.002


def test_holding_still_restarts_the_target_motion_estimate() -> None:
    """A period the robot held (no command in time) was not measured: the next estimate restarts, and
    does not read two periods of the target's motion as one (it predicted twice the motion)."""
    from qpservo.estimation import FiniteDifference

    robot, camera = pa10(), pa10_camera()
    pts = marker_points(1)
    from qpservo.measurement import marker_points_in_camera

    def view(q: np.ndarray, k: int) -> np.ndarray:
        R, t, _ = robot.camera_kinematics(q)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, t
        M = MARKER_START.copy()
        M[:3, 3] += k * np.array([0.004, 0.0, 0.0])  # 4 mm a period
        return camera.project(marker_points_in_camera(T, M, pts))[0]

    q = robot.home.copy()
    servo = ImageServo(robot, camera, QP("daqp"), target=view(q, 0), depth=0.5, feedforward=FiniteDifference())
    fed = {}
    for k in range(25):
        if k == 20:
            servo.hold()
            continue
        out = servo.step(q, view(q, k), dt=0.05)
        fed[k] = out.context.feedforward
        q = robot.integrate(q, out.step.dq)
    truth = view(q, 25) - view(q, 24)  # the target's image motion over a period, about −6.6 px on u
    assert fed[19] is not None and fed[21] is None
    np.testing.assert_allclose(fed[22], truth, atol=0.2)
