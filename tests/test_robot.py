"""Tests of qpservo.robot: kinematics, the camera Jacobian, limits and loading."""

from __future__ import annotations

import math
from importlib.resources import as_file, files
from pathlib import Path

import numpy as np
import pytest

from qpservo.errors import JointLimitError, NonFiniteError, QpservoError, RangeError, ShapeError
from qpservo.robot import JointLimits, Robot

TWO_LINK_URDF = """<?xml version="1.0"?>
<robot name="two_link">
  <link name="base"/>
  <link name="a"/>
  <link name="b"/>
  <link name="eye"/>
  <joint name="j1" type="revolute">
    <parent link="base"/><child link="a"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-1.0" upper="2.0" velocity="1.5" effort="10"/>
  </joint>
  <joint name="j2" type="revolute">
    <parent link="a"/><child link="b"/>
    <origin xyz="0.3 0 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-0.5" upper="0.5" velocity="2.5" effort="10"/>
  </joint>
  <joint name="eye_joint" type="fixed">
    <parent link="b"/><child link="eye"/><origin xyz="0.2 0 0" rpy="0 0 0"/>
  </joint>
</robot>
"""


def skew_to_vector(W: np.ndarray) -> np.ndarray:
    return np.array([W[2, 1], W[0, 2], W[1, 0]])


def se3_log(T: np.ndarray) -> np.ndarray:
    """The twist (v, ω) with exp(twist^) = T, for rotations well below π."""
    R, p = T[:3, :3], T[:3, 3]
    s = 0.5 * skew_to_vector(R - R.T)  # sin θ · axis
    theta = math.atan2(float(np.linalg.norm(s)), 0.5 * (np.trace(R) - 1.0))
    w = s if theta < 1e-12 else s * (theta / math.sin(theta))
    W = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if theta < 1e-4:
        coefficient = 1.0 / 12.0 + theta * theta / 720.0
    else:
        coefficient = (1.0 - theta * math.sin(theta) / (2.0 * (1.0 - math.cos(theta)))) / (theta * theta)
    V_inverse = np.eye(3) - 0.5 * W + coefficient * (W @ W)
    return np.concatenate((V_inverse @ p, w))


def jacobian_by_differences(robot: Robot, q: np.ndarray, h: float = 1e-5) -> np.ndarray:
    """Column i: the central difference of log(T(q)⁻¹ T(q ± h e_i)) / h, a body (LOCAL) twist."""
    T_inverse = np.linalg.inv(robot.camera_pose(q))
    columns = []
    for i in range(robot.n):
        step = np.zeros(robot.n)
        step[i] = h
        plus = se3_log(T_inverse @ robot.camera_pose(q + step))
        minus = se3_log(T_inverse @ robot.camera_pose(q - step))
        columns.append((plus - minus) / (2.0 * h))
    return np.column_stack(columns)


@pytest.fixture
def two_link_path(tmp_path: Path) -> Path:
    path = tmp_path / "two_link.urdf"
    path.write_text(TWO_LINK_URDF)
    return path


# ----------------------------------------------------------------------------- helpers are right


def test_se3_log_inverts_a_known_motion() -> None:
    theta = 0.2
    T = np.eye(4)
    T[:3, :3] = [[math.cos(theta), -math.sin(theta), 0], [math.sin(theta), math.cos(theta), 0], [0, 0, 1]]
    T[:3, 3] = [0.0, 0.0, 0.5]  # a screw along z: v = (0, 0, 0.5), ω = (0, 0, 0.2)
    np.testing.assert_allclose(se3_log(T), [0, 0, 0.5, 0, 0, 0.2], atol=1e-14)


# ----------------------------------------------------------------------------- camera Jacobian


@pytest.mark.parametrize("seed", range(4))
def test_camera_jacobian_matches_differences_of_camera_pose(robot: Robot, seed: int) -> None:
    rng = np.random.default_rng(seed)
    for _ in range(3):
        q = rng.uniform(robot.q_min, robot.q_max)
        J = robot.camera_jacobian(q)
        assert J.shape == (6, 7)
        np.testing.assert_allclose(J, jacobian_by_differences(robot, q), rtol=0, atol=1e-8)


