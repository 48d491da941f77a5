"""Tests of qpservo.task: the image Jacobian Z against real pixel motion, and the 2016 report's convention."""

from __future__ import annotations

import numpy as np
import pytest

from qpservo.camera import Camera
from qpservo.errors import DepthError, NonFiniteError, ShapeError
from qpservo.robot import Robot
from qpservo.solvers import least_norm_step
from qpservo.task import ImageTask, image_task, points_in_camera, report_image_jacobian, task_from_pixels

MARKER_POINTS_CAMERA = np.array([[0.0, 0.0, 0.5], [0.1, 0.0, 0.5], [0.0, 0.1, 0.5]])  # 3 points, 0.1 m apart


def to_world(camera_pose: np.ndarray, points_camera: np.ndarray) -> np.ndarray:
    return points_camera @ camera_pose[:3, :3].T + camera_pose[:3, 3]


def pixels_at(robot: Robot, camera: Camera, q: np.ndarray, points_world: np.ndarray) -> np.ndarray:
    """Pixels of world points, from the camera pose alone (no Jacobians)."""
    pixels, _ = camera.project(points_in_camera(robot.camera_pose(q), points_world))
    return pixels.reshape(-1)


def points_in_view(rng: np.random.Generator, n: int, depth_range: tuple[float, float]) -> np.ndarray:
    z = rng.uniform(*depth_range, size=n)
    return np.column_stack((rng.uniform(-0.3, 0.3, n) * z, rng.uniform(-0.25, 0.25, n) * z, z))


def relative_error(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.linalg.norm(a - b) / np.linalg.norm(b))


# ----------------------------------------------------------------------------- points_in_camera


def test_points_in_camera_inverts_the_pose(robot: Robot) -> None:
    rng = np.random.default_rng(0)
    T = robot.camera_pose(rng.uniform(robot.q_min, robot.q_max))
    P = rng.normal(size=(5, 3))
    expected = (np.linalg.inv(T) @ np.column_stack((P, np.ones(5))).T).T[:, :3]
    np.testing.assert_allclose(points_in_camera(T, P), expected, atol=1e-14)


# ----------------------------------------------------------------------------- Z against pixel motion


@pytest.mark.parametrize("seed", range(6))
def test_image_task_predicts_the_pixel_change_of_a_small_step(robot: Robot, camera: Camera, seed: int) -> None:
    rng = np.random.default_rng(seed)
    q = rng.uniform(0.9 * robot.q_min, 0.9 * robot.q_max)
    points_world = to_world(robot.camera_pose(q), points_in_view(rng, 4, (0.3, 1.5)))
    task = image_task(robot, camera, q, points_world, depth="true")
    assert task.Z.shape == (8, 7)
    np.testing.assert_allclose(task.pixels.reshape(-1), pixels_at(robot, camera, q, points_world), atol=1e-9)
    for _ in range(3):
        direction = rng.normal(size=7)
        h = 1e-6
        change = (
            pixels_at(robot, camera, q + h * direction, points_world)
            - pixels_at(robot, camera, q - h * direction, points_world)
        ) / (2.0 * h)
        assert relative_error(task.Z @ direction, change) <= 1e-5


def test_image_task_true_depths_are_the_point_depths(robot: Robot, camera: Camera) -> None:
    rng = np.random.default_rng(7)
    q = np.array(robot.home)
    points_camera = points_in_view(rng, 3, (0.4, 0.9))
    task = image_task(robot, camera, q, to_world(robot.camera_pose(q), points_camera))
    np.testing.assert_allclose(task.depths, points_camera[:, 2], atol=1e-12)
    assert task.n_points == 3


def test_a_fixed_depth_mispredicts_the_pixel_change(robot: Robot, camera: Camera) -> None:
    rng = np.random.default_rng(8)
    q = np.array(robot.home)
    points_world = to_world(robot.camera_pose(q), points_in_view(rng, 3, (0.9, 1.2)))
    fixed = image_task(robot, camera, q, points_world, depth=0.5)
    true = image_task(robot, camera, q, points_world, depth="true")
    np.testing.assert_array_equal(fixed.pixels, true.pixels)
    np.testing.assert_array_equal(fixed.depths, np.full(3, 0.5))
    direction = rng.normal(size=7)
    h = 1e-6
    change = (
        pixels_at(robot, camera, q + h * direction, points_world)
        - pixels_at(robot, camera, q - h * direction, points_world)
    ) / (2.0 * h)
    assert relative_error(true.Z @ direction, change) <= 1e-5
    assert relative_error(fixed.Z @ direction, change) > 1e-2


def test_image_task_error_is_target_minus_pixels(robot: Robot, camera: Camera) -> None:
    q = np.array(robot.home)
    task = image_task(robot, camera, q, to_world(robot.camera_pose(q), MARKER_POINTS_CAMERA))
    target = task.pixels + np.array([[1.0, -2.0], [3.0, 4.0], [-5.0, 6.0]])
    np.testing.assert_allclose(task.error(target), [1.0, -2.0, 3.0, 4.0, -5.0, 6.0], atol=1e-12)
    with pytest.raises(ShapeError, match="target"):
        task.error(target[:2])


