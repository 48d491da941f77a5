"""The ArUco marker: texture, corners, detection, and the servo loop on it."""

from __future__ import annotations

import numpy as np
import pytest

from qpservo import MARKER_START, QP, pa10, pa10_camera, simulate
from qpservo.errors import MarkerNotFound, RangeError, ShapeError
from qpservo.sequences import pose_from_xyz_rpy
from qpservo.task import points_in_camera
from qpservo.vision import render_view
from qpservo.vision.aruco import aruco_corners, aruco_texture, detect_aruco
from qpservo.vision.loop import VisionMeasurement

CAMERA = pa10_camera()


def _projected(camera_pose: np.ndarray, marker_pose: np.ndarray) -> np.ndarray:
    world = aruco_corners() @ marker_pose[:3, :3].T + marker_pose[:3, 3]
    return CAMERA.project(points_in_camera(camera_pose, world))[0]


def test_texture_and_corners() -> None:
    tex = aruco_texture(3)
    assert tex.shape == (250, 250, 3) and tex.dtype == np.uint8
    assert (tex[:70] == 255).all() and (tex[75, 75:175] == 0).all()  # white quiet zone, black border
    corners = aruco_corners()
    # a 100 mm square centred on the plate, 5.1 mm above the Marker frame; the texture is turned
    # 180° about z, so the printed top-left corner lies at +x, -y.
    np.testing.assert_allclose(np.abs(corners[:, :2]), 0.05, atol=1e-12)
    np.testing.assert_allclose(corners[0, :2], [0.05, -0.05], atol=1e-12)
    np.testing.assert_allclose(corners[:, 2], 0.0051)
    with pytest.raises(RangeError, match="marker_id"):
        aruco_texture(50)
    with pytest.raises(RangeError, match="dictionary"):
        aruco_texture(0, dictionary="DICT_NOPE")


def test_detected_corners_are_where_the_camera_model_projects_them() -> None:
    robot = pa10()
    camera_pose = robot.camera_pose(robot.home)
    rng = np.random.default_rng(4)
    worst = 0.0
    for _ in range(30):
        offset = pose_from_xyz_rpy(rng.uniform(-0.05, 0.05, size=3), rng.uniform(-0.4, 0.4, size=3))
        pose = MARKER_START @ offset
        pose[:3, 3] += camera_pose[:3, :3] @ np.array([0.0, 0.0, rng.uniform(-0.15, 0.3)])
        image = render_view(CAMERA, camera_pose, pose, texture=aruco_texture(7))
        det = detect_aruco(image, marker_id=7)
        worst = max(worst, float(np.abs(det.centres - _projected(camera_pose, pose)).max()))
    assert worst <= 0.5


def test_not_found_and_bad_input() -> None:
    robot = pa10()
    camera_pose = robot.camera_pose(robot.home)
    with pytest.raises(MarkerNotFound, match="no DICT_4X4_50"):
        detect_aruco(np.zeros((768, 1024, 3), dtype=np.uint8))
    image = render_view(CAMERA, camera_pose, MARKER_START, texture=aruco_texture(2))
    with pytest.raises(MarkerNotFound, match="marker 5 not in the image"):
        detect_aruco(image, marker_id=5)
    assert detect_aruco(image, marker_id=None).marker_id == 2
    with pytest.raises(ShapeError, match="image"):
        detect_aruco(np.zeros((10, 10, 3)))
    with pytest.raises(ShapeError, match="texture"):
        render_view(CAMERA, camera_pose, MARKER_START, texture=np.zeros((10, 10, 3), dtype=np.uint8))


def test_servo_loop_on_the_aruco_marker() -> None:
    robot, camera = pa10(), pa10_camera()
    corners = aruco_corners()
    vision = simulate(
        robot,
        camera,
        "slow",
        corners,
        solver=QP("daqp"),
        dt=0.05,
        tau=0.025,
        measurement=VisionMeasurement(camera, marker="aruco"),
        max_steps=200,
    )
    exact = simulate(robot, camera, "slow", corners, solver=QP("daqp"), dt=0.05, tau=0.025, max_steps=200)
    sv, se = vision.summary(), exact.summary()
    assert sv["lost_steps"] == 0
    assert abs(sv["max_error_after_start_px"] - se["max_error_after_start_px"]) <= 1.0
    with pytest.raises(RangeError, match="marker"):
        VisionMeasurement(camera, marker="qr")  # type: ignore[arg-type]


@pytest.mark.parametrize("shape", [(0, 5, 3), (0, 5), (5, 0)])
def test_an_empty_image_is_named(shape: tuple[int, ...]) -> None:
    with pytest.raises(ShapeError, match="non-empty"):
        detect_aruco(np.zeros(shape, np.uint8))
