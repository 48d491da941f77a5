"""qpservo.estimation: target-motion estimates and online depth, alone and in closed loop."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qpservo import pa10, pa10_camera, simulate
from qpservo.camera import point_interaction
from qpservo.errors import NonFiniteError, RangeError, ShapeError
from qpservo.estimation import ConstantVelocityKalman, DepthEstimator, FiniteDifference, unexplained_motion
from qpservo.measurement import marker_points_in_camera
from qpservo.sequences import MARKER_START, load_sequence, marker_points
from qpservo.solvers import QP

ROBOT, CAMERA = pa10(), pa10_camera()


# -- target-motion estimates on synthetic pixel streams ------------------------------------------
@pytest.mark.parametrize("estimate", [FiniteDifference(), ConstantVelocityKalman(measurement_noise=0.1)])
def test_a_constant_target_motion_is_predicted_whatever_the_robot_does(estimate) -> None:  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(1)
    w = np.array([[3.0, -1.5], [2.5, 0.5]])  # the target's own motion [px/period]
    s = np.array([[400.0, 300.0], [500.0, 320.0]])
    estimate.reset()
    estimate.update(s, None)
    assert estimate.predict() is None  # nothing to go on yet
    for _ in range(40):
        explained = rng.normal(0.0, 5.0, (2, 2))  # the robot's own, known, image motion
        s = s + w + explained
        estimate.update(s, explained)
    np.testing.assert_allclose(estimate.predict(), w, atol=1e-3)


def test_the_kalman_filter_averages_pixel_noise_the_finite_difference_passes_on() -> None:
    rng = np.random.default_rng(2)
    w = np.array([[4.0, 1.0]])
    fd, kf = FiniteDifference(), ConstantVelocityKalman(process_noise=0.05, measurement_noise=0.5)
    s = np.array([[300.0, 200.0]])
    errors = {"fd": [], "kf": []}
    for k in range(200):
        s = s + w
        noisy = s + rng.normal(0.0, 0.5, s.shape)
        for name, est in (("fd", fd), ("kf", kf)):
            est.update(noisy, np.zeros((1, 2)) if k else None)
            pred = est.predict()
            if k > 50 and pred is not None:
                errors[name].append(float(np.abs(pred - w).max()))
    assert np.mean(errors["kf"]) < 0.3 * np.mean(errors["fd"])


@pytest.mark.parametrize("estimate", [FiniteDifference(jump=20.0), ConstantVelocityKalman(jump=20.0)])
def test_a_lost_step_or_a_jump_restarts_the_estimate(estimate) -> None:  # type: ignore[no-untyped-def]
    s = np.array([[100.0, 100.0]])
    for k in range(10):
        s = s + 2.0
        estimate.update(s, np.zeros((1, 2)) if k else None)
    assert estimate.predict() is not None
    estimate.update(None, None)  # a period without a measurement
    assert estimate.predict() is None
    for k in range(5):
        s = s + 2.0
        estimate.update(s, np.zeros((1, 2)) if k else None)
    assert estimate.predict() is not None
    estimate.update(s + 200.0, np.zeros((1, 2)))  # the marker jumped
    assert estimate.predict() is None


def test_unexplained_motion_is_what_the_robot_did_not_cause() -> None:
    prev = np.array([[10.0, 20.0]])
    now = np.array([[15.0, 18.0]])
    explained = np.array([[1.0, -1.0]])
    np.testing.assert_allclose(unexplained_motion(now, prev, explained), [[4.0, -1.0]])


@pytest.mark.parametrize(
    ("make", "name"),
    [
        (lambda: ConstantVelocityKalman(process_noise=-1.0), "process_noise"),
        (lambda: ConstantVelocityKalman(measurement_noise=0.0), "measurement_noise"),
        (lambda: ConstantVelocityKalman(jump=float("nan")), "jump"),
        (lambda: FiniteDifference(jump=-2.0), "jump"),
        (lambda: DepthEstimator(depth_noise=-0.1), "depth_noise"),
        (lambda: DepthEstimator(motion_noise=-1.0), "motion_noise"),
        (lambda: DepthEstimator(measurement_noise=0.0), "measurement_noise"),
        (lambda: DepthEstimator(0.0), "initial"),
        (lambda: DepthEstimator(min_depth=1.0, max_depth=0.5), "max_depth"),
    ],
)
def test_bad_noise_and_depth_parameters_name_the_argument(make, name: str) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises((RangeError, NonFiniteError), match=name):
        make()


@pytest.mark.parametrize("estimate", [FiniteDifference(), ConstantVelocityKalman()])
def test_points_of_the_wrong_shape_name_the_argument(estimate) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ShapeError, match="pixels"):
        estimate.update(np.zeros((3, 3)), None)
    estimate.update(np.zeros((2, 2)), None)
    with pytest.raises(ShapeError, match="pixels"):
        estimate.update(np.zeros((3, 2)), np.zeros((3, 2)))  # not the points it was tracking
    with pytest.raises(ShapeError, match="explained"):
        estimate.update(np.zeros((2, 2)), np.zeros((2, 3)))
    with pytest.raises(NonFiniteError, match="pixels"):  # a value, not a shape
        estimate.update(np.full((2, 2), np.inf), None)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.one_of(st.none(), st.floats(-1e6, 1e6), st.just(float("nan"))),
            st.floats(-1e3, 1e3),
        ),
        min_size=1,
        max_size=30,
    )
)
def test_estimates_never_predict_a_non_finite_motion(stream) -> None:  # type: ignore[no-untyped-def]
    for est in (FiniteDifference(), ConstantVelocityKalman()):
        for k, (u, e) in enumerate(stream):
            pixels = None if u is None else np.array([[u, 0.5 * u if np.isfinite(u) else u]])
            est.update(pixels, None if k == 0 else np.array([[e, -e]]))
            pred = est.predict()
            assert pred is None or (pred.shape == (1, 2) and np.isfinite(pred).all())


# -- depth ---------------------------------------------------------------------------------------
@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.lists(st.floats(-2e3, 3e3), min_size=4, max_size=4),  # previous and current pixel [px]
            st.lists(st.floats(-0.2, 0.2), min_size=6, max_size=6),  # the camera's displacement
        ),
        min_size=1,
        max_size=25,
    )
)
def test_depth_estimates_stay_finite_and_within_their_range(stream) -> None:  # type: ignore[no-untyped-def]
    """The per-point filter in floats (and its innovation gate) keeps every depth finite and inside
    [min_depth, max_depth], whatever motions it is fed."""
    est = DepthEstimator(0.5, min_depth=0.05, max_depth=20.0)
    for (u0, v0, u1, v1), twist in stream:
        est.update(np.array([[u0, v0]]), np.array([[u1, v1]]), np.array(twist), CAMERA)
        d = est.depths_for(1)
        assert d.shape == (1,) and np.isfinite(d).all() and 0.05 <= d[0] <= 20.0


def project(points_c: np.ndarray) -> np.ndarray:
    return CAMERA.project(points_c)[0]


@pytest.mark.parametrize("moving", [False, True], ids=["static", "moving target"])
def test_the_depth_filter_finds_the_depth_from_the_cameras_own_motion(moving: bool) -> None:
    rng = np.random.default_rng(3)
    points = np.array([[0.05, 0.02, 0.9], [-0.04, 0.03, 0.85], [0.0, -0.05, 0.95]])  # optical frame [m]
    est = DepthEstimator(0.5)
    est.depths_for(3)
    target_velocity = np.array([0.004, -0.002, 0.0]) if moving else np.zeros(3)
    s = project(points)
    for _ in range(20):
        twist = np.concatenate((rng.normal(0.0, 0.01, 3), rng.normal(0.0, 0.005, 3)))  # camera displacement
        v, w = twist[:3], twist[3:]
        # The points as the moved camera sees them (small motion: p' = p − v − w × p), plus the target's own.
        points = points - v - np.cross(w, points) + target_velocity
        new = project(points)
        est.update(s, new, twist, CAMERA)
        s = new
    np.testing.assert_allclose(est.depths, points[:, 2], rtol=0.05)


def test_the_depth_filter_follows_a_camera_closing_in() -> None:
    """The camera's own motion moves each depth on: approaching a still scene at 5 mm a period (exact
    rigid motion, 60 periods, 0.9 m to about 0.6 m), the estimate keeps up. A filter that only lets the
    inverse depth drift as a random walk lags the approach: 20-30 % off at the end."""
    import pinocchio as pin

    rng = np.random.default_rng(0)
    points = np.array([[0.05, 0.02, 0.9], [-0.04, 0.03, 0.85], [0.0, -0.05, 0.95]])  # optical frame [m]
    est = DepthEstimator(0.5)
    est.depths_for(3)
    s = project(points)
    for _ in range(60):
        twist = np.concatenate((np.array([0.0, 0.0, 0.005]) + rng.normal(0.0, 0.002, 3), rng.normal(0.0, 0.001, 3)))
        M = pin.exp6(pin.Motion(twist[:3], twist[3:]))  # the camera's new pose in its old frame
        points = (points - M.translation) @ M.rotation  # the still points in the new camera frame
        new = project(points)
        est.update(s, new, twist, CAMERA)
        s = new
    assert points[:, 2].max() < 0.7  # it did close in
    np.testing.assert_allclose(est.depths, points[:, 2], rtol=0.03)


def test_without_parallax_the_depth_stays_where_it_was() -> None:
    points = np.array([[0.05, 0.02, 0.9]])
    est = DepthEstimator(0.6)
    est.depths_for(1)
    s = project(points)
    for _ in range(20):
        twist = np.array([0.0, 0.0, 0.0, 0.002, -0.001, 0.0])  # pure rotation: no depth information
        points = points - np.cross(twist[3:], points)
        new = project(points)
        est.update(s, new, twist, CAMERA)
        s = new
    assert est.depths[0] == pytest.approx(0.6, rel=0.02)


def test_the_interaction_matrix_at_unit_depth_scales_its_translation_by_the_inverse_depth() -> None:
    # The filter's measurement model: L(s, Z) = [L_v(s, 1) / Z, L_ω(s)].
    s = np.array([[400.0, 300.0]])
    L1 = point_interaction(CAMERA.fx, CAMERA.fy, CAMERA.cx, CAMERA.cy, s, np.ones(1))
    L = point_interaction(CAMERA.fx, CAMERA.fy, CAMERA.cx, CAMERA.cy, s, np.full(1, 0.8))
    np.testing.assert_allclose(L[:, :3], L1[:, :3] / 0.8)
    np.testing.assert_allclose(L[:, 3:], L1[:, 3:])


def true_depths(trace, poses: np.ndarray, points: int) -> np.ndarray:  # type: ignore[no-untyped-def]
    """Each step's true depths, from where the last step left the camera."""
    pts = marker_points(points)
    out, q = [], ROBOT.home
    for k in range(trace.steps):
        R, t, _ = ROBOT.camera_kinematics(q)
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = R, t
        out.append(marker_points_in_camera(T, poses[k], pts)[:, 2])
        q = trace.q[k]
    return np.array(out)


