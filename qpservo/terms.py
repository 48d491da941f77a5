"""Objective terms computed every control period: each turns the period's `StepContext` into
``½ dqᵀ P dq + rᵀ dq`` (a `qpservo.solvers.QuadraticTerm`), added to the step QP's objective.

Built-in: `Posture`, a pull toward a reference configuration below the image task in priority.
Write your own by subclassing `Term` and implementing ``compute(context) -> QuadraticTerm``.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ._validation import FixedSettings, FloatArray, positive_float
from .errors import NonFiniteError, RangeError, ShapeError
from .limits import StepContext
from .solvers.problem import QuadraticTerm, mean_diagonal

__all__ = ["POSTURE_SPACES", "Posture", "Term", "null_space_basis"]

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


POSTURE_SPACES = ("arm", "task", "joint")
"""The spaces a `Posture` pulls in (its ``space``): the arm's self-motion, the null space of ``Z``, all joints."""


class Posture(Term):
    """A pull toward a reference configuration, below the image task in priority.

    ``½ w ‖dq − g N (q_ref − q)‖²``: a ridge of weight ``w = weight`` × the mean diagonal of
    ``ZᵀZ`` (so that the weight means the same on every robot and camera) toward a reference step,
    the fraction ``g = 1 − exp(−rate ΔT)`` of the way to ``q_ref`` projected by ``N``:

    - ``space="arm"`` (default): ``N`` projects onto the null space of the camera Jacobian ``J``,
      the arm's self-motion. The camera does not move for the posture's sake (to first order), so
      the image does not either, with any number of points. A 7-joint arm has one such direction;
      an arm with six joints or fewer has none (the term is then a ridge toward the step 0).
    - ``space="task"``: the null space of ``Z``, everything the image model does not see. With one
      point that includes moving the camera along the point's ray (changing its depth) and rolling
      about it, which changes how later pixel errors respond.
    - ``space="joint"``: no projection, the whole pull.

    The weight is a priority, not a strength. At the default 1e-9 the term decides what the task
    leaves free in a `qpservo.solvers.QP` step (it is 1e4 × that QP's own regularisation, so it, not
    the minimum norm, chooses the free directions; the pull realised is ``w / (w + ρ)`` of the
    reference, 0.9999) and trades almost no image error for it: being a ridge, it shrinks the step
    along a direction of ``Z`` with singular value σ by the factor ``σ² / (σ² + w)``, a relative
    1e-9 for a direction as strong as the average and more only where ``Z`` is nearly singular. The
    pull's strength is ``rate``. A larger weight lets the posture trade image error for its pull on
    the periods where the box binds (at 1e-6, 52 of the sweep's 216 runs change their largest or
    RMS error by 0.1 px or more). With no pull (``rate`` → 0) the reference step is 0, as the
    least-norm step's is, and the term leaves the step as it was but for that shrink (a projector
    ``w N`` as the weight instead would prefer the least motion in ``N``, another step where the
    box binds: 3 runs of the sweep changed by 0.1 px or more with no pull at all, at ddd90e6).

    With `qpservo.solvers.Predictive` the term weighs on the applied step against a plan whose
    cost is summed over the horizon, and the planner's own ridge on its step changes (its
    ``regularization`` × its Hessian's mean diagonal) outweighs the default weight: in
    docs/tuning.md's example the arm is still 0.10 of its 0.21 rad from home after 5 s (0.001 with
    `QP`). A weight of 1e-7 brings it home, but then 7 of the 12 acceleration runs change by 0.1 px
    or more, by up to 64 px (fast, 1 point, 20 ms).

    The arm's space is the null space of the period's camera Jacobian, the one the servo formed ``Z``
    with (``StepContext.jacobian``: the robot model's, or the one given to
    `qpservo.ImageServo.step`); a context without one takes the model's at ``q``.

    What it costs in tracking (the defaults; the 216 runs of the default comparison sweep, qp-daqp,
    against no term: ``python -m benchmarks.posture``): the largest error after step 0 changes by
    under 0.001 px in the median run; in 2 runs the largest or the RMS error changes by 0.1 px or
    more, by up to 0.28 px (fast, 3 points, ΔT = 20 ms); no limit is broken and no step lost.
    Within a period the image step is nearly the same (to 1e-6 px on the one-point problems of the
    tests; the shrink above otherwise); what changes is the path: the arm's configuration differs,
    and with it the later ``Z`` and the periods where the box binds (that run moves by 0.4 px at
    some step when its start moves by 1e-5 rad along joint 1). With ``space="task"`` or
    ``"joint"`` 22 runs change by 0.1 px or more, by up to 0.99 px (fast, 1 point, 5 ms): with one
    point the pull moves the camera along the point's ray. With the acceleration limits the
    self-motion takes part of the acceleration box: on the 12 acceleration runs (``--controllers
    qp-daqp-acc,mpc-daqp-acc --sequences medium,fast --dt 0.05,0.02,0.01``) 2 and 3 runs change by
    0.1 px or more, by up to 0.59 px (``qp-daqp-acc``, medium, 3 points, 20 ms; the
    ``mpc-daqp-acc`` figure is of the weak pull above).

    Parameters
    ----------
    weight
        Relative weight (the priority against the image task), > 0 (default 1e-9).
    q_ref
        ``(nq,)`` reference configuration [rad]; None: the robot's home, read when the servo is built.
    rate
        How fast the pull closes the gap to ``q_ref`` [1/s], > 0: each period asks for the fraction
        ``1 − exp(−rate ΔT)`` of the way (a first-order approach with time constant ``1/rate``, the
        same at every ΔT). Default 1.
    space
        ``"arm"`` (default), ``"task"`` or ``"joint"``: where the pull acts (above).
    """

    name = "posture"
    trusted = True

    _settings = ("weight", "rate", "space")

    def __init__(
        self, weight: float = 1e-9, *, q_ref: ArrayLike | None = None, rate: float = 1.0, space: str = "arm"
    ) -> None:
        self.weight = positive_float(weight, "weight", what="a relative weight")
        self.rate = positive_float(rate, "rate", what="a rate", units="1/s")
        if not isinstance(space, str) or space not in POSTURE_SPACES:
            raise RangeError(f"space: expected one of {POSTURE_SPACES}, got {space!r}")
        self.space = space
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

    def reference_step(self, context: StepContext) -> FloatArray:
        """The step the term pulls toward, ``g N (q_ref − q)`` [rad], ``(n,)``.

        Reads ``q_ref`` first (`check`) if the servo has not, or if the robot, its home or its limits
        are not those it was read for.

        Parameters
        ----------
        context
            The period's context (uses ``q``, ``dt``, the robot, its camera Jacobian with
            ``space="arm"`` and ``Z`` with ``space="task"``).

        Returns
        -------
        ndarray
            ``(n,)`` [rad]; with ``space="task"`` and no ``Z`` (a period without a measurement), the
            whole pull.
        """
        robot = context.robot
        read = self._read
        if read is None or read[0] is not robot or read[1] is not robot.home or read[2] is not robot.limits:
            # First use, another robot (a term shared by two servos), or a new home or new limits.
            self.check(robot, context.camera)
        assert self.q_ref is not None
        error = robot.difference(context.q, self.q_ref)
        error *= -math.expm1(-self.rate * context.dt)
        if self.space == "joint":
            return error
        if self.space == "arm":
            J = context.jacobian
            B = null_space_basis(robot.camera_jacobian(context.q) if J is None else J)
        elif context.Z is not None:
            B = null_space_basis(context.Z)
        else:
            return error
        return B.dot(B.T.dot(error))

    def compute(self, context: StepContext) -> QuadraticTerm:
        """``P = w I`` (as its diagonal), ``r = −w`` × `reference_step`.

        Parameters
        ----------
        context
            The period's context (uses ``q``, ``dt``, ``Z`` for the weight's scale, and the robot).

        Returns
        -------
        term : QuadraticTerm
            ``P``: ``(n,)`` the diagonal weight [px²/rad²] (``weight`` × the mean diagonal of
            ``ZᵀZ``, or ``weight`` alone on a period without ``Z``); ``r``: ``(n,)`` [px²/rad].
        """
        reference = self.reference_step(context)
        Z = context.Z
        w = self.weight if Z is None else self.weight * mean_diagonal(Z)
        return QuadraticTerm(np.full(reference.shape[0], w), -w * reference)

    def __repr__(self) -> str:
        return f"Posture(weight={self.weight!r}, rate={self.rate!r}, space={self.space!r})"
