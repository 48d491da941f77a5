"""The bad-input catalogue: every public entry point raises its typed error, naming the argument."""

from __future__ import annotations

import inspect
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest

import qpservo.errors as errors_module
from qpservo.bounds import Bounds, joint_step_bounds
from qpservo.camera import Camera
from qpservo.errors import (
    BoundsError,
    DepthError,
    JointLimitError,
    MarkerNotFound,
    MissingFileError,
    ModelError,
    NonFiniteError,
    QpservoError,
    RangeError,
    SequenceFormatError,
    ShapeError,
    SolverError,
    TimingError,
    UnknownBackendError,
)
from qpservo.models import pa10, pa10_camera
from qpservo.solvers import QP, DampedLeastSquares, PseudoInverse, available_backends
from qpservo.task import image_task, points_in_camera, report_image_jacobian, task_from_pixels

ROBOT = pa10()
CAMERA = pa10_camera()
HOME = np.array(ROBOT.home)
CAMERA_POSE = ROBOT.camera_pose(HOME)
POINTS_CAMERA = np.array([[0.0, 0.0, 0.5], [0.1, 0.0, 0.5], [0.0, 0.1, 0.5]])
POINTS_WORLD = POINTS_CAMERA @ CAMERA_POSE[:3, :3].T + CAMERA_POSE[:3, 3]
PIXELS, DEPTHS = CAMERA.project(POINTS_CAMERA)
J_CAM = ROBOT.camera_jacobian(HOME)
Z = np.random.default_rng(0).normal(size=(6, 7)) * 1e3
DU = np.full(6, 10.0)
BOUNDS = Bounds(np.full(7, -0.01), np.full(7, 0.01))


def with_value(array: np.ndarray, index: tuple[int, ...], value: float) -> np.ndarray:
    out = np.array(array, dtype=float)
    out[index] = value
    return out


@dataclass(frozen=True)
class BadCall:
    call: Callable[[], Any]
    error: type[Exception]
    names: str  # a regex the message must match, naming the argument


SOLVERS: dict[str, Callable[[], Any]] = {
    "pinv": PseudoInverse,
    "dls": lambda: DampedLeastSquares(1.0),
    "qp": lambda: QP("daqp"),
}