@pytest.mark.parametrize("sequence", ["slow", "medium", "fast"])
@pytest.mark.parametrize("away", [0.0, 0.3], ids=["as built", "scene 0.3 m farther"])
def test_estimated_depths_converge_within_20_steps_of_the_jump(sequence: str, away: float) -> None:
    R, _, _ = ROBOT.camera_kinematics(ROBOT.home)
    poses = load_sequence(sequence).copy()
    poses[:, :3, 3] += away * R[:, 2]
    start = MARKER_START.copy()
    start[:3, 3] += away * R[:, 2]
    trace = simulate(ROBOT, CAMERA, poses, 3, solver=QP("daqp"), dt=0.02, depth="estimated", marker_start=start)
    true = true_depths(trace, poses, 3)
    assert true[0].mean() == pytest.approx(0.5 + away, rel=0.02)
    error = np.abs(trace.depths - true) / true
    assert error[20].max() <= 0.05
    assert trace.summary()["velocity_violations"] == trace.summary()["position_violations"] == 0


# -- feed-forward in closed loop -----------------------------------------------------------------
@pytest.mark.parametrize("sequence", ["slow", "medium"])
@pytest.mark.parametrize("points", [1, 3])
@pytest.mark.parametrize("dt", [1.0, 0.05, 0.02])
def test_feedforward_cuts_the_rms_error_to_a_third_or_less(sequence: str, points: int, dt: float) -> None:
    plain = simulate(ROBOT, CAMERA, sequence, points, solver=QP("daqp"), dt=dt).summary()
    ff = simulate(
        ROBOT, CAMERA, sequence, points, solver=QP("daqp"), dt=dt, feedforward=ConstantVelocityKalman()
    ).summary()
    assert ff["rms_error_after_start_px"] <= plain["rms_error_after_start_px"] / 3.0
    assert ff["velocity_violations"] == ff["position_violations"] == ff["lost_steps"] == 0