def test_camera_jacobian_at_home_matches_differences(robot: Robot) -> None:
    np.testing.assert_allclose(
        robot.camera_jacobian(robot.home), jacobian_by_differences(robot, np.array(robot.home)), atol=1e-8
    )


def test_last_joint_spins_the_camera_about_its_optical_axis(robot: Robot) -> None:
    J = robot.camera_jacobian(robot.home)
    np.testing.assert_allclose(J[:, 6], [0, 0, 0, 0, 0, 1], atol=1e-12)


def test_camera_kinematics_agrees_with_pose_and_jacobian(robot: Robot) -> None:
    rng = np.random.default_rng(5)
    for _ in range(5):
        q = rng.uniform(robot.q_min, robot.q_max)
        R, t, J = robot.camera_kinematics(q)
        T = robot.camera_pose(q)
        np.testing.assert_allclose(R, T[:3, :3], atol=1e-15)
        np.testing.assert_allclose(t, T[:3, 3], atol=1e-15)
        np.testing.assert_allclose(J, robot.camera_jacobian(q), atol=1e-15)


def test_results_do_not_alias_the_workspace(robot: Robot) -> None:
    R1, t1, J1 = robot.camera_kinematics(robot.home)
    saved = (R1.copy(), t1.copy(), J1.copy())
    T1 = robot.camera_pose(robot.home)
    T1_saved = T1.copy()
    robot.camera_kinematics(np.zeros(7))
    robot.camera_pose(np.zeros(7))
    for later, before in zip((R1, t1, J1, T1), (*saved, T1_saved), strict=True):
        np.testing.assert_array_equal(later, before)


# ----------------------------------------------------------------------------- limits


def test_check_within_limits_names_the_joint(robot: Robot) -> None:
    q = np.array(robot.home)
    q[1] = math.radians(95.0)  # joint 2 is limited to ±94°
    assert not robot.within_limits(q)
    assert robot.within_limits(q, tol=math.radians(1.5))
    with pytest.raises(JointLimitError, match="joint2") as info:
        robot.check_within_limits(q)
    assert "joint1" not in str(info.value)
    assert isinstance(info.value, ValueError)
    assert isinstance(info.value, QpservoError)


def test_check_within_limits_lists_every_joint_outside(robot: Robot) -> None:
    q = np.array(robot.home)
    q[0] = -4.0
    q[5] = 3.0
    with pytest.raises(JointLimitError, match=r"joint1=.*joint6=") as info:
        robot.check_within_limits(q, name="q_start")
    assert str(info.value).startswith("q_start")


def test_check_within_limits_returns_the_checked_configuration(robot: Robot) -> None:
    out = robot.check_within_limits(list(robot.home))
    assert out.dtype == np.float64
    np.testing.assert_array_equal(out, robot.home)
    # On the limit is within.
    robot.check_within_limits(robot.q_max)
    robot.check_within_limits(robot.q_min)


@pytest.mark.parametrize("q", [np.zeros(6), np.zeros(8), np.zeros((7, 1))])
def test_configuration_of_the_wrong_shape_is_rejected(robot: Robot, q: np.ndarray) -> None:
    with pytest.raises(ShapeError, match=r"q: expected shape \(7,\)"):
        robot.camera_pose(q)


def test_non_finite_configuration_is_rejected(robot: Robot) -> None:
    q = np.array(robot.home)
    q[3] = np.nan
    with pytest.raises(NonFiniteError, match="q"):
        robot.camera_jacobian(q)


def test_home_and_limits_are_read_only(robot: Robot) -> None:
    with pytest.raises(ValueError, match="read-only"):
        robot.home[0] = 1.0
    with pytest.raises(ValueError, match="read-only"):
        robot.q_max[0] = 1.0


def test_joint_limits_validation() -> None:
    ones = np.ones(2)
    with pytest.raises(RangeError, match="q_min, q_max"):
        JointLimits(q_min=ones, q_max=-ones, v_max=ones, a_max=ones)
    with pytest.raises(RangeError, match="v_max"):
        JointLimits(q_min=-ones, q_max=ones, v_max=np.array([1.0, 0.0]), a_max=ones)
    with pytest.raises(RangeError, match="a_max"):
        JointLimits(q_min=-ones, q_max=ones, v_max=ones, a_max=np.array([1.0, -1.0]))
    with pytest.raises(ShapeError, match="v_max"):
        JointLimits(q_min=-ones, q_max=ones, v_max=np.ones(3), a_max=ones)
    with pytest.raises(NonFiniteError, match="q_min"):  # NaN is a value, not a shape
        JointLimits(q_min=np.array([np.nan, -1.0]), q_max=ones, v_max=ones, a_max=ones)
    limits = JointLimits(q_min=-ones, q_max=ones, v_max=ones, a_max=np.full(2, np.inf))
    assert limits.n == 2


