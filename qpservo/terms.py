"""Objective terms computed every control period: each turns the period's `StepContext` into
``½ dqᵀ P dq + rᵀ dq`` (a `qpservo.solvers.QuadraticTerm`), added to the step QP's objective.

Built-in: `Posture`, a small pull toward a reference configuration. Write your own by subclassing
`Term` and implementing ``compute(context) -> QuadraticTerm``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ._validation import FloatArray, positive_float
from .errors import RangeError
from .limits import StepContext
from .solvers.problem import QuadraticTerm, mean_diagonal

__all__ = ["Posture", "Term"]


class Term:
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
    """A pull toward a reference configuration, weak enough to act in the task's null space.

    ``½ w ‖dq − g (q_ref − q)‖²`` with ``w = weight`` × the mean diagonal of ``ZᵀZ`` (so the weight
    means the same on every robot and camera): the image task, whose weight is 1, dominates every
    direction it sees, and the posture decides the directions it does not (the null space of ``Z``:
    the arm's redundancy). Each period it asks for the fraction ``g`` of the way to ``q_ref``.

    What it costs in tracking (measured over the 216 runs of the default comparison sweep, qp-daqp,
    ``Posture()`` against no term): the largest error after step 0 changes by 0.25 px in the median
    run, by up to 8.4 px (fast, 1 point, ΔT = 5 ms), and by 0.1 px or more in 142 runs; no limit is
    broken and no step lost. Two effects: the ``w I`` part damps the task's weakest directions (it
    scales with ``weight``), and the null-space motion toward ``q_ref`` takes a share of the velocity
    budget and changes the path, and with it every later ``Z`` (it scales with ``gain``, and hardly
    with ``weight`` once ``weight`` is above the QP's own ridge). Lower ``gain`` (and ``weight``)
    where tracking matters more than posture.

    Parameters
    ----------
    weight
        Relative weight, > 0 (default 1e-4).
    q_ref
        ``(nq,)`` reference configuration [rad]; None: the robot's home, read when the servo is built.
    gain
        ``g``, the fraction of the way to ``q_ref`` asked for in one period, in (0, 1].
    """

    name = "posture"
    trusted = True

    def __init__(self, weight: float = 1e-4, *, q_ref: ArrayLike | None = None, gain: float = 0.1) -> None:
        self.weight = positive_float(weight, "weight", what="a relative weight")
        g = positive_float(gain, "gain", what="a fraction of the way per period")
        if g > 1.0:
            raise RangeError(f"gain: expected a fraction of the way to q_ref per period in (0, 1], got {g}")
        self.gain = g
        self._given = q_ref
        self.q_ref: FloatArray | None = None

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

    def compute(self, context: StepContext) -> QuadraticTerm:
        """``P = w I`` (diagonal), ``r = −w g (q_ref − q)``.

        Reads ``q_ref`` first (`check`) if the servo has not.

        Parameters
        ----------
        context
            The period's context (uses ``q``, ``Z`` for the weight's scale, and the robot).

        Returns
        -------
        term : QuadraticTerm
            ``P``: ``(n,)`` the diagonal weight ``w`` [px²/rad²] (``weight`` × the mean diagonal of
            ``ZᵀZ``, or ``weight`` alone on a period without ``Z``); ``r``: ``(n,)`` [px²/rad].
        """
        if self.q_ref is None:
            self.check(context.robot, context.camera)
        assert self.q_ref is not None
        Z = context.Z
        w = self.weight * (mean_diagonal(Z) if Z is not None else 1.0)
        error = context.robot.difference(context.q, self.q_ref)
        return QuadraticTerm(np.full(error.shape[0], w), (-w * self.gain) * error)

    def __repr__(self) -> str:
        return f"Posture(weight={self.weight!r}, gain={self.gain!r})"