def test_a_point_lost_while_the_camera_closes_in_comes_back_at_its_depth() -> None:
    """Its inverse depth moves on with the camera's motion while it is not seen (from its last pixels),
    and on the period it is seen again: it comes back with the depth error it had when it was lost
    (in metres: a still point's depth changes by the camera's motion, the estimate's by the same)."""
    import pinocchio as pin

    rng = np.random.default_rng(1)
    points = np.array([[0.05, 0.02, 0.9], [-0.04, 0.03, 0.85], [0.0, -0.05, 0.95]])
    est = DepthEstimator(0.5)
    est.depths_for(3)
    s = project(points)
    seen_at_return = None
    for k in range(45):
        twist = np.concatenate((np.array([0.0, 0.0, 0.005]) + rng.normal(0.0, 0.002, 3), rng.normal(0.0, 0.001, 3)))
        M = pin.exp6(pin.Motion(twist[:3], twist[3:]))
        points = (points - M.translation) @ M.rotation
        new = project(points)
        if 20 <= k < 40:
            new[2] = np.nan  # point 3 not found for 20 periods
        est.update(s, new, twist, CAMERA)
        if k == 19:
            error_when_lost = est.depths[2] - points[2, 2]
        if k == 40:
            seen_at_return, truth = est.depths.copy(), points[2, 2]
        s = new
    assert seen_at_return is not None
    assert abs(seen_at_return[2] - truth) / truth < 0.035  # 0.95 m → 0.78 m closer: the estimate kept up
    assert abs((seen_at_return[2] - truth) - error_when_lost) < 1e-3  # [m]: 5 mm off if the last period is missed


