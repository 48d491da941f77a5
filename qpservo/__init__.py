"""qpservo: constrained image-based visual servoing of robot manipulators, with real QP solvers.

The public API is importable from here; heavy optional parts stay in their modules and load on
first use: `qpservo.vision` (OpenCV), `qpservo.analysis` (python-control) and
`qpservo.plotting` (matplotlib).
"""

from __future__ import annotations

from .bounds import Bounds, joint_step_bounds, motion_time
from .camera import Camera
from .controller import ImageServo, ServoStep
from .errors import (
    BoundsError,
    DepthError,
    JointLimitError,
    MarkerNotFound,
    NonFiniteError,
    QpservoError,
    RangeError,
    SequenceFormatError,
    ShapeError,
    SolverError,
    TimingError,
    UnknownBackendError,
)
from .models import pa10, pa10_camera
from .robot import JointLimits, Robot
from .sequences import MARKER_START, SEQUENCE_NAMES, load_sequence, marker_points
from .sim import Measurement, MeasurementSource, ProjectedPoints, simulate
from .solvers import (
    QP,
    DampedLeastSquares,
    PseudoInverse,
    Step,
    StepSolver,
    StepStatus,
    available_backends,
)
from .task import ImageTask, image_task, points_in_camera, report_image_jacobian, task_from_pixels
from .trace import SUMMARY_KEYS, Trace

__version__ = "0.1.0"

__all__ = [
    "MARKER_START",
    "QP",
    "SEQUENCE_NAMES",
    "SUMMARY_KEYS",
    "Bounds",
    "BoundsError",
    "Camera",
    "DampedLeastSquares",
    "DepthError",
    "ImageServo",
    "ImageTask",
    "JointLimitError",
    "JointLimits",
    "MarkerNotFound",
    "Measurement",
    "MeasurementSource",
    "NonFiniteError",
    "ProjectedPoints",
    "PseudoInverse",
    "QpservoError",
    "RangeError",
    "Robot",
    "SequenceFormatError",
    "ServoStep",
    "ShapeError",
    "SolverError",
    "Step",
    "StepSolver",
    "StepStatus",
    "TimingError",
    "Trace",
    "UnknownBackendError",
    "__version__",
    "available_backends",
    "image_task",
    "joint_step_bounds",
    "load_sequence",
    "marker_points",
    "motion_time",
    "pa10",
    "pa10_camera",
    "points_in_camera",
    "report_image_jacobian",
    "simulate",
    "task_from_pixels",
]
