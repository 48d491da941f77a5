"""Tests of qpservo.models.panda: the Franka Emika Panda against Franka's published parameters.

The forward kinematics are computed here from the modified DH table (numbers re-typed from Franka's
documentation, a plain numpy product), not from the shipped URDF or from ``PANDA_DH``; the limits
are re-typed from Franka's "Robot and interface specifications".
"""

from __future__ import annotations

import math
import re
from importlib.resources import files
from pathlib import Path

import numpy as np
import pytest

from qpservo.camera import Camera
from qpservo.errors import ModelError, ShapeError
from qpservo.models import (
    PANDA_ACCELERATION_LIMITS,
    PANDA_CAMERA_ON_FLANGE,
    PANDA_DH,
    PANDA_HOME,
    PANDA_JERK_LIMITS,
    PANDA_MARKER_START,
    PANDA_MOTION_FILE,
    panda,
    panda_camera,
    panda_marker_poses,
)
from qpservo.models._panda import _marker_path, _motion_text
from qpservo.robot import Robot
from qpservo.sequences import marker_points
from qpservo.sim import simulate
from qpservo.solvers import QP
from qpservo.task import points_in_camera

# ----------------------------------------------------------------------------- Franka's numbers

#: (a [m], d [m], alpha [rad]) of joints 1..7 and the flange, Craig's convention.
DH = (
    (0.0, 0.333, 0.0),
    (0.0, 0.0, -math.pi / 2),
    (0.0, 0.316, math.pi / 2),
    (0.0825, 0.0, math.pi / 2),
    (-0.0825, 0.384, -math.pi / 2),
    (0.0, 0.0, math.pi / 2),
    (0.088, 0.0, math.pi / 2),
)
FLANGE_D = 0.107
Q_MIN = (-2.8973, -1.7628, -2.8973, -3.0718, -2.8973, -0.0175, -2.8973)
Q_MAX = (2.8973, 1.7628, 2.8973, -0.0698, 2.8973, 3.7525, 2.8973)
V_MAX = (2.1750, 2.1750, 2.1750, 2.1750, 2.6100, 2.6100, 2.6100)
A_MAX = (15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0)
J_MAX = (7500.0, 3750.0, 5000.0, 6250.0, 7500.0, 10000.0, 10000.0)
READY = (0.0, -math.pi / 4, 0.0, -3 * math.pi / 4, 0.0, math.pi / 2, math.pi / 4)


def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0, 0, 0], [0, c, -s, 0], [0, s, c, 0], [0, 0, 0, 1]])


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0, 0], [s, c, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1]])


def translation(x: float, y: float, z: float) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def dh_frames(q: np.ndarray) -> list[np.ndarray]:
    """World poses of DH frames 1..7 and the flange: T_i = T_(i-1) RotX(α) TransX(a) RotZ(θ) TransZ(d)."""
    T = np.eye(4)
    out = []
    for (a, d, alpha), theta in zip(DH, q, strict=True):
        T = T @ rot_x(alpha) @ translation(a, 0.0, 0.0) @ rot_z(float(theta)) @ translation(0.0, 0.0, d)
        out.append(T)
    out.append(T @ translation(0.0, 0.0, FLANGE_D))
    return out


#: The documented hand-eye transform: RotZ(45°) then Trans(0, −0.06, 0.04) in the rotated frame.
HAND_EYE = rot_z(math.pi / 4) @ translation(0.0, -0.06, 0.04)


@pytest.fixture(scope="module")
def arm() -> Robot:
    return panda()