@pytest.mark.parametrize(
    "missed",
    [lambda k: k == 20, lambda k: 20 <= k < 30, lambda k: k % 2 == 1 and k < 39],
    ids=["once", "ten periods", "every other period"],
)
def test_a_point_seen_again_is_moved_on_for_the_period_it_came_back(missed) -> None:  # type: ignore[no-untyped-def]
    """Started at the true depths, straight in at 5 mm a period (exact rigid motion): the filter's
    bookkeeping alone decides the error. A point seen again after a miss has no measured motion that
    period, and is moved on by the camera's motion like a point not seen (it was left where it was:
    +12.6 % after flickering, +0.67 % after one miss)."""
    import pinocchio as pin

    points = np.array([[0.05, 0.02, 0.9], [-0.04, 0.03, 0.85], [0.0, -0.05, 0.95]])
    est = DepthEstimator(points[:, 2].copy())
    est.depths_for(3)
    s = project(points)
    twist = np.array([0.0, 0.0, 0.005, 0.0, 0.0, 0.0])
    M = pin.exp6(pin.Motion(twist[:3], twist[3:]))
    for k in range(40):
        points = (points - M.translation) @ M.rotation
        new = project(points)
        if missed(k):
            new[2] = np.nan
        est.update(s, new, twist, CAMERA)
        s = new
    np.testing.assert_allclose(est.depths, points[:, 2], rtol=1e-3)