# ----------------------------------------------------------------------------- the report's convention


@pytest.mark.parametrize("seed", range(4))
def test_report_jacobian_is_ours_with_the_u_rows_negated(robot: Robot, camera: Camera, seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    q = np.array(robot.home) + rng.normal(scale=0.1, size=7)
    points_world = to_world(robot.camera_pose(q), MARKER_POINTS_CAMERA)
    ours = image_task(robot, camera, q, points_world, depth=0.5)
    Z_report, pixels_report = report_image_jacobian(robot, camera, q, points_world, depth=0.5)
    flip = np.tile([-1.0, 1.0], 3)
    np.testing.assert_allclose(Z_report, flip[:, None] * ours.Z, rtol=1e-9, atol=1e-9 * np.abs(ours.Z).max())
    np.testing.assert_allclose(pixels_report[:, 0], -(ours.pixels[:, 0] - camera.cx), atol=1e-9)
    np.testing.assert_allclose(pixels_report[:, 1], ours.pixels[:, 1] - camera.cy, atol=1e-9)
    # Same least-norm step for the same pixel error, written in either convention.
    dU = rng.uniform(-30.0, 30.0, size=6)
    np.testing.assert_allclose(least_norm_step(Z_report, flip * dU), least_norm_step(ours.Z, dU), rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("depth", [0.0, -0.5])
def test_report_jacobian_rejects_a_non_positive_depth(robot: Robot, camera: Camera, depth: float) -> None:
    q = np.array(robot.home)
    points_world = to_world(robot.camera_pose(q), MARKER_POINTS_CAMERA)
    with pytest.raises(DepthError, match="depth"):
        report_image_jacobian(robot, camera, q, points_world, depth=depth)


def test_report_jacobian_with_an_unknown_sim_frame(robot: Robot, camera: Camera) -> None:
    q = np.array(robot.home)
    points_world = to_world(robot.camera_pose(q), MARKER_POINTS_CAMERA)
    with pytest.raises(ShapeError, match="sim_frame"):
        report_image_jacobian(robot, camera, q, points_world, sim_frame="nope")


# ----------------------------------------------------------------------------- from measured pixels


def test_task_from_pixels_equals_image_task(robot: Robot, camera: Camera) -> None:
    rng = np.random.default_rng(9)
    for _ in range(3):
        q = rng.uniform(0.9 * robot.q_min, 0.9 * robot.q_max)
        points_world = to_world(robot.camera_pose(q), points_in_view(rng, 3, (0.3, 1.0)))
        reference = image_task(robot, camera, q, points_world)
        J = robot.camera_jacobian(q)
        measured = task_from_pixels(camera, J, reference.pixels, reference.depths)
        assert isinstance(measured, ImageTask)
        np.testing.assert_allclose(measured.Z, reference.Z, rtol=1e-12, atol=1e-9)
        np.testing.assert_array_equal(measured.pixels, reference.pixels)
        np.testing.assert_array_equal(measured.depths, reference.depths)
        fixed = image_task(robot, camera, q, points_world, depth=0.5)
        from_scalar = task_from_pixels(camera, J, reference.pixels, 0.5)
        np.testing.assert_allclose(from_scalar.Z, fixed.Z, rtol=1e-12, atol=1e-9)
        np.testing.assert_array_equal(from_scalar.depths, np.full(3, 0.5))


# ----------------------------------------------------------------------------- bad input


def test_image_task_rejects_a_point_behind_the_camera(robot: Robot, camera: Camera) -> None:
    q = np.array(robot.home)
    behind = to_world(robot.camera_pose(q), np.array([[0.0, 0.0, 0.5], [0.0, 0.0, -0.5]]))
    with pytest.raises(DepthError, match="points"):
        image_task(robot, camera, q, behind)


@pytest.mark.parametrize("depth", [0.0, -0.5, "false"])
def test_image_task_rejects_bad_depths(robot: Robot, camera: Camera, depth: float | str) -> None:
    q = np.array(robot.home)
    points_world = to_world(robot.camera_pose(q), MARKER_POINTS_CAMERA)
    with pytest.raises(DepthError, match="depth"):
        image_task(robot, camera, q, points_world, depth=depth)  # type: ignore[arg-type]


def test_image_task_rejects_a_nan_depth(robot: Robot, camera: Camera) -> None:
    q = np.array(robot.home)
    points_world = to_world(robot.camera_pose(q), MARKER_POINTS_CAMERA)
    with pytest.raises(NonFiniteError, match="depth"):
        image_task(robot, camera, q, points_world, depth=float("nan"))


def test_an_interaction_choice_that_is_not_a_string_is_named() -> None:
    import numpy as np

    from qpservo.errors import RangeError
    from qpservo.task import check_interaction

    for bad in (np.array([]), np.array(["current"]), 1, None):
        with pytest.raises(RangeError, match="interaction"):
            check_interaction(bad)  # type: ignore[arg-type]
