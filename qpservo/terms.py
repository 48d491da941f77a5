"""Objective terms computed every control period: each turns the period's `StepContext` into
``½ dqᵀ P dq + rᵀ dq`` (a `qpservo.solvers.QuadraticTerm`), added to the step QP's objective.

Built-in: `Posture`, a small pull toward a reference configuration. Write your own by subclassing
`Term` and implementing ``compute(context) -> QuadraticTerm``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ._validation import FixedSettings, FloatArray, flag, positive_float
from .errors import NonFiniteError, RangeError, ShapeError
from .limits import StepContext
from .solvers.problem import QuadraticTerm, mean_diagonal

__all__ = ["Posture", "Term", "null_space_basis"]

NULL_SPACE_TOL = 1e-10
"""A singular value of ``Z`` below this × the largest counts as zero (its direction is null)."""


def null_space_basis(Z: FloatArray) -> FloatArray:
    """An orthonormal basis of the null space of ``Z``: the joint motions the image model does not see.

    Parameters
    ----------
    Z
        ``(2N, n)`` image Jacobian [px/rad], finite.

    Returns
    -------
    B : ndarray
        ``(n, k)`` with orthonormal columns, ``Z B ≈ 0``; ``k = n − rank(Z)`` (a singular value below
        `NULL_SPACE_TOL` × the largest counts as zero; all of ``Rⁿ`` for ``Z = 0``).

    Raises
    ------
    ShapeError
        If ``Z`` is not a 2-D array.
    NonFiniteError
        If ``Z`` has NaN or inf.
    """
    Za = np.asarray(Z, dtype=float)
    if Za.ndim != 2:
        raise ShapeError(f"Z: expected a (2N, n) image Jacobian [px/rad], got shape {Za.shape}")
    if not np.isfinite(Za).all():
        raise NonFiniteError("Z: expected a finite image Jacobian [px/rad]")
    n = Za.shape[1]
    if Za.shape[0] == 0:
        return np.eye(n)
    big = float(np.abs(Za).max())
    if big > 1e150:  # the SVD's singular values would overflow: the null space does not change with scale
        Za = Za / big
    _, s, Vt = np.linalg.svd(Za, full_matrices=True)
    rank = int((s > NULL_SPACE_TOL * s[0]).sum()) if s.size and s[0] > 0.0 else 0
    return np.ascontiguousarray(Vt[rank:].T)


class Term(FixedSettings):
    """Base of the objective terms: ``compute(context) -> QuadraticTerm`` each period.

    `check` validates a term against the robot once, when a servo is built. A user's term's output is
    checked every period (shapes, finite values, a positive semi-definite weight); the built-in
    terms are trusted (``trusted = True``).
    """

    name: str = "term"
    trusted: bool = False

    def check(self, robot: Any, camera: Any) -> None:
        """Raise a typed error if this term cannot be used with ``robot`` and ``camera``.

        Parameters
        ----------
        robot
            The servo's robot.
        camera
            The servo's camera.
        """

    def compute(self, context: StepContext) -> QuadraticTerm:
        """The term for this period.

        Parameters
        ----------
        context
            The period's context (``context.Z`` is the image Jacobian).

        Returns
        -------
        QuadraticTerm
        """
        raise NotImplementedError


class Posture(Term):
    """A pull toward a reference configuration, in the task's null space.

    ``½ w ‖N (dq − g (q_ref − q))‖²`` with ``N = I − Z⁺Z`` the projector onto the null space of ``Z``
    (the arm's redundancy: the joint motions the image model does not see) and ``w = weight`` × the
    mean diagonal of ``ZᵀZ`` (so the weight means the same on every robot and camera). The image task
    keeps every direction it sees; the posture decides the others. Each period it asks for the
    fraction ``g`` of the way to ``q_ref``. With ``null_space=False`` the pull is the plain
    ``½ w ‖dq − g (q_ref − q)‖²``: a ridge, which also damps the task's weakest directions.

    What it costs in tracking (``weight = 1e-4``, ``gain = 0.1``; the 216 runs of the default
    comparison sweep, qp-daqp, against no term: ``python -m benchmarks.posture``): the largest error
    after step 0 changes by 0.009 px in the median run, by 0.1 px or more in 59 runs (34 of the 108
    one-point runs, 25 of the 108 three-point runs) and by up to 8.4 px (fast, 1 point, ΔT = 5 ms);
    no limit is broken and no step lost. The pull does not
    trade image error within a period; what changes is the path: the null-space motion takes a
    share of the velocity budget, and with one point (a 5-D null space) it moves the camera along
    what the point does not see (its depth, the roll about its ray), so every later ``Z`` differs.
    It scales with ``gain`` (0.01: 25 runs of 216 at 0.1 px or more, up to 2.2 px). With
    ``null_space=False`` the median change is 0.25 px and 142 runs change by 0.1 px or more, every
    three-point run among them (median 2.1 px, up to 5.5 px on slow at ΔT = 1 s: the ridge damps the
    weakest direction of a nearly singular ``Z``).

    Parameters
    ----------
    weight
        Relative weight, > 0 (default 1e-4).
    q_ref
        ``(nq,)`` reference configuration [rad]; None: the robot's home, read when the servo is built.
    gain
        ``g``, the fraction of the way to ``q_ref`` asked for in one period, in (0, 1].
    null_space
        Project the pull onto the null space of ``Z`` (default), or use it whole (a ridge).
    """

    name = "posture"
    trusted = True

    _settings = ("weight", "gain", "null_space")

    def __init__(
        self, weight: float = 1e-4, *, q_ref: ArrayLike | None = None, gain: float = 0.1, null_space: bool = True
    ) -> None:
        self.weight = positive_float(weight, "weight", what="a relative weight")
        g = positive_float(gain, "gain", what="a fraction of the way per period")
        if g > 1.0:
            raise RangeError(f"gain: expected a fraction of the way to q_ref per period in (0, 1], got {g}")
        self.gain = g
        self.null_space = flag(null_space, "null_space")
        self._given = q_ref
        self.q_ref: FloatArray | None = None
        self._read: tuple[Any, Any, Any] | None = None  # the robot, home and limits q_ref was read for

    def check(self, robot: Any, camera: Any) -> None:
        """Read ``q_ref`` (default the robot's home) and check it is within the position limits.

        Parameters
        ----------
        robot
            The servo's robot (`qpservo.Robot`): its home and position limits.
        camera
            The servo's camera (not used).

        Raises
        ------
        ShapeError, NonFiniteError
            If ``q_ref`` is not a finite ``(nq,)`` configuration.
        JointLimitError
            If ``q_ref`` is outside the position limits, naming the joints.
        """
        q = robot.home if self._given is None else self._given
        self.q_ref = robot.check_within_limits(q, name="q_ref").copy()
        self._read = (robot, robot.home, robot.limits)

    def compute(self, context: StepContext) -> QuadraticTerm:
        """``P = w N``, ``r = −w g N (q_ref − q)`` (``N = I`` with ``null_space=False`` or no ``Z``).

        Reads ``q_ref`` first (`check`) if the servo has not, or if the robot, its home or its limits
        are not those it was read for.

        Parameters
        ----------
        context
            The period's context (uses ``q``, ``Z`` for the null space and the weight's scale, and
            the robot).

        Returns
        -------
        term : QuadraticTerm
            ``P``: ``(n, n)`` the weight on the null space of ``Z`` [px²/rad²] (``weight`` × the mean
            diagonal of ``ZᵀZ``), or ``(n,)`` the diagonal weight with ``null_space=False`` or on a
            period without ``Z`` (then ``weight`` alone); ``r``: ``(n,)`` [px²/rad].
        """
        robot = context.robot
        read = self._read
        if read is None or read[0] is not robot or read[1] is not robot.home or read[2] is not robot.limits:
            # First use, another robot (a term shared by two servos), or a new home or new limits.
            self.check(robot, context.camera)
        assert self.q_ref is not None
        Z = context.Z
        error = robot.difference(context.q, self.q_ref)
        if Z is None:
            return QuadraticTerm(np.full(error.shape[0], self.weight), (-self.weight * self.gain) * error)
        w = self.weight * mean_diagonal(Z)
        if not self.null_space:
            return QuadraticTerm(np.full(error.shape[0], w), (-w * self.gain) * error)
        B = null_space_basis(Z)
        N = B.dot(B.T)
        return QuadraticTerm(w * N, (-w * self.gain) * N.dot(error))

    def __repr__(self) -> str:
        return f"Posture(weight={self.weight!r}, gain={self.gain!r}, null_space={self.null_space!r})"