@pytest.mark.parametrize(
    ("make", "name"),
    [
        (lambda: ConstantVelocityKalman(process_noise=1e200), "process_noise"),
        (lambda: ConstantVelocityKalman(measurement_noise=1e200), "measurement_noise"),
        (lambda: DepthEstimator(depth_noise=1e200), "depth_noise"),
        (lambda: DepthEstimator(motion_noise=1e200), "motion_noise"),
        (lambda: DepthEstimator(measurement_noise=1e200), "measurement_noise"),
        (lambda: ConstantVelocityKalman(process_noise=10**400), "process_noise"),
    ],
)
def test_a_noise_whose_square_leaves_float_range_is_refused(make, name: str) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises((RangeError, NonFiniteError), match=name):
        make()


def test_the_depth_filter_names_what_would_make_it_nan() -> None:
    cam = pa10_camera()
    px = np.array([[500.0, 400.0], [600.0, 300.0]])
    tw = np.array([0.0, 0.0, 0.01, 0.0, 0.0, 0.0])
    for initial in (1e-300, 1e-12, 100.0):  # outside [min_depth, max_depth]: NaN depths or a division by 0
        with pytest.raises(RangeError, match="initial"):
            DepthEstimator(initial=initial)
    with pytest.raises(ShapeError, match="initial"):
        DepthEstimator(initial="a")
    d = DepthEstimator()
    with pytest.raises(NonFiniteError, match="twist"):
        d.update(px, px + 1.0, tw * np.nan, cam)
    with pytest.raises(ShapeError, match="twist"):
        d.update(px, px + 1.0, tw[:5], cam)
    with pytest.raises(ShapeError, match="camera"):
        d.update(px, px + 1.0, tw, None)
    with pytest.raises(ShapeError, match="initial"):
        DepthEstimator(initial=[0.5, 0.6, 0.7]).update(px, px + 1.0, tw, cam)
    for n in (-1, 1.5, True):
        with pytest.raises(RangeError, match="n"):
            d.depths_for(n)  # type: ignore[arg-type]
    d.update(px.tolist(), (px + 1.0).tolist(), tw.tolist(), cam)  # lists are fine
    assert np.isfinite(d.depths).all()


def test_the_motion_estimators_take_ragged_and_empty_pixels_calmly() -> None:
    for make in (FiniteDifference, ConstantVelocityKalman):
        with pytest.raises(ShapeError, match="pixels"):
            make().update([[0.0, 0.0], [1.0]], None)
        e = make()
        empty = np.zeros((0, 2))
        for explained in (None, empty, empty):  # no point at all, three periods running
            e.update(empty, explained)


def test_assigning_the_kalman_noises_checks_them_and_takes_effect() -> None:
    """Review defect: the filter's noises were read once into its Q and R, so assigning
    ``process_noise`` or ``measurement_noise`` later was silently ignored."""
    rng = np.random.default_rng(0)
    frames = np.cumsum(rng.normal(0.0, 2.0, (12, 3, 2)), axis=0)
    zero = np.zeros((3, 2))
    changed = ConstantVelocityKalman()
    changed.process_noise = 4.0
    changed.measurement_noise = 2.0
    built = ConstantVelocityKalman(process_noise=4.0, measurement_noise=2.0)
    default = ConstantVelocityKalman()
    for f in frames:
        for kf in (changed, built, default):
            kf.update(f, zero)
    np.testing.assert_array_equal(changed.predict(), built.predict())
    assert not np.array_equal(changed.predict(), default.predict())
    assert changed.velocity_variance == built.velocity_variance
    for name, bad, error in (
        ("process_noise", -1.0, RangeError),
        ("measurement_noise", 0.0, RangeError),
        ("process_noise", 1e300, RangeError),
        ("measurement_noise", float("nan"), NonFiniteError),
    ):
        with pytest.raises(error, match=name):
            setattr(changed, name, bad)
    assert (changed.process_noise, changed.measurement_noise) == (4.0, 2.0)