CATALOGUE: dict[str, BadCall] = {
    # camera
    "project: points (N, 2)": BadCall(lambda: CAMERA.project(np.ones((3, 2))), ShapeError, r"^points: .*\(N, 3\)"),
    "project: points 1-D": BadCall(lambda: CAMERA.project(np.ones(3)), ShapeError, r"^points"),
    "project: points NaN": BadCall(
        lambda: CAMERA.project(with_value(POINTS_CAMERA, (1, 0), np.nan)), NonFiniteError, r"^points"
    ),
    "project: points inf": BadCall(
        lambda: CAMERA.project(with_value(POINTS_CAMERA, (1, 2), np.inf)), NonFiniteError, r"^points"
    ),
    "project: behind": BadCall(
        lambda: CAMERA.project(with_value(POINTS_CAMERA, (2, 2), -0.5)), DepthError, r"^points.*\[2\]"
    ),
    "project: not numbers": BadCall(lambda: CAMERA.project([["a", "b", "c"]]), ShapeError, r"^points"),
    "visible: points (N, 2)": BadCall(lambda: CAMERA.visible(np.ones((3, 2))), ShapeError, r"^points"),
    "in_image: pixels (N, 3)": BadCall(lambda: CAMERA.in_image(np.ones((3, 3))), ShapeError, r"^pixels"),
    "interaction: pixels (N, 3)": BadCall(
        lambda: CAMERA.interaction_matrix(np.ones((3, 3)), 0.5), ShapeError, r"^pixels"
    ),
    "interaction: pixels NaN": BadCall(
        lambda: CAMERA.interaction_matrix(with_value(PIXELS, (0, 1), np.nan), 0.5), NonFiniteError, r"^pixels"
    ),
    "interaction: depth 0": BadCall(lambda: CAMERA.interaction_matrix(PIXELS, 0.0), DepthError, r"^depths"),
    "interaction: depth < 0": BadCall(
        lambda: CAMERA.interaction_matrix(PIXELS, [0.5, -0.5, 0.5]), DepthError, r"^depths"
    ),
    "interaction: depths shape": BadCall(
        lambda: CAMERA.interaction_matrix(PIXELS, [0.5, 0.5]), ShapeError, r"^depths.*\(3,\)"
    ),
    "camera: fx <= 0": BadCall(lambda: Camera(-1.0, 800.0, 512.0, 384.0, 1024, 768), RangeError, r"^fx"),
    "camera: fov": BadCall(lambda: Camera.from_fov(180.0, 1024, 768), RangeError, r"^fov_y_deg"),
    # robot
    "robot: q short": BadCall(lambda: ROBOT.camera_pose(np.zeros(6)), ShapeError, r"^q: .*\(7,\)"),
    "robot: q long": BadCall(lambda: ROBOT.camera_jacobian(np.zeros(8)), ShapeError, r"^q: .*\(7,\)"),
    "robot: q 2-D": BadCall(lambda: ROBOT.camera_kinematics(np.zeros((1, 7))), ShapeError, r"^q"),
    "robot: q NaN": BadCall(lambda: ROBOT.camera_pose(with_value(HOME, (2,), np.nan)), NonFiniteError, r"^q"),
    "robot: q inf": BadCall(lambda: ROBOT.within_limits(with_value(HOME, (2,), np.inf)), NonFiniteError, r"^q"),
    "robot: outside limits": BadCall(
        lambda: ROBOT.check_within_limits(with_value(HOME, (4,), 5.0)), JointLimitError, r"^q.*joint5"
    ),
    "robot: unknown frame": BadCall(lambda: ROBOT.frame_pose(HOME, "nope"), ShapeError, r"^frame"),
    # task
    "image_task: q short": BadCall(lambda: image_task(ROBOT, CAMERA, np.zeros(6), POINTS_WORLD), ShapeError, r"^q"),
    "image_task: q NaN": BadCall(
        lambda: image_task(ROBOT, CAMERA, with_value(HOME, (0,), np.nan), POINTS_WORLD), NonFiniteError, r"^q"
    ),
    "image_task: points (N, 2)": BadCall(
        lambda: image_task(ROBOT, CAMERA, HOME, POINTS_WORLD[:, :2]), ShapeError, r"^points_world"
    ),
    "image_task: points NaN": BadCall(
        lambda: image_task(ROBOT, CAMERA, HOME, with_value(POINTS_WORLD, (0, 0), np.nan)),
        NonFiniteError,
        r"^points_world",
    ),
    "image_task: behind": BadCall(
        lambda: image_task(ROBOT, CAMERA, HOME, 2 * CAMERA_POSE[:3, 3] - POINTS_WORLD), DepthError, r"points"
    ),
    "image_task: depth 0": BadCall(
        lambda: image_task(ROBOT, CAMERA, HOME, POINTS_WORLD, depth=0.0), DepthError, r"^depth"
    ),
    "image_task: depth < 0": BadCall(
        lambda: image_task(ROBOT, CAMERA, HOME, POINTS_WORLD, depth=-0.5), DepthError, r"^depth"
    ),
    "image_task: depth inf": BadCall(
        lambda: image_task(ROBOT, CAMERA, HOME, POINTS_WORLD, depth=float("inf")), NonFiniteError, r"^depth"
    ),
    "points_in_camera: pose (3, 4)": BadCall(
        lambda: points_in_camera(CAMERA_POSE[:3], POINTS_WORLD), ShapeError, r"^camera_pose"
    ),
    "task_from_pixels: J (5, 7)": BadCall(
        lambda: task_from_pixels(CAMERA, J_CAM[:5], PIXELS, DEPTHS), ShapeError, r"^camera_jacobian"
    ),
    "task_from_pixels: J NaN": BadCall(
        lambda: task_from_pixels(CAMERA, with_value(J_CAM, (0, 0), np.nan), PIXELS, DEPTHS),
        NonFiniteError,
        r"^camera_jacobian",
    ),
    "task_from_pixels: pixels (N, 3)": BadCall(
        lambda: task_from_pixels(CAMERA, J_CAM, np.ones((3, 3)), DEPTHS), ShapeError, r"^pixels"
    ),
    "task_from_pixels: depth 0": BadCall(lambda: task_from_pixels(CAMERA, J_CAM, PIXELS, 0.0), DepthError, r"^depths"),
    "task_from_pixels: depths shape": BadCall(
        lambda: task_from_pixels(CAMERA, J_CAM, PIXELS, DEPTHS[:2]), ShapeError, r"^depths"
    ),
    "report: q short": BadCall(
        lambda: report_image_jacobian(ROBOT, CAMERA, np.zeros(6), POINTS_WORLD), ShapeError, r"^q"
    ),
    # bounds
    "bounds: dt == tau": BadCall(lambda: joint_step_bounds(ROBOT, HOME, dt=0.01, tau=0.01), TimingError, r"dt"),
    "bounds: dt < tau": BadCall(lambda: joint_step_bounds(ROBOT, HOME, dt=0.01, tau=0.02), TimingError, r"tau"),
    "bounds: dt 0": BadCall(lambda: joint_step_bounds(ROBOT, HOME, dt=0.0), TimingError, r"^dt"),
    "bounds: tau < 0": BadCall(lambda: joint_step_bounds(ROBOT, HOME, dt=0.01, tau=-1e-3), TimingError, r"^tau"),
    # a bool or a string is not a number (True would read as 1, "0.01" as 0.01)
    "bounds: dt True": BadCall(lambda: joint_step_bounds(ROBOT, HOME, dt=True), ShapeError, r"^dt: .*True"),
    "bounds: dt a string": BadCall(lambda: joint_step_bounds(ROBOT, HOME, dt="0.01"), ShapeError, r"^dt: .*'0.01'"),
    "camera: fx a string": BadCall(lambda: Camera("800", 800.0, 512.0, 384.0, 1024, 768), ShapeError, r"^fx"),
    "qp: regularization True": BadCall(lambda: QP("daqp", regularization=True), ShapeError, r"^regularization"),
    "bounds: dt NaN": BadCall(lambda: joint_step_bounds(ROBOT, HOME, dt=float("nan")), NonFiniteError, r"^dt"),
    "bounds: q short": BadCall(lambda: joint_step_bounds(ROBOT, np.zeros(6), dt=0.01), ShapeError, r"^q"),
    "bounds: lb > ub": BadCall(lambda: Bounds([0.1, 0.0], [0.0, 0.1]), BoundsError, r"^lb, ub"),
    "bounds: lb NaN": BadCall(lambda: Bounds([np.nan, 0.0], [0.1, 0.1]), BoundsError, r"^lb"),
    "bounds: ub NaN": BadCall(lambda: Bounds([0.0, 0.0], [0.1, np.nan]), BoundsError, r"^ub"),
    "bounds: shapes": BadCall(lambda: Bounds([0.0, 0.0], [0.1, 0.1, 0.1]), ShapeError, r"^ub"),
    "bounds: 2-D": BadCall(lambda: Bounds(np.zeros((2, 2)), np.ones((2, 2))), ShapeError, r"^lb"),
    # solver construction
    "QP: unknown backend": BadCall(lambda: QP("no-such-solver"), UnknownBackendError, r"no-such-solver.*daqp"),
    "QP: unknown qpsolvers backend": BadCall(
        lambda: QP("qpsolvers:no-such-solver"), UnknownBackendError, r"qpsolvers:no-such-solver"
    ),
    "QP: backend not a str": BadCall(lambda: QP(3), UnknownBackendError, r"^backend"),  # type: ignore[arg-type]
    "QP: regularization 0": BadCall(lambda: QP("daqp", regularization=0.0), RangeError, r"^regularization"),
    "QP: tolerance < 0": BadCall(lambda: QP("daqp", tolerance=-1.0), RangeError, r"^tolerance"),
    "DLS: damping 0": BadCall(lambda: DampedLeastSquares(0.0), RangeError, r"^damping"),
    "DLS: damping NaN": BadCall(lambda: DampedLeastSquares(float("nan")), NonFiniteError, r"^damping"),
    "pinv: saturation": BadCall(lambda: PseudoInverse("wrap"), RangeError, r"^saturation"),  # type: ignore[arg-type]
}

