"""One exception hierarchy for qpservo.

Every error raised on purpose by qpservo derives from `QpservoError`.
Errors about bad arguments also derive from `ValueError`, so code that
already catches ``ValueError`` keeps working.  Each message names the argument
and says what was expected (shape, range, units).
"""

from __future__ import annotations

from typing import Any

__all__ = [
    "BoundsError",
    "DepthError",
    "JointLimitError",
    "MarkerNotFound",
    "MissingFileError",
    "ModelError",
    "NonFiniteError",
    "QpservoError",
    "RangeError",
    "SequenceFormatError",
    "ShapeError",
    "SolverError",
    "TimingError",
    "UnknownBackendError",
]


class QpservoError(Exception):
    """Base class of every error qpservo raises on purpose."""


class ShapeError(QpservoError, ValueError):
    """An array argument has the wrong shape."""


class RangeError(QpservoError, ValueError):
    """A number is outside its allowed range (a gain <= 0, a focal length <= 0), or a choice is not one
    of the allowed names."""


class NonFiniteError(QpservoError, ValueError):
    """An array argument holds NaN or inf."""


class DepthError(QpservoError, ValueError):
    """A depth is not positive, or a point lies behind the camera."""


class TimingError(QpservoError, ValueError):
    """A control period ``dt`` or compute time ``tau`` is out of range (for example dt <= tau)."""


class BoundsError(QpservoError, ValueError):
    """Step bounds are inconsistent (``lb > ub``) or do not match the problem size."""


class JointLimitError(QpservoError, ValueError):
    """A joint configuration lies outside the robot's position limits where that is not allowed."""


class UnknownBackendError(QpservoError, ValueError):
    """A QP backend name is not known or its package is not installed."""


class SequenceFormatError(QpservoError, ValueError):
    """A marker-motion file is malformed; the message names the file and the line."""


class ModelError(QpservoError, ValueError):
    """A robot model cannot be used: Pinocchio cannot read the URDF, or it lacks what qpservo needs
    (a velocity limit on a joint, say); the message says what to pass instead."""


class MissingFileError(QpservoError, FileNotFoundError):
    """A file argument (a URDF, a marker-motion file) names no file; also a ``FileNotFoundError``."""


class SolverError(QpservoError):
    """A QP backend failed; carries the problem it failed on.

    Parameters
    ----------
    message
        What went wrong.
    problem
        The `QPProblem` that failed, for inspection.
    """

    def __init__(self, message: str, *, problem: Any = None) -> None:
        super().__init__(message)
        self.problem = problem


class MarkerNotFound(QpservoError):
    """The vision detector could not find the marker; the message says why."""