def test_kalman_noises_too_small_to_square_are_refused() -> None:
    """Noises of 6e-175 px (found by hypothesis) were accepted; their variances underflow to 0, and
    the update then divided by a zero innovation variance (ZeroDivisionError). The smallest accepted
    noise, `MIN_NOISE`, still filters."""
    from qpservo.estimation import MIN_NOISE

    for name in ("process_noise", "measurement_noise"):
        with pytest.raises(RangeError, match=f"{name}: expected a standard deviation of at least"):
            ConstantVelocityKalman(**{name: 6.217372796150904e-175})
    kf = ConstantVelocityKalman(process_noise=MIN_NOISE, measurement_noise=MIN_NOISE)
    pixels = np.array([[500.0, 400.0]])
    for k in range(20):
        kf.update(pixels + 3.0 * k, np.zeros((1, 2)))
    np.testing.assert_allclose(kf.predict(), [[3.0, 3.0]])


@pytest.mark.parametrize("make", [FiniteDifference, ConstantVelocityKalman])
def test_assigning_the_jump_threshold_checks_it_and_takes_effect(make) -> None:  # type: ignore[no-untyped-def]
    """Review defect: ``jump`` was a plain attribute, so ``est.jump = -1.0`` was taken unchecked and
    made every update a jump (the estimate restarted each period and never predicted)."""
    rng = np.random.default_rng(1)
    frames = np.cumsum(rng.normal(0.0, 3.0, (10, 2, 2)), axis=0) + np.arange(10)[:, None, None] * 4.0
    zero = np.zeros((2, 2))
    changed, built, default = make(), make(jump=0.5), make()
    changed.jump = 0.5
    restarts: dict[int, list[bool]] = {id(e): [] for e in (changed, built, default)}
    for f in frames:
        for est in (changed, built, default):
            est.update(f, zero)
            restarts[id(est)].append(est.predict() is None)
    assert restarts[id(changed)] == restarts[id(built)]
    assert sum(restarts[id(changed)]) > sum(restarts[id(default)]) == 1  # only the first period
    for bad, error in ((-1.0, RangeError), (0.0, RangeError), (float("nan"), NonFiniteError), ("x", ShapeError)):
        with pytest.raises(error, match="jump"):
            changed.jump = bad  # type: ignore[assignment]
    assert changed.jump == 0.5


@pytest.mark.parametrize(
    "name", ["initial", "depth_noise", "motion_noise", "measurement_noise", "jump_variance", "min_depth", "max_depth"]
)
def test_the_depth_estimators_settings_are_fixed_once_built(name: str) -> None:
    """Review defect: every setting was a plain attribute, so ``est.max_depth = 0.01`` (below
    ``min_depth``) or a negative noise was taken unchecked; they are checked together when built."""
    est = DepthEstimator()
    with pytest.raises(AttributeError, match=f"{name}: fixed when the DepthEstimator is built"):
        setattr(est, name, getattr(est, name))


def test_the_depth_estimators_start_depths_are_a_read_only_copy() -> None:
    given_depths = np.array([0.4, 0.6, 0.8])
    est = DepthEstimator(given_depths)
    given_depths[0] = 5.0  # the caller's array stays theirs
    assert est.initial.tolist() == [0.4, 0.6, 0.8]
    with pytest.raises(ValueError, match="read-only"):
        est.initial[0] = -1.0