# ----------------------------------------------------------------------------- loading


def test_from_urdf_with_an_unknown_camera_frame_lists_the_frames() -> None:
    with (
        as_file(files("qpservo") / "data" / "pa10.urdf") as path,
        pytest.raises(ShapeError, match="camera_frame") as info,
    ):
        Robot.from_urdf(path, camera_frame="no_such_frame")
    message = str(info.value)
    assert "'no_such_frame'" in message
    for frame in ("camera", "camera_sim", "link7", "tool"):
        assert f"'{frame}'" in message


def test_from_urdf_with_a_missing_file(tmp_path: Path) -> None:
    missing = tmp_path / "nowhere.urdf"
    with pytest.raises(FileNotFoundError, match=r"nowhere\.urdf"):
        Robot.from_urdf(missing, camera_frame="camera")


def test_from_urdf_reads_limits_and_defaults_home_to_the_middle(two_link_path: Path) -> None:
    robot = Robot.from_urdf(two_link_path, camera_frame="eye")
    assert robot.n == 2
    assert robot.name == "two_link"
    assert robot.joint_names == ("j1", "j2")
    np.testing.assert_array_equal(robot.q_min, [-1.0, -0.5])
    np.testing.assert_array_equal(robot.q_max, [2.0, 0.5])
    np.testing.assert_array_equal(robot.v_max, [1.5, 2.5])
    assert np.isinf(robot.a_max).all()
    np.testing.assert_array_equal(robot.home, [0.5, 0.0])
    # The eye is 0.3 + 0.2 m along x of the base at q = 0, 0.1 m up.
    np.testing.assert_allclose(robot.camera_pose(np.zeros(2))[:3, 3], [0.5, 0.0, 0.1], atol=1e-15)


def test_from_urdf_overrides(two_link_path: Path) -> None:
    robot = Robot.from_urdf(
        two_link_path,
        camera_frame="eye",
        home=[0.1, 0.2],
        velocity_limits=[3.0, 4.0],
        acceleration_limits=[5.0, 6.0],
        position_limits=([-0.2, -0.3], [0.2, 0.3]),
        name="arm",
    )
    assert robot.name == "arm"
    np.testing.assert_array_equal(robot.home, [0.1, 0.2])
    np.testing.assert_array_equal(robot.v_max, [3.0, 4.0])
    np.testing.assert_array_equal(robot.a_max, [5.0, 6.0])
    np.testing.assert_array_equal(robot.q_min, [-0.2, -0.3])
    np.testing.assert_array_equal(robot.q_max, [0.2, 0.3])
    with pytest.raises(ShapeError, match="velocity_limits"):
        Robot.from_urdf(two_link_path, camera_frame="eye", velocity_limits=[1.0, 2.0, 3.0])
    with pytest.raises(ShapeError, match="home"):
        Robot.from_urdf(two_link_path, camera_frame="eye", home=[0.0])


def test_frame_pose_of_an_unknown_frame(robot: Robot) -> None:
    with pytest.raises(ShapeError, match="frame"):
        robot.frame_pose(robot.home, "no_such_frame")


def test_repr_names_the_robot(robot: Robot) -> None:
    assert repr(robot) == "Robot('PA10', n=7, camera_frame='camera')"


def test_difference_and_the_limit_checks_name_their_bad_arguments() -> None:
    from qpservo.models import pa10

    robot = pa10()
    q = np.array(robot.home)
    with pytest.raises(NonFiniteError, match="q1"):
        robot.difference(q, np.full(7, np.nan))  # was NaN out, without a word
    with pytest.raises(ShapeError, match="q1"):
        robot.difference(q, np.zeros(3))
    with pytest.raises(ShapeError, match="q0"):
        robot.difference("abc", q)
    for check in (robot.within_limits, robot.check_within_limits):
        with pytest.raises(ShapeError, match="tol"):
            check(q, tol=None)  # type: ignore[arg-type]
        with pytest.raises(RangeError, match="tol"):
            check(q, tol=-1.0)


