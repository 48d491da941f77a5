"""Tests of qpservo.models.free_camera: a free-flyer robot whose configuration is the camera's pose.

The references are independent of qpservo: finite differences on SE(3) (Pinocchio's ``integrate``
and ``log6`` on the model, not qpservo's Jacobian), and the SE(3) exponential as the matrix
exponential of the twist (scipy), not Pinocchio's.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin
import pytest
from scipy.linalg import expm

from qpservo.errors import NonFiniteError, RangeError, ShapeError
from qpservo.models import FREE_CAMERA_FRAME, free_camera, pose_configuration
from qpservo.robot import Robot


def random_pose(rng: np.random.Generator) -> np.ndarray:
    """A random rigid (4, 4) transform: a rotation from a random unit quaternion, a random position."""
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    w, x, y, z = q
    R = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = rng.uniform(-2.0, 2.0, size=3)
    return T


def twist_matrix(xi: np.ndarray) -> np.ndarray:
    """The (4, 4) matrix [ω]× v; 0 0 of a twist (v, ω): its exponential is the rigid motion."""
    v, w = xi[:3], xi[3:]
    M = np.zeros((4, 4))
    M[:3, :3] = [[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]]
    M[:3, 3] = v
    return M


@pytest.fixture(params=range(4))
def start(request: pytest.FixtureRequest) -> np.ndarray:
    return random_pose(np.random.default_rng(100 + request.param))


# ----------------------------------------------------------------------------- the model


def test_free_camera_is_a_free_flyer_with_the_start_as_home(start: np.ndarray) -> None:
    cam = free_camera(start)
    assert isinstance(cam, Robot)
    assert (cam.nq, cam.n) == (7, 6)
    assert cam.camera_frame == FREE_CAMERA_FRAME == "camera"
    assert not cam.simple
    np.testing.assert_allclose(cam.camera_pose(cam.home), start, atol=1e-12)
    # home = SE3ToXYZQUAT(start): position, then a unit quaternion (x, y, z, w)
    np.testing.assert_allclose(cam.home[:3], start[:3, 3], atol=1e-15)
    assert np.linalg.norm(cam.home[3:]) == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(pose_configuration(start), cam.home, atol=1e-15)


def test_free_camera_default_start_is_the_identity() -> None:
    cam = free_camera()
    np.testing.assert_array_equal(cam.home, [0, 0, 0, 0, 0, 0, 1])
    np.testing.assert_allclose(cam.camera_pose(cam.home), np.eye(4), atol=1e-15)


def test_free_camera_has_no_limits_by_default() -> None:
    cam = free_camera()
    assert np.isinf(cam.v_max).all() and cam.v_max.shape == (6,)
    assert np.isinf(cam.a_max).all()
    assert np.isneginf(cam.q_min).all() and np.isposinf(cam.q_max).all()
    # no position limits: any pose is within them
    assert cam.within_limits(pose_configuration(random_pose(np.random.default_rng(1))))


def test_free_camera_velocity_limits_per_component_or_one_number() -> None:
    limits = (0.1, 0.2, 0.3, 0.4, 0.5, math.inf)
    np.testing.assert_array_equal(free_camera(velocity_limits=limits).v_max, limits)
    np.testing.assert_array_equal(free_camera(velocity_limits=0.25).v_max, np.full(6, 0.25))


@pytest.mark.parametrize("bad", [0.0, -1.0, (0.1, 0.1, 0.1, 0.1, 0.1, 0.0), math.nan])
def test_free_camera_rejects_velocity_limits_not_positive(bad: object) -> None:
    with pytest.raises(RangeError, match="velocity_limits"):
        free_camera(velocity_limits=bad)  # type: ignore[arg-type]


def test_free_camera_rejects_velocity_limits_of_the_wrong_shape() -> None:
    with pytest.raises(ShapeError, match="velocity_limits"):
        free_camera(velocity_limits=(1.0, 1.0, 1.0))


def test_free_camera_rejects_a_start_that_is_not_rigid() -> None:
    T = np.eye(4)
    T[0, 0] = 2.0
    with pytest.raises(ShapeError, match="start"):
        free_camera(T)
    reflection = np.diag([1.0, 1.0, -1.0, 1.0])
    with pytest.raises(ShapeError, match="start"):
        free_camera(reflection)
    with pytest.raises(ShapeError, match="start"):
        free_camera(np.eye(3))
    T = np.eye(4)
    T[0, 3] = math.inf
    with pytest.raises(NonFiniteError, match="start"):
        free_camera(T)


# ----------------------------------------------------------------------------- the Jacobian


def test_camera_jacobian_matches_finite_differences_on_se3(start: np.ndarray) -> None:
    """Column i is the camera's body twist per unit of motion i: perturb q along each basis motion
    with Pinocchio's integrate and take log6 of the pose change, in the camera's own frame."""
    cam = free_camera(start)
    rng = np.random.default_rng(7)
    q = pin.integrate(cam.model, cam.home, rng.normal(scale=0.5, size=6))
    J = cam.camera_jacobian(q)
    T0 = cam.camera_pose(q)
    h = 1e-6
    numeric = np.empty((6, 6))
    for i in range(6):
        e = np.zeros(6)
        e[i] = h
        T_plus = cam.camera_pose(pin.integrate(cam.model, q, e))
        T_minus = cam.camera_pose(pin.integrate(cam.model, q, -e))
        d_plus = pin.log6(pin.SE3(np.linalg.solve(T0, T_plus))).vector
        d_minus = pin.log6(pin.SE3(np.linalg.solve(T0, T_minus))).vector
        numeric[:, i] = (d_plus - d_minus) / (2 * h)
    np.testing.assert_allclose(J, numeric, atol=1e-8)
    # the optical frame is the free flyer's own frame: the Jacobian is the identity
    np.testing.assert_allclose(J, np.eye(6), atol=1e-12)


def test_camera_moves_by_its_body_twist() -> None:
    """A step (v, 0) moves the camera by v along its own axes, (0, ω) turns it about its own axes."""
    start = random_pose(np.random.default_rng(3))
    cam = free_camera(start)
    q = cam.integrate(cam.home, [0.0, 0.0, 0.1, 0.0, 0.0, 0.0])
    T = cam.camera_pose(q)
    np.testing.assert_allclose(T[:3, 3], start[:3, 3] + 0.1 * start[:3, 2], atol=1e-12)  # forward
    np.testing.assert_allclose(T[:3, :3], start[:3, :3], atol=1e-12)
    q = cam.integrate(cam.home, [0.0, 0.0, 0.0, 0.0, 0.0, math.pi / 2])
    T = cam.camera_pose(q)
    np.testing.assert_allclose(T[:3, 3], start[:3, 3], atol=1e-12)
    np.testing.assert_allclose(T[:3, 0], start[:3, 1], atol=1e-12)  # x turned onto the old y


# ----------------------------------------------------------------------------- integrate


def test_integrate_is_pinocchio_integrate(start: np.ndarray) -> None:
    cam = free_camera(start)
    rng = np.random.default_rng(11)
    for _ in range(10):
        dq = rng.normal(scale=0.7, size=6)
        np.testing.assert_allclose(cam.integrate(cam.home, dq), pin.integrate(cam.model, cam.home, dq), atol=1e-15)


def test_integrate_is_the_se3_exponential_in_the_camera_frame(start: np.ndarray) -> None:
    """T(integrate(q, ξ)) = T(q) · expm([ξ]) with scipy's matrix exponential (not Pinocchio's)."""
    cam = free_camera(start)
    rng = np.random.default_rng(12)
    for _ in range(10):
        xi = rng.normal(scale=0.7, size=6)
        np.testing.assert_allclose(
            cam.camera_pose(cam.integrate(cam.home, xi)), start @ expm(twist_matrix(xi)), atol=1e-12
        )


def test_difference_inverts_integrate(start: np.ndarray) -> None:
    cam = free_camera(start)
    xi = np.array([0.3, -0.2, 0.1, 0.4, -0.5, 0.6])
    q1 = cam.integrate(cam.home, xi)
    np.testing.assert_allclose(cam.difference(cam.home, q1), xi, atol=1e-12)


def test_free_cameras_do_not_share_a_workspace() -> None:
    a, b = free_camera(), free_camera()
    assert a is not b and a.data is not b.data
