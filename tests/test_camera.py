"""Tests of qpservo.camera: intrinsics, projection, visibility and the interaction matrix."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm

from qpservo.camera import Camera
from qpservo.errors import DepthError, NonFiniteError, RangeError, ShapeError

F_WORKCELL = 384.0 / math.tan(math.radians(25.0))  # ≈ 823.49 px


def twist_matrix(twist: np.ndarray) -> np.ndarray:
    """The 4×4 se(3) matrix of a twist (v, ω)."""
    v, w = twist[:3], twist[3:]
    xi = np.zeros((4, 4))
    xi[:3, :3] = [[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]]
    xi[:3, 3] = v
    return xi


def points_after_camera_motion(points: np.ndarray, twist: np.ndarray, h: float) -> np.ndarray:
    """World-fixed points in the camera frame after the camera moved by exp(h·twist) in its own frame."""
    motion = expm(h * twist_matrix(twist))  # new-camera pose in the old camera frame
    homogeneous = np.column_stack((points, np.ones(len(points))))
    return (np.linalg.inv(motion) @ homogeneous.T).T[:, :3]


def pixel_rate_by_differences(cam: Camera, points: np.ndarray, twist: np.ndarray, h: float = 1e-5) -> np.ndarray:
    """Central finite difference of the projected pixels under the camera twist, stacked u, v per point."""
    plus, _ = cam.project(points_after_camera_motion(points, twist, h))
    minus, _ = cam.project(points_after_camera_motion(points, twist, -h))
    return ((plus - minus) / (2.0 * h)).reshape(-1)


def random_points_in_view(rng: np.random.Generator, n: int, depth_range: tuple[float, float]) -> np.ndarray:
    """Points in the optical frame, roughly inside the 50° field of view."""
    z = rng.uniform(*depth_range, size=n)
    x = rng.uniform(-0.4, 0.4, size=n) * z
    y = rng.uniform(-0.3, 0.3, size=n) * z
    return np.column_stack((x, y, z))


# ----------------------------------------------------------------------------- intrinsics


def test_from_fov_gives_the_workcell_focal_length_and_image_centre() -> None:
    cam = Camera.from_fov(50.0, 1024, 768)
    assert cam.fx == pytest.approx(F_WORKCELL, rel=1e-12)
    assert cam.fy == pytest.approx(F_WORKCELL, rel=1e-12)
    assert cam.fx == pytest.approx(823.49, abs=0.005)
    assert (cam.cx, cam.cy) == (512.0, 384.0)
    assert (cam.width, cam.height) == (1024, 768)
    np.testing.assert_allclose(cam.matrix, [[F_WORKCELL, 0, 512], [0, F_WORKCELL, 384], [0, 0, 1]], rtol=1e-12)


def test_from_fov_uses_the_vertical_field_of_view() -> None:
    # A 90° vertical field of view puts the top and bottom image edges at 45°: f = height / 2.
    cam = Camera.from_fov(90.0, 640, 480)
    assert cam.fy == pytest.approx(240.0, rel=1e-12)
    assert (cam.cx, cam.cy) == (320.0, 240.0)


@pytest.mark.parametrize("fov", [0.0, -10.0, 180.0, 200.0])
def test_from_fov_rejects_impossible_fields_of_view(fov: float) -> None:
    with pytest.raises(RangeError, match="fov_y_deg"):
        Camera.from_fov(fov, 1024, 768)


def test_camera_rejects_non_positive_focal_length_and_image_size() -> None:
    with pytest.raises(RangeError, match="fx"):
        Camera(fx=0.0, fy=800.0, cx=512.0, cy=384.0, width=1024, height=768)
    with pytest.raises(RangeError, match="width"):
        Camera(fx=800.0, fy=800.0, cx=512.0, cy=384.0, width=0, height=768)
    with pytest.raises(NonFiniteError, match="cy"):
        Camera(fx=800.0, fy=800.0, cx=512.0, cy=math.nan, width=1024, height=768)


# ----------------------------------------------------------------------------- projection


def test_project_known_points() -> None:
    cam = Camera(fx=800.0, fy=600.0, cx=320.0, cy=240.0, width=640, height=480)
    points = np.array([[0.0, 0.0, 2.0], [0.1, -0.05, 0.5], [-0.3, 0.2, 1.5]])
    pixels, depths = cam.project(points)
    expected = np.array([[320.0, 240.0], [320.0 + 160.0, 240.0 - 60.0], [320.0 - 160.0, 240.0 + 80.0]])
    np.testing.assert_allclose(pixels, expected, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(depths, [2.0, 0.5, 1.5])


def test_project_is_homogeneous_in_the_point() -> None:
    cam = Camera.from_fov(50.0, 1024, 768)
    point = np.array([[0.07, -0.02, 0.6]])
    near, _ = cam.project(point)
    far, far_depth = cam.project(3.0 * point)
    np.testing.assert_allclose(near, far, rtol=1e-14)
    assert far_depth[0] == pytest.approx(1.8)


@pytest.mark.parametrize("z", [0.0, -0.5])
def test_project_rejects_points_on_or_behind_the_camera(z: float) -> None:
    cam = Camera.from_fov(50.0, 1024, 768)
    with pytest.raises(DepthError, match=r"points.*\[1\]"):
        cam.project([[0.0, 0.0, 1.0], [0.1, 0.1, z]])


# ----------------------------------------------------------------------------- visibility


def test_in_image_spans_the_pixel_edges_and_honours_the_margin() -> None:
    cam = Camera.from_fov(50.0, 1024, 768)
    pixels = np.array([[-0.5, -0.5], [1023.5, 767.5], [-0.51, 10.0], [10.0, 767.51], [5.0, 5.0], [np.nan, 5.0]])
    np.testing.assert_array_equal(cam.in_image(pixels), [True, True, False, False, True, False])
    np.testing.assert_array_equal(cam.in_image(pixels, margin=5.5), [False, False, False, False, True, False])
    np.testing.assert_array_equal(cam.in_image(pixels, margin=5.6), [False] * 6)


def test_visible_requires_the_point_in_front_and_inside_the_image() -> None:
    cam = Camera.from_fov(50.0, 1024, 768)
    half_width = 512.0 / cam.fx  # x / z where u = 1024, half a pixel right of the image's edge
    points = np.array(
        [
            [0.0, 0.0, 0.5],  # centre
            [0.0, 0.0, -0.5],  # behind: would project onto the centre
            [0.0, 0.0, 0.0],  # in the camera centre
            [0.99 * half_width, 0.0, 1.0],  # u ≈ 1018.9: 4.6 px inside the right edge
            [1.01 * half_width, 0.0, 1.0],  # just right of the image
            [0.0, 0.0, 1e-7],  # closer than min_depth
        ]
    )
    np.testing.assert_array_equal(cam.visible(points), [True, False, False, True, False, False])
    np.testing.assert_array_equal(cam.visible(points, margin=10.0), [True, False, False, False, False, False])
    np.testing.assert_array_equal(cam.visible(points[:1], min_depth=0.6), [False])


# ----------------------------------------------------------------------------- interaction matrix


@pytest.mark.parametrize("seed", range(5))
def test_interaction_matrix_matches_differences_with_per_point_depths(seed: int) -> None:
    rng = np.random.default_rng(seed)
    cam = Camera(fx=820.0, fy=780.0, cx=500.0, cy=390.0, width=1024, height=768)
    points = random_points_in_view(rng, 4, (0.3, 2.0))  # each point at its own depth
    pixels, depths = cam.project(points)
    L = cam.interaction_matrix(pixels, depths)
    assert L.shape == (8, 6)
    for _ in range(3):
        twist = rng.normal(size=6)
        expected = pixel_rate_by_differences(cam, points, twist)
        np.testing.assert_allclose(L @ twist, expected, rtol=0, atol=1e-6 * np.abs(expected).max())
    # Column by column too: each unit twist.
    for axis in range(6):
        unit = np.eye(6)[axis]
        np.testing.assert_allclose(L[:, axis], pixel_rate_by_differences(cam, points, unit), rtol=1e-6, atol=1e-5)


def test_interaction_matrix_with_one_true_depth_for_every_point() -> None:
    rng = np.random.default_rng(11)
    cam = Camera.from_fov(50.0, 1024, 768)
    points = random_points_in_view(rng, 3, (0.7, 0.7))
    pixels, _ = cam.project(points)
    L = cam.interaction_matrix(pixels, 0.7)
    np.testing.assert_array_equal(L, cam.interaction_matrix(pixels, np.full(3, 0.7)))
    twist = rng.normal(size=6)
    expected = pixel_rate_by_differences(cam, points, twist)
    np.testing.assert_allclose(L @ twist, expected, rtol=0, atol=1e-6 * np.abs(expected).max())


def test_interaction_matrix_with_a_wrong_depth_only_gets_rotation_right() -> None:
    rng = np.random.default_rng(12)
    cam = Camera.from_fov(50.0, 1024, 768)
    points = random_points_in_view(rng, 3, (1.0, 1.0))
    pixels, _ = cam.project(points)
    L_wrong = cam.interaction_matrix(pixels, 0.5)
    rotation = np.concatenate((np.zeros(3), rng.normal(size=3)))
    translation = np.concatenate((rng.normal(size=3), np.zeros(3)))
    np.testing.assert_allclose(L_wrong @ rotation, pixel_rate_by_differences(cam, points, rotation), rtol=1e-6)
    # Translation columns scale with 1/depth: twice too large at half the depth.
    np.testing.assert_allclose(
        L_wrong @ translation, 2.0 * pixel_rate_by_differences(cam, points, translation), rtol=1e-6, atol=1e-6
    )


def test_interaction_matrix_at_the_principal_point() -> None:
    cam = Camera(fx=800.0, fy=600.0, cx=320.0, cy=240.0, width=640, height=480)
    L = cam.interaction_matrix([[320.0, 240.0]], [2.0])
    expected = np.array([[-400.0, 0, 0, 0, -800.0, 0], [0, -300.0, 0, 600.0, 0, 0]])
    np.testing.assert_allclose(L, expected, rtol=0, atol=1e-12)


@pytest.mark.parametrize("depths", [0.0, -1.0, [0.5, 0.0], [0.5, np.inf], [0.5, np.nan]])
def test_interaction_matrix_rejects_bad_depths(depths: float | list[float]) -> None:
    cam = Camera.from_fov(50.0, 1024, 768)
    with pytest.raises(DepthError, match="depths"):
        cam.interaction_matrix([[500.0, 400.0], [10.0, 20.0]], depths)


def test_interaction_matrix_rejects_a_depth_count_that_does_not_match() -> None:
    cam = Camera.from_fov(50.0, 1024, 768)
    with pytest.raises(ShapeError, match=r"depths.*\(2,\)"):
        cam.interaction_matrix([[500.0, 400.0], [10.0, 20.0]], [0.5, 0.5, 0.5])


def test_visible_and_interaction_matrix_name_their_bad_arguments() -> None:
    cam = Camera(fx=800.0, fy=800.0, cx=512.0, cy=384.0, width=1024, height=768)
    with pytest.raises(RangeError, match="min_depth"):
        cam.visible([[0.0, 0.0, -0.5]], min_depth=-1.0)  # would call a point behind the camera visible
    with pytest.raises(NonFiniteError, match="min_depth"):
        cam.visible([[0.0, 0.0, 1.0]], min_depth=math.nan)
    with pytest.raises(ShapeError, match="min_depth"):
        cam.visible([[0.0, 0.0, 1.0]], min_depth=None)  # type: ignore[arg-type]
    with pytest.raises(ShapeError, match="depths"):
        cam.interaction_matrix([[500.0, 380.0]], "abc")  # type: ignore[arg-type]
    with pytest.raises(NonFiniteError, match="fx"):
        Camera(fx=10**400, fy=800.0, cx=512.0, cy=384.0, width=1024, height=768)