for _solver_name, _make in SOLVERS.items():
    CATALOGUE |= {
        f"{_solver_name}: Z 1-D": BadCall(lambda m=_make: m().solve(Z[0], DU, BOUNDS), ShapeError, r"^Z"),
        f"{_solver_name}: Z NaN": BadCall(
            lambda m=_make: m().solve(with_value(Z, (1, 1), np.nan), DU, BOUNDS), NonFiniteError, r"^Z"
        ),
        f"{_solver_name}: dU length": BadCall(lambda m=_make: m().solve(Z, DU[:4], BOUNDS), ShapeError, r"^dU.*\(6,\)"),
        f"{_solver_name}: dU inf": BadCall(
            lambda m=_make: m().solve(Z, with_value(DU, (3,), np.inf), BOUNDS), NonFiniteError, r"^dU"
        ),
        f"{_solver_name}: bounds size": BadCall(
            lambda m=_make: m().solve(Z, DU, Bounds(np.full(6, -0.01), np.full(6, 0.01))), BoundsError, r"^bounds.*7"
        ),
        f"{_solver_name}: bounds type": BadCall(
            lambda m=_make: m().solve(Z, DU, (np.full(7, -0.01), np.full(7, 0.01))), ShapeError, r"^bounds"
        ),
    }


@pytest.mark.parametrize("case", list(CATALOGUE))
def test_bad_input_raises_a_typed_error_naming_the_argument(case: str) -> None:
    bad = CATALOGUE[case]
    with pytest.raises(bad.error, match=bad.names) as info:
        bad.call()
    assert type(info.value) is bad.error  # exactly this type, not a sibling
    assert isinstance(info.value, QpservoError)
    assert isinstance(info.value, ValueError)


