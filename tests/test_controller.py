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