def configurations(count: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return rng.uniform(Q_MIN, Q_MAX, size=(count, 7))


# ----------------------------------------------------------------------------- kinematics


def test_flange_at_zero_is_the_hand_derived_pose(arm: Robot) -> None:
    """At q = 0 the arm stands straight up: x = a4 + a5 + a7, z = d1 + d3 + d5 − d_F, flange down."""
    T = arm.tool_pose(np.zeros(7))
    np.testing.assert_allclose(T[:3, 3], [0.088, 0.0, 0.333 + 0.316 + 0.384 - 0.107], atol=1e-12)
    np.testing.assert_allclose(T[:3, :3], np.diag([1.0, -1.0, -1.0]), atol=1e-12)


@pytest.mark.parametrize("seed", range(3))
def test_every_link_matches_the_dh_table(arm: Robot, seed: int) -> None:
    qs = np.vstack([np.zeros(7), READY, configurations(8, seed)])
    for q in qs:
        expected = dh_frames(q)
        for i in range(7):
            np.testing.assert_allclose(
                arm.frame_pose(q, f"panda_link{i + 1}"), expected[i], atol=1e-12, err_msg=f"link {i + 1}"
            )
        np.testing.assert_allclose(arm.frame_pose(q, "panda_link8"), expected[7], atol=1e-12)
        np.testing.assert_allclose(arm.tool_pose(q), expected[7], atol=1e-12)


def test_camera_is_the_documented_hand_eye_transform_on_the_flange(arm: Robot) -> None:
    np.testing.assert_allclose(PANDA_CAMERA_ON_FLANGE, HAND_EYE, atol=1e-15)
    for q in configurations(10, 5):
        np.testing.assert_allclose(arm.camera_pose(q), dh_frames(q)[7] @ HAND_EYE, atol=1e-12)


def test_camera_jacobian_moves_the_camera_as_finite_differences(arm: Robot) -> None:
    q = np.array(READY) + 0.1
    J = arm.camera_jacobian(q)
    T0 = arm.camera_pose(q)
    h = 1e-7
    for i in range(7):
        dq = np.zeros(7)
        dq[i] = h
        D = np.linalg.solve(T0, arm.camera_pose(q + dq))
        np.testing.assert_allclose(D[:3, 3] / h, J[:3, i], atol=1e-6)
        w = np.array([D[2, 1] - D[1, 2], D[0, 2] - D[2, 0], D[1, 0] - D[0, 1]]) / (2 * h)
        np.testing.assert_allclose(w, J[3:, i], atol=1e-6)


def test_pandas_dh_constant_is_franka_table() -> None:
    np.testing.assert_allclose(np.array(PANDA_DH[:7]), np.array(DH), atol=0)
    assert PANDA_DH[7] == (0.0, FLANGE_D, 0.0)


# ----------------------------------------------------------------------------- limits and home


def test_limits_are_frankas(arm: Robot) -> None:
    assert (arm.n, arm.nq) == (7, 7)
    np.testing.assert_array_equal(arm.q_min, Q_MIN)
    np.testing.assert_array_equal(arm.q_max, Q_MAX)
    np.testing.assert_array_equal(arm.v_max, V_MAX)
    np.testing.assert_array_equal(arm.a_max, A_MAX)
    assert PANDA_ACCELERATION_LIMITS == A_MAX
    assert PANDA_JERK_LIMITS == J_MAX


def test_urdf_states_the_limits_source_and_every_limit() -> None:
    text = (files("qpservo") / "data" / "panda.urdf").read_text(encoding="utf-8")
    assert "Robot and interface specifications" in text
    tags = re.findall(r'<limit lower="([^"]+)" upper="([^"]+)" velocity="([^"]+)" effort="([^"]+)"/>', text)
    assert len(tags) == 7
    np.testing.assert_array_equal([float(t[2]) for t in tags], V_MAX)
    np.testing.assert_array_equal([float(t[3]) for t in tags], (87, 87, 87, 87, 12, 12, 12))


def test_home_is_the_ready_pose_and_sees_the_marker(arm: Robot) -> None:
    np.testing.assert_allclose(arm.home, READY, atol=0)
    assert tuple(PANDA_HOME) == READY
    T = arm.camera_pose(arm.home)
    np.testing.assert_allclose(T[:3, 2], [0.0, 0.0, -1.0], atol=1e-12)  # looking down
    cam = panda_camera()
    for n_points in (1, 3, 4):
        world = marker_points(n_points) @ PANDA_MARKER_START[:3, :3].T + PANDA_MARKER_START[:3, 3]
        pc = points_in_camera(T, world)
        np.testing.assert_allclose(pc[:, 2], 0.5, atol=1e-3)  # 0.5 m in front (the table)
        uv, _ = cam.project(pc)
        assert cam.in_image(uv, margin=100.0).all()


def test_panda_camera_intrinsics() -> None:
    cam = panda_camera()
    assert isinstance(cam, Camera)
    assert (cam.width, cam.height, cam.cx, cam.cy) == (640, 480, 320.0, 240.0)
    assert cam.fy == pytest.approx(240.0 / math.tan(math.radians(21.0)), rel=1e-12)


def test_panda_returns_a_fresh_robot() -> None:
    a, b = panda(), panda()
    assert a is not b and a.data is not b.data


def test_urdf_without_velocity_limits_or_camera_frame_raises_named_errors(tmp_path: Path) -> None:
    text = (files("qpservo") / "data" / "panda.urdf").read_text(encoding="utf-8")
    no_velocity = tmp_path / "no_velocity.urdf"
    no_velocity.write_text(re.sub(r' velocity="[^"]+"', "", text), encoding="utf-8")
    with pytest.raises(ModelError, match="velocity"):
        Robot.from_urdf(no_velocity, camera_frame="camera")
    robot = Robot.from_urdf(no_velocity, camera_frame="camera", velocity_limits=V_MAX)
    np.testing.assert_array_equal(robot.v_max, V_MAX)
    no_camera = tmp_path / "no_camera.urdf"
    no_camera.write_text(text.replace('"camera"', '"lens"'), encoding="utf-8")
    with pytest.raises(ShapeError, match="camera_frame"):
        Robot.from_urdf(no_camera, camera_frame="camera")


# ----------------------------------------------------------------------------- the scenario


def test_motion_file_is_in_the_course_format() -> None:
    raw = (files("qpservo") / "data" / "motions" / PANDA_MOTION_FILE).read_bytes()
    assert not raw.endswith(b"\n")
    lines = raw.decode("ascii").split("\r\n")
    assert len(lines) == 250
    assert all(len(line.split("\t")) == 6 for line in lines)
    assert b"\n" not in raw.replace(b"\r\n", b"")


def test_motion_file_is_the_documented_path() -> None:
    raw = (files("qpservo") / "data" / "motions" / PANDA_MOTION_FILE).read_bytes().decode("ascii")
    assert raw == _motion_text(_marker_path())
    rows = np.array([[float(v) for v in line.split("\t")] for line in raw.split("\r\n")])
    # starts and ends at rest at the start pose; within the documented ranges
    np.testing.assert_allclose(rows[0], rows[-1], atol=1e-12)
    np.testing.assert_allclose(rows[1] - rows[0], 0.0, atol=1e-4)
    assert np.ptp(rows[:, 1]) == pytest.approx(0.30, abs=1e-3)
    assert np.ptp(rows[:, 0]) == pytest.approx(0.16, abs=1e-3)


def test_marker_poses_start_at_the_marker_start() -> None:
    poses = panda_marker_poses()
    assert poses.shape == (250, 4, 4)
    np.testing.assert_allclose(poses[0], PANDA_MARKER_START, atol=1e-12)
    R = PANDA_MARKER_START[:3, :3]
    np.testing.assert_allclose(R[:, 2], [0.0, 0.0, 1.0], atol=1e-12)  # facing up, at the camera
    steps = np.linalg.norm(np.diff(poses[:, :3, 3], axis=0), axis=1)
    assert steps.max() < 0.012  # at most 11 mm a period, as documented


def test_the_panda_follows_the_scenario(arm: Robot) -> None:
    """With the QP at ΔT = 20 ms the marker stays in view, within the limits, every step tracked."""
    trace = simulate(
        arm, panda_camera(), panda_marker_poses(), 3, solver=QP("daqp"), dt=0.02, marker_start=PANDA_MARKER_START
    )
    s = trace.summary()
    assert s["lost_steps"] == 0
    assert s["velocity_violations"] == 0 and s["position_violations"] == 0
    # the error is the marker's own motion over one period: at most 11 mm at 0.5 m, f ≈ 625 px
    assert s["max_error_px"] < 625.2 * 0.012 / 0.45 * 1.5
    margin_lo = (trace.q - np.array(Q_MIN)).min()
    margin_hi = (np.array(Q_MAX) - trace.q).min()
    assert min(margin_lo, margin_hi) > 0.05  # never near a position limit