def test_unknown_backend_message_lists_every_available_backend() -> None:
    with pytest.raises(UnknownBackendError) as info:
        QP("cplex-9000")
    for name in available_backends():
        assert name in str(info.value)


# ----------------------------------------------------------------------------- the hierarchy

ARGUMENT_ERRORS = (
    ShapeError,
    NonFiniteError,
    DepthError,
    TimingError,
    BoundsError,
    JointLimitError,
    UnknownBackendError,
    SequenceFormatError,
    RangeError,
    ModelError,
)


def test_every_error_class_is_listed() -> None:
    defined = {
        obj
        for _, obj in inspect.getmembers(errors_module, inspect.isclass)
        if issubclass(obj, Exception) and obj.__module__ == errors_module.__name__
    }
    assert defined == {QpservoError, SolverError, MarkerNotFound, MissingFileError, *ARGUMENT_ERRORS}
    assert set(errors_module.__all__) == {cls.__name__ for cls in defined}


@pytest.mark.parametrize("error", ARGUMENT_ERRORS)
def test_argument_errors_are_value_errors(error: type[Exception]) -> None:
    assert issubclass(error, QpservoError)
    assert issubclass(error, ValueError)


@pytest.mark.parametrize("error", [SolverError, MarkerNotFound])
def test_runtime_errors_are_not_value_errors(error: type[Exception]) -> None:
    assert issubclass(error, QpservoError)
    assert not issubclass(error, ValueError)


def test_solver_error_carries_the_problem() -> None:
    marker = object()
    error = SolverError("backend failed", problem=marker)
    assert error.problem is marker
    assert str(error) == "backend failed"
    assert SolverError("no problem").problem is None
