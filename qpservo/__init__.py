"""qpservo: constrained image-based visual servoing of robot manipulators, with real QP solvers.

The public API is importable from here; heavy optional parts stay in their modules and load on
first use: `qpservo.vision` (OpenCV), `qpservo.analysis` (python-control) and
`qpservo.plotting` (matplotlib).
"""

from __future__ import annotations

from .bounds import Bounds, joint_step_bounds, motion_time
from .camera import Camera
from .controller import DEFAULT_LIMITS, ImageServo, ServoStep
from .errors import (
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
from .estimation import ConstantVelocityKalman, DepthEstimator, FiniteDifference, TargetMotionEstimate
from .limits import (
    AccelerationLimit,
    Constraint,
    FieldOfView,
    JointDamper,
    Limit,
    PositionLimit,
    StepContext,
    VelocityLimit,
    make_context,
)
from .measurement import Measurement, MeasurementSource, ProjectedPoints
from .models import free_camera, pa10, pa10_camera, panda, panda_camera
from .robot import JointLimits, Robot
from .sequences import MARKER_START, SEQUENCE_NAMES, load_sequence, marker_points
from .sim import simulate
from .solvers import (
    QP,
    DampedLeastSquares,
    LinearInequality,
    Predictive,
    PseudoInverse,
    QuadraticTerm,
    Step,
    StepSolver,
    StepStatus,
    available_backends,
)
from .task import ImageTask, image_task, points_in_camera, report_image_jacobian, task_from_pixels
from .terms import Posture, Term
from .trace import SUMMARY_KEYS, Trace

__version__ = "0.2.0"

__all__ = [
    "DEFAULT_LIMITS",
    "MARKER_START",
    "QP",
    "SEQUENCE_NAMES",
    "SUMMARY_KEYS",
    "AccelerationLimit",
    "Bounds",
    "BoundsError",
    "Camera",
    "ConstantVelocityKalman",
    "Constraint",
    "DampedLeastSquares",
    "DepthError",
    "DepthEstimator",
    "FieldOfView",
    "FiniteDifference",
    "ImageServo",
    "ImageTask",
    "JointDamper",
    "JointLimitError",
    "JointLimits",
    "Limit",
    "LinearInequality",
    "MarkerNotFound",
    "Measurement",
    "MeasurementSource",
    "MissingFileError",
    "ModelError",
    "NonFiniteError",
    "PositionLimit",
    "Posture",
    "Predictive",
    "ProjectedPoints",
    "PseudoInverse",
    "QpservoError",
    "QuadraticTerm",
    "RangeError",
    "Robot",
    "SequenceFormatError",
    "ServoStep",
    "ShapeError",
    "SolverError",
    "Step",
    "StepContext",
    "StepSolver",
    "StepStatus",
    "TargetMotionEstimate",
    "Term",
    "TimingError",
    "Trace",
    "UnknownBackendError",
    "VelocityLimit",
    "__version__",
    "available_backends",
    "free_camera",
    "image_task",
    "joint_step_bounds",
    "load_sequence",
    "make_context",
    "marker_points",
    "motion_time",
    "pa10",
    "pa10_camera",
    "panda",
    "panda_camera",
    "points_in_camera",
    "report_image_jacobian",
    "simulate",
    "task_from_pixels",
]