CONTINUOUS_URDF = """<?xml version="1.0"?>
<robot name="spin">
  <link name="base"/><link name="l1"/><link name="cam"/>
  <joint name="j1" type="continuous"><parent link="base"/><child link="l1"/><axis xyz="0 0 1"/>
    <!-- <limit effort="1"/> a commented-out limit without a velocity -->
    <limit velocity="1" effort="1"/></joint>
  <joint name="cj" type="fixed"><parent link="l1"/><child link="cam"/><origin xyz="0.1 0 0"/></joint>
</robot>
"""


def test_a_continuous_joint_is_at_home_at_its_neutral_and_comments_are_not_read(tmp_path: Path) -> None:
    import pinocchio as pin

    path = tmp_path / "spin.urdf"
    path.write_text(CONTINUOUS_URDF)  # its commented-out limit once read as one without a velocity
    robot = Robot.from_urdf(path, camera_frame="cam")
    np.testing.assert_array_equal(robot.home, pin.neutral(robot.model))  # (cos, sin) = (1, 0), not (0, 0)
    R = robot.camera_pose(robot.home)[:3, :3]
    assert np.linalg.det(R) == pytest.approx(1.0)
    with pytest.raises(ShapeError, match="tool_frame"):
        Robot.from_urdf(path, camera_frame="cam", tool_frame="")
    with pytest.raises(ShapeError, match="tool_frame"):
        Robot.from_urdf(path, camera_frame="cam", tool_frame=3)  # type: ignore[arg-type]
    with pytest.raises(ShapeError, match="position_limits"):
        Robot.from_urdf(path, camera_frame="cam", position_limits=5)  # type: ignore[arg-type]


def test_assigning_limits_updates_the_margins_a_step_is_bounded_by() -> None:
    """Review defect: ``robot.limits = ...`` changed ``q_min``/``q_max`` but not the position
    margins every `PositionLimit` and the predictive step read (kept from the constructor), so steps
    were bounded by the old limits."""
    import dataclasses

    from qpservo.models import pa10

    robot = pa10()
    old = robot.limits
    tight = dataclasses.replace(old, q_max=np.minimum(old.q_max, robot.home + 0.01))
    robot.limits = tight
    assert robot.limits is tight
    built = Robot(robot.model, camera_frame=robot.camera_frame, limits=tight, home=robot.home)
    q = robot.home.copy()
    for a, b in zip(robot.position_margins(q), built.position_margins(q), strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_allclose(robot.position_margins(q)[1], 0.01)
    # Refused, and the robot left as it was: a shape that does not fit, not JointLimits, or limits
    # that leave the home configuration outside.
    with pytest.raises(ShapeError, match="limits"):
        robot.limits = JointLimits(q_min=old.q_min[:3], q_max=old.q_max[:3], v_max=old.v_max[:3], a_max=old.a_max[:3])
    with pytest.raises(ShapeError, match="limits"):
        robot.limits = (old.q_min, old.q_max)  # type: ignore[assignment]
    with pytest.raises(JointLimitError, match="home"):
        robot.limits = dataclasses.replace(old, q_max=robot.home - 0.1)
    assert robot.limits is tight
    np.testing.assert_allclose(robot.position_margins(q)[1], 0.01)


def test_assigning_home_checks_it() -> None:
    from qpservo.models import pa10

    robot = pa10()
    q = robot.home + 0.05
    robot.home = q
    np.testing.assert_array_equal(robot.home, q)
    assert not robot.home.flags.writeable
    with pytest.raises(JointLimitError, match="home"):
        robot.home = robot.q_max + 1.0
    with pytest.raises(ShapeError, match="home"):
        robot.home = q[:3]
    np.testing.assert_array_equal(robot.home, q)


@pytest.mark.parametrize("name", ["model", "data", "camera_frame", "tool_frame"])
def test_what_the_robot_is_built_on_cannot_be_reassigned(name: str) -> None:
    """The frames' ids and the motion layout are read from these when the robot is built."""
    from qpservo.models import pa10

    robot = pa10()
    with pytest.raises(AttributeError, match=f"{name}: "):
        setattr(robot, name, getattr(robot, name))
