"""One control period of an image-based servo, for use in your own control loop.

``ImageServo.step(q, pixels, dt=..., tau=...)`` forms the pixel error and the image Jacobian
``Z = L · J_cam`` (`qpservo.task.task_matrix`), builds the period's `StepContext`, asks each limit
for its box and rows and each term for its objective (`qpservo.limits`, `qpservo.terms`), and asks
the solver for ``dq``. The solver is kept between periods, so QP backends stay warm, and the servo
remembers the velocity it commanded (for acceleration limits). Arguments are checked here, once;
inside, the arrays the servo built flow to the limits and the solver unchecked.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any, Literal, NamedTuple, cast

import numpy as np
from numpy.typing import ArrayLike

from ._validation import (
    FloatArray,
    as_finite_float,
    as_float_array,
    fixed_attribute,
    matrix_fast,
    positive_float,
    vector_fast,
)
from .bounds import MIN_SPAN, Bounds, motion_time
from .camera import Camera, point_interaction
from .errors import DepthError, NonFiniteError, RangeError, ShapeError
from .estimation import DepthEstimator, TargetMotionEstimate
from .limits import Limit, PositionLimit, StepContext, VelocityLimit, bounds_from_limits, check_braking
from .robot import Robot
from .solvers.base import Step, StepSolver, StepStatus, check_deadline, count_active
from .solvers.guard import guard, is_builtin
from .solvers.problem import LinearInequality, QuadraticTerm, check_constraints, check_terms
from .task import Depth, Interaction, check_depth, check_interaction, task_matrix
from .terms import Term

__all__ = ["DEFAULT_LIMITS", "ImageServo", "ServoStep"]

DEFAULT_LIMITS: tuple[Limit, ...] = (VelocityLimit(), PositionLimit())
"""The limits of a servo by default: the 2016 velocity and position box."""

Deadline = float | None | Literal["auto"]

_context = StepContext.trusted


class ServoStep(NamedTuple):
    """What one period produced (every array the caller's own).

    Attributes
    ----------
    step
        The solver's `Step` (``step.dq`` [rad] is the command; ``dq / (dt − tau)`` the velocity).
    Z
        ``(2M, n)`` image Jacobian [px/rad] of the M points servoed on (all N unless some were missed).
    dU
        ``(2M,)`` commanded pixel change ``gain (target − pixels) − feedforward`` [px].
    bounds
        The step bounds used.
    context
        The period's `StepContext` (what the limits and terms saw).
    rows
        The limits' inequality rows ``G dq <= h`` of the period (what the solver was given; the
        baselines ignore them).
    """

    step: Step
    Z: FloatArray
    dU: FloatArray
    bounds: Bounds
    context: StepContext
    rows: tuple[LinearInequality, ...] = ()


def _validated(robot: Robot, camera: Camera, items: Sequence[Any], kind: str) -> tuple[Any, ...]:
    if isinstance(items, (Limit, Term)) or not isinstance(items, (list, tuple)):
        raise ShapeError(f"{kind}: expected a sequence of {kind[:-1]} objects, got {type(items).__name__}")
    for i, item in enumerate(items):
        if not callable(getattr(item, "compute", None)):
            raise ShapeError(f"{kind}[{i}]: expected an object with compute(context), got {item!r}")
        check = getattr(item, "check", None)
        if callable(check):
            check(robot, camera)
    return tuple(items)


class ImageServo:
    """An image-based servo controller: target pixels, a robot, a camera, limits, terms and a solver.

    Parameters
    ----------
    robot
        The robot, with its camera frame.
    camera
        The camera intrinsics.
    solver
        A step solver (``QP("daqp")``, ``PseudoInverse()``, ...), reused every period.
    target
        ``(N, 2)`` target pixels [px] (N >= 1).
    gain
        λ in ``dU = λ (target − pixels)``, > 0.
    depth
        Depth in the interaction matrix: a number [m] for every point, ``"true"`` to use the depths
        given to `step` each period, or ``"estimated"`` to estimate them online from the image motion
        and the camera's own motion (`qpservo.estimation.DepthEstimator`).
    limits
        The limits each period's step must respect (`qpservo.limits`); default velocity and position.
    terms
        Extra objective terms (`qpservo.terms`), e.g. ``(Posture(),)``.
    interaction
        The interaction matrix: ``"current"`` (of the current pixels and depths), ``"desired"`` (of
        the target pixels at ``target_depth``, constant) or ``"mean"`` (the mean of the two), as
        ViSP's ``vpServo`` CURRENT, DESIRED and MEAN.
    target_depth
        The points' depths at the target [m] (a number or ``(N,)``), > 0: required for
        ``"desired"`` and ``"mean"``.
    feedforward
        A target-motion estimate (`qpservo.estimation`): each period the servo feeds it the pixels and
        the image motion its own last step caused, and cancels its prediction of the target's motion
        over the next period.
    depth_estimator
        The estimator of ``depth="estimated"`` (default ``DepthEstimator(initial=0.5)``).

    Raises
    ------
    ShapeError, RangeError, DepthError
        Naming the argument that is wrong (a target of the wrong shape, a limit that does not fit the
        robot or camera, ``interaction="desired"`` without ``target_depth``).

    Notes
    -----
    The robot's limits and the camera's intrinsics are read here: build a new servo after changing
    them (``robot``, ``camera``, ``depth``, ``depth_estimator`` and ``interaction`` cannot be
    reassigned). Assigning
    ``solver``, ``limits``, ``terms``, ``target`` (same shape), ``gain`` or ``feedforward`` takes
    effect at the next period, checked as the constructor checks it.
    """

    def __init__(
        self,
        robot: Robot,
        camera: Camera,
        solver: StepSolver,
        *,
        target: ArrayLike,
        gain: float = 1.0,
        depth: Depth = 0.5,
        limits: Sequence[Limit] = DEFAULT_LIMITS,
        terms: Sequence[Term] = (),
        interaction: Interaction = "current",
        target_depth: float | ArrayLike | None = None,
        feedforward: TargetMotionEstimate | None = None,
        depth_estimator: DepthEstimator | None = None,
    ) -> None:
        if not isinstance(robot, Robot):
            raise ShapeError(f"robot: expected a qpservo.Robot, got {type(robot).__name__}")
        if not isinstance(camera, Camera):
            raise ShapeError(f"camera: expected a qpservo.Camera, got {type(camera).__name__}")
        self._robot = robot
        self._camera = camera
        goal = as_float_array(target, "target", (None, 2), units="[px]").copy()
        if goal.shape[0] == 0:
            raise ShapeError("target: expected at least one point, shape (N, 2) [px] with N >= 1")
        goal.flags.writeable = False
        self._target: FloatArray = goal
        self.solver = solver
        self.gain = gain
        self._estimated_depth = isinstance(depth, str) and depth == "estimated"
        d = None if self._estimated_depth else check_depth(depth)
        self._depth = depth
        self._n = goal.shape[0]
        self._fixed: FloatArray | None = None if d is None else np.full(self._n, d)
        if depth_estimator is not None and not self._estimated_depth:
            raise RangeError('depth_estimator: only used with depth="estimated"')
        self._depth_estimator: DepthEstimator | None = (
            (depth_estimator if depth_estimator is not None else DepthEstimator(0.5)) if self._estimated_depth else None
        )
        self.feedforward = feedforward  # checked, and observation switched on, by the property
        # The last period's pixels (N, 2), camera displacement (6,) and own image motion (N, 2).
        self._previous: tuple[FloatArray, FloatArray, FloatArray] | None = None
        self._observed: tuple[FloatArray, FloatArray] = (np.zeros((0, 2)), np.zeros((6, 0)))
        self._interaction: Interaction = check_interaction(interaction)
        self._desired: FloatArray | None = None
        self._target_depth: FloatArray | None = None
        if self._interaction != "current":
            if target_depth is None:
                raise DepthError(
                    f'target_depth: interaction="{self._interaction}" needs the target\'s depths [m] (a number or (N,))'
                )
            zt = (
                as_float_array(target_depth, "target_depth", (self._n,), units="[m]")
                if isinstance(target_depth, (list, tuple, np.ndarray)) and np.asarray(target_depth, dtype=object).ndim
                else np.full(self._n, as_finite_float(target_depth, "target_depth", units="m"))  # type: ignore[arg-type]
            )
            if not np.isfinite(zt).all() or (zt <= 0.0).any():
                raise DepthError(f"target_depth: expected depths > 0 m, got {np.asarray(zt).tolist()}")
            self._target_depth = zt
            self._desired = camera.interaction_matrix(goal, zt)
        self._limits: tuple[Limit, ...] = ()
        self._terms: tuple[Term, ...] = ()
        self.limits = limits  # checked, sorted by priority, and the trust flag set, by the properties
        self.terms = terms
        self._intrinsics = (camera.fx, camera.fy, camera.cx, camera.cy)
        self._dims = (robot.n, robot.nq)
        self._zero_v = np.zeros(robot.n)
        self._zero_v.flags.writeable = False
        self._v_prev: FloatArray = self._zero_v

    # -- what the servo is built on: fixed (cached in its workspace) -------------------------------
    @property
    def robot(self) -> Robot:
        """The robot; fixed (its dimensions and limits are read when the servo is built)."""
        return self._robot

    @robot.setter
    def robot(self, value: Robot) -> None:
        raise fixed_attribute("robot", self, "servo", "its dimensions and limits are read then")

    @property
    def camera(self) -> Camera:
        """The camera; fixed (its intrinsics are read when the servo is built)."""
        return self._camera

    @camera.setter
    def camera(self, value: Camera) -> None:
        raise fixed_attribute("camera", self, "servo", "its intrinsics are read then")

    @property
    def depth(self) -> Depth:
        """The depth setting: a number [m], ``"true"`` or ``"estimated"``; fixed."""
        return self._depth

    @depth.setter
    def depth(self, value: Depth) -> None:
        raise fixed_attribute("depth", self, "servo", "it sets up the depth estimate")

    @property
    def depth_estimator(self) -> DepthEstimator | None:
        """The online depth estimate of ``depth="estimated"`` (None otherwise); fixed."""
        return self._depth_estimator

    @depth_estimator.setter
    def depth_estimator(self, value: DepthEstimator | None) -> None:
        raise fixed_attribute("depth_estimator", self, "servo", 'it goes with depth="estimated"')

    @property
    def interaction(self) -> Interaction:
        """The interaction matrix: ``"current"``, ``"desired"`` or ``"mean"``; fixed."""
        return self._interaction

    @interaction.setter
    def interaction(self, value: Interaction) -> None:
        raise fixed_attribute("interaction", self, "servo")

    # -- what may change between periods, checked on assignment ----------------------------------
    @property
    def target(self) -> FloatArray:
        """``(N, 2)`` target pixels [px] (read-only array); assign new ones of the same shape."""
        return self._target

    @target.setter
    def target(self, value: ArrayLike) -> None:
        goal = as_float_array(value, "target", (self._n, 2), units="[px]").copy()
        goal.flags.writeable = False
        if self._target_depth is not None:  # "desired" and "mean": the interaction matrix at the target
            self._desired = self._camera.interaction_matrix(goal, self._target_depth)
        self._target = goal

    @property
    def gain(self) -> float:
        """λ in ``dU = λ (target − pixels)``, > 0."""
        return self._gain

    @gain.setter
    def gain(self, value: float) -> None:
        self._gain = positive_float(value, "gain", what="a gain")

    @property
    def limits(self) -> tuple[Limit, ...]:
        """The limits each step respects, by descending priority; assigning new ones checks them
        against the robot and camera, as the constructor does."""
        return self._limits

    @limits.setter
    def limits(self, value: Sequence[Limit]) -> None:
        checked = tuple(
            sorted(
                _validated(self._robot, self._camera, value, "limits"),
                key=lambda lim: -int(getattr(lim, "priority", 0)),
            )
        )
        check_braking(checked)
        self._limits = checked
        self._trust()

    @property
    def terms(self) -> tuple[Term, ...]:
        """The extra objective terms; assigning new ones checks them, as the constructor does."""
        return self._terms

    @terms.setter
    def terms(self, value: Sequence[Term]) -> None:
        self._terms = _validated(self._robot, self._camera, value, "terms")
        self._trust()

    def _trust(self) -> None:
        """Whether every limit and term is qpservo's own (their rows and terms skip the checks)."""
        self._trusted_user = all(getattr(t, "trusted", False) for t in (*self._limits, *self._terms))

    # -- the solver, rebound on assignment ------------------------------------------------------
    @property
    def solver(self) -> StepSolver:
        """The step solver; assigning a new one takes effect at the next period."""
        return self._solver

    @solver.setter
    def solver(self, solver: StepSolver) -> None:
        if not callable(getattr(solver, "solve", None)):
            raise ShapeError(f"solver: expected a step solver with a solve(Z, dU, bounds) method, got {solver!r}")
        self._solver = solver
        period = getattr(solver, "solve_period", None)
        self._period = period if callable(period) else None
        trusted = getattr(solver, "solve_trusted", None)
        if callable(trusted):
            self._solve = trusted
        else:
            plain = solver.solve

            def _solve(
                Z: FloatArray,
                dU: FloatArray,
                bounds: Bounds,
                constraints: Sequence[LinearInequality],
                terms: Sequence[QuadraticTerm],
                deadline: float | None,
            ) -> Step:
                return plain(Z, dU, bounds, constraints=constraints, terms=terms, deadline=deadline)

            self._solve = _solve
        if not is_builtin(solver):
            # A solver of the user's: whatever it returns or raises, the period ends in a safe step.
            name = str(getattr(solver, "name", type(solver).__name__))
            self._solve = guard(self._solve, name, self._robot.n)
            if self._period is not None:
                self._period = guard(self._period, name, self._robot.n, period=True)

    @property
    def n_points(self) -> int:
        """Number of tracked points N."""
        return int(self._n)

    @property
    def v_prev(self) -> FloatArray:
        """``(n,)`` the joint velocity commanded in the last period [rad/s] (zeros after `reset`)."""
        return self._v_prev.copy()

    @property
    def feedforward(self) -> TargetMotionEstimate | None:
        """The target-motion estimate whose prediction the servo cancels, or None (assignable)."""
        return self._feedforward

    @feedforward.setter
    def feedforward(self, estimate: TargetMotionEstimate | None) -> None:
        if estimate is not None and not (
            callable(getattr(estimate, "update", None)) and callable(getattr(estimate, "predict", None))
        ):
            raise ShapeError(
                f"feedforward: expected a target-motion estimate with update() and predict(), got {estimate!r}"
            )
        self._feedforward = estimate
        self._observing = estimate is not None or self._estimated_depth
        self._previous = None  # a new estimate starts from the next measurement

    def reset(self) -> None:
        """Forget the solver's warm start, the last commanded velocity and the estimators' state."""
        self._solver.reset()
        self._v_prev = self._zero_v
        self._previous = None
        if self.feedforward is not None:
            self.feedforward.reset()
        if self._depth_estimator is not None:
            self._depth_estimator.reset()

    def hold(self) -> None:
        """Record that the robot held still this period (no command went out in time): the next period
        starts from zero velocity.

        The period's measurement was not used, so the target-motion estimate restarts (as after a
        lost period); an online depth estimate is moved on by the camera's motion of the last step
        (and none for this period)."""
        self._v_prev = self._zero_v
        self._interrupted(None)

    # -- one period -----------------------------------------------------------------------------
    def step(
        self,
        q: ArrayLike,
        pixels: ArrayLike,
        *,
        dt: float,
        tau: float = 0.0,
        depths: ArrayLike | None = None,
        jacobian: ArrayLike | None = None,
        feedforward: ArrayLike | None = None,
        v_prev: ArrayLike | None = None,
        deadline: Deadline = "auto",
    ) -> ServoStep:
        """Choose the joint step for one period.

        Parameters
        ----------
        q
            ``(nq,)`` current configuration [rad].
        pixels
            ``(N, 2)`` measured pixels [px]; a row of NaN marks a point not found this period: the
            servo works on the others (with at least one left), else brakes (status ``lost``).
        dt
            Control period [s].
        tau
            Compute time [s] (``dt − tau`` is left for motion), ``0 <= tau < dt``.
        depths
            ``(N,)`` depths [m]; needed when the servo was made with ``depth="true"``.
        jacobian
            ``(6, n)`` camera Jacobian at ``q`` if already computed (else computed here).
        feedforward
            ``(N, 2)`` predicted pixel motion of the points over the period that the robot does not
            cause (the target's own motion) [px]: the step cancels it, ``dU = λ (target − pixels) −
            feedforward``.
        v_prev
            ``(n,)`` the joint velocity at the start of the period [rad/s], if known (a real robot's
            measurement); default the velocity this servo commanded last period.
        deadline
            Time budget of the solve [s]; ``"auto"`` (default): what is left of ``dt − tau`` when
            the solve starts; None: no limit (deterministic simulations).

        Returns
        -------
        ServoStep
            The step (``.step.dq`` [rad]), ``Z``, ``dU``, the bounds and the context.

        Raises
        ------
        ShapeError, NonFiniteError, DepthError, TimingError
            Naming the argument that is wrong.
        """
        t0 = time.perf_counter()
        if type(dt) is float and type(tau) is float and tau >= 0.0 and dt - tau >= MIN_SPAN and dt < math.inf:
            span = dt - tau
        else:
            span = motion_time(dt, tau)
        robot = self._robot
        n, nq = self._dims
        if (
            type(q) is np.ndarray
            and q.dtype == np.float64
            and q.shape == (nq,)
            and type(pixels) is np.ndarray
            and pixels.dtype == np.float64
            and pixels.shape == (self._n, 2)
        ):
            qa, uv = cast(FloatArray, q), cast(FloatArray, pixels)
        else:
            qa = robot.check_q(q)
            uv = as_float_array(pixels, "pixels", (self._n, 2), units="[px]", finite=False)
        if jacobian is None:
            # A NaN or inf in q makes the Jacobian, and so Z, non-finite: caught below.
            J = robot.camera_jacobian_unchecked(qa)
        elif type(jacobian) is np.ndarray and jacobian.dtype == np.float64 and jacobian.shape == (6, n):
            J = jacobian
            robot.check_q(qa)
        else:
            J = matrix_fast(jacobian, "jacobian", 6, n)
            robot.check_q(qa)
        if self._observing:
            self._observed = (uv, J)
            z, estimate = self._observe(uv, depths)
        else:
            z = self._fixed if self._fixed is not None else self._depths(depths)
            estimate = None
        ff: FloatArray | None
        if feedforward is not None:
            ff = as_float_array(feedforward, "feedforward", (self._n, 2), units="[px]")
        else:
            ff = estimate
        vp = self._v_prev if v_prev is None else vector_fast(v_prev, "v_prev", n, units="[rad/s]")
        dU = (self._target - uv).ravel()
        if self._gain != 1.0:
            dU *= self._gain
        if ff is not None:
            dU -= ff.ravel()
        # The error first: a NaN or inf pixel shows there, before it can reach a matrix product.
        finite = math.isfinite(dU.dot(dU))
        if finite:
            if self._interaction == "current":
                fx, fy, cx, cy = self._intrinsics
                Z = point_interaction(fx, fy, cx, cy, uv, z).dot(J)
            else:
                Z = task_matrix(self._intrinsics, uv, z, J, interaction=self._interaction, desired=self._desired)
            flat = Z.ravel()
            finite = math.isfinite(flat.dot(flat))
        target = self._target
        if not finite:
            # NaN or inf somewhere: name it, or work on the points that were found (NaN rows).
            robot.check_q(qa)
            if not np.isfinite(J).all():
                raise NonFiniteError("jacobian: expected a finite (6, n) camera Jacobian")
            if ff is not None and not np.isfinite(ff).all():
                raise NonFiniteError(f"feedforward: expected finite pixel motions [px], got {ff.tolist()}")
            if np.isinf(uv).any():
                raise NonFiniteError(
                    f"pixels: expected finite pixels [px], or a NaN row for a point not found; got {uv.tolist()}"
                )
            keep = np.asarray(~np.isnan(uv).any(axis=1))
            if not keep.any():
                return self._brake(qa, vp, dt, float(tau), span, t0, "no point was measured (NaN pixels)")
            if not np.isfinite(z[keep]).all():
                raise DepthError(f"depths: expected finite depths > 0 m, got {z.tolist()}")
            if keep.all():
                raise NonFiniteError(
                    "pixels, target, depths, gain: the image Jacobian or error overflows float range; "
                    f"pixels {uv.tolist()} [px], target {self._target.tolist()} [px], depths {z.tolist()} [m] "
                    f"or gain {self._gain} are too large or too small"
                )
            uv, z, target, ff, Z, dU = self._subset(keep, uv, z, ff, J)
        ctx = _context(qa, vp, dt, tau, uv, z, Z, robot, self._camera, target, ff, J)
        return self._solve_period(ctx, Z, dU, span, t0, deadline)

    def brake(
        self,
        q: ArrayLike,
        *,
        dt: float,
        tau: float = 0.0,
        v_prev: ArrayLike | None = None,
        reason: str = "",
    ) -> ServoStep:
        """The step for a period without a usable measurement: brake as hard as the limits allow.

        The step is the point of the box nearest zero (the limits that need the image are skipped):
        with only velocity and position limits, a full stop (as in 2016); with acceleration limits,
        the velocity falls toward zero at the allowed rate.

        Parameters
        ----------
        q
            ``(nq,)`` current configuration [rad].
        dt, tau
            Control period and compute time [s].
        v_prev
            ``(n,)`` joint velocity at the start of the period [rad/s]; default the last commanded.
        reason
            Why there is no measurement, for ``Step.message``.

        Returns
        -------
        ServoStep
            Status ``lost``; ``Z`` and ``dU`` have no rows.
        """
        t0 = time.perf_counter()
        span = motion_time(dt, tau)
        qa = self._robot.check_q(q)
        vp = self._v_prev if v_prev is None else vector_fast(v_prev, "v_prev", self._robot.n, units="[rad/s]")
        return self._brake(qa, vp, dt, float(tau), span, t0, reason)

    # -- the parts of a period ------------------------------------------------------------------
    def _observe(self, uv: FloatArray, depths: ArrayLike | None) -> tuple[FloatArray, FloatArray | None]:
        """Feed the estimators this period's pixels and the last period's own motion; the depths to use
        and the predicted target motion."""
        previous = self._previous
        self._previous = None  # taken: a period that ends without a step (`_brake`) must not take it again
        if self._depth_estimator is not None:
            if previous is not None:
                self._depth_estimator.update(previous[0], uv, previous[1], self._camera)
            z = self._depth_estimator.depths_for(self._n)
        else:
            z = self._fixed if self._fixed is not None else self._depths(depths)
        estimate = None
        if self.feedforward is not None:
            self.feedforward.update(uv, None if previous is None else previous[2])
            predicted = self.feedforward.predict()
            if predicted is not None:
                estimate = (
                    predicted if math.isfinite(predicted.sum()) else np.where(np.isfinite(predicted), predicted, 0.0)
                )
        return z, estimate

    def _depths(self, depths: ArrayLike | None) -> FloatArray:
        if self._fixed is not None:
            return self._fixed
        if depths is None:
            raise DepthError('depths: this servo uses depth="true"; give the (N,) depths [m] each step')
        z = as_float_array(depths, "depths", (self._n,), units="[m]", finite=False)
        if (z <= 0.0).any():
            raise DepthError(f"depths: expected depths > 0 m (points in front of the camera), got {z.tolist()}")
        return z

    def _subset(
        self, keep: np.ndarray, uv: FloatArray, z: FloatArray, ff: FloatArray | None, J: FloatArray
    ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray | None, FloatArray, FloatArray]:
        """The task on the points that were found (``keep``)."""
        uv = uv[keep]
        z = z[keep]
        if not np.isfinite(z).all():
            raise DepthError(f"depths: expected finite depths > 0 m for the points found, got {z.tolist()}")
        target = self._target[keep]
        ff = None if ff is None else ff[keep]
        rows = np.repeat(keep, 2)
        dU = ((target - uv) * self._gain).ravel()
        if ff is not None:
            dU -= ff.ravel()
        desired = None if self._desired is None else self._desired[rows]
        Z = task_matrix(self._intrinsics, uv, z, J, interaction=self._interaction, desired=desired)
        flat = Z.ravel()
        if not math.isfinite(dU.dot(dU) + flat.dot(flat)):
            raise NonFiniteError(
                "pixels, depths: the image Jacobian or error is not finite for the points found "
                f"(pixels {uv.tolist()}, depths {z.tolist()})"
            )
        return uv, z, target, ff, Z, dU

    def _solve_period(
        self, ctx: StepContext, Z: FloatArray, dU: FloatArray, span: float, t0: float, deadline: Deadline
    ) -> ServoStep:
        bounds, rows, relaxed = bounds_from_limits(self._limits, ctx)
        terms: Sequence[QuadraticTerm] = [t.compute(ctx) for t in self._terms] if self._terms else ()
        if not self._trusted_user:
            rows = list(check_constraints(rows, ctx.robot.n))
            terms = check_terms(list(terms), ctx.robot.n)
        if deadline == "auto":
            budget: float | None = max(span - (time.perf_counter() - t0), 1e-6)
        else:
            budget = check_deadline(deadline)
        period = self._period
        if period is not None and ctx.Z is not None:
            # A planner over several periods (`qpservo.solvers.Predictive`) takes the whole period.
            step = period(ctx, dU, bounds, rows, terms, limits=self._limits, gain=self._gain, deadline=budget)
        else:
            step = self._solve(Z, dU, bounds, rows, terms, budget)
        if relaxed:
            note = "; ".join(relaxed)
            status = StepStatus.RELAXED if step.status is StepStatus.OPTIMAL else step.status
            step = step._replace(status=status, message=f"{step.message}; {note}" if step.message else note)
        self._v_prev = step.dq * (1.0 / span)
        if self._observing:
            self._remember(ctx, step.dq)
        return ServoStep(step, Z, dU, bounds, ctx, tuple(rows) if rows else ())

    def _remember(self, ctx: StepContext, dq: FloatArray) -> None:
        """Keep, for the estimators, this period's pixels (all N, NaN where not found), the camera's
        displacement ``J dq`` and the image motion the step causes, ``L(s, z) J dq`` (N, 2) with the
        interaction matrix of the current pixels (NaN for the points not found): the servo's ``Z``
        when ``interaction="current"``; with ``"desired"`` or ``"mean"`` its ``Z`` is not the image's
        motion, and the model error would read as target motion."""
        uv, J = self._observed
        assert ctx.Z is not None
        motion = J.dot(dq)  # the camera's displacement over the period (twist × time)
        if self._interaction == "current":
            caused = ctx.Z.dot(dq)
        else:
            assert ctx.pixels is not None and ctx.depths is not None
            fx, fy, cx, cy = self._intrinsics
            caused = point_interaction(fx, fy, cx, cy, ctx.pixels, ctx.depths).dot(motion)
        if caused.shape[0] == 2 * self._n:
            explained = caused.reshape(self._n, 2)
        else:  # the step was on the points found
            explained = np.full((self._n, 2), np.nan)
            explained[np.isfinite(uv).all(axis=1)] = caused.reshape(-1, 2)
        self._previous = (np.array(uv, copy=True), motion, explained)

    def _brake(
        self, qa: FloatArray, vp: FloatArray, dt: float, tau: float, span: float, t0: float, reason: str
    ) -> ServoStep:
        n = self._robot.n
        ctx = _context(qa, vp, dt, tau, None, None, None, self._robot, self._camera, None, None)
        bounds, _, relaxed = bounds_from_limits(self._limits, ctx)
        dq = bounds.clip(np.zeros(n))
        message = reason or "no measurement"
        if relaxed:
            message += "; " + "; ".join(relaxed)
        step = Step(
            dq,
            StepStatus.LOST,
            time.perf_counter() - t0,
            0.0,
            count_active(dq, bounds.lb, bounds.ub),
            False,
            False,
            0,
            message,
        )
        self._v_prev = dq / span
        motion = None if self._depth_estimator is None else self._robot.camera_jacobian_unchecked(qa).dot(dq)
        self._interrupted(motion)
        return ServoStep(step, np.zeros((0, n)), np.zeros(0), bounds, ctx)

    def _interrupted(self, motion: FloatArray | None) -> None:
        """A period without a measurement used (lost, or held): the target's motion is unknown from
        here, so its estimate restarts. The camera still moved: an online depth estimate is moved on
        by the last step's motion (made over the period now ending), and the next period's update
        moves it on by this period's ``motion`` (``J dq`` of the step just chosen; None: held still)."""
        if self.feedforward is not None:
            self.feedforward.update(None, None)
        previous = self._previous
        estimator = self._depth_estimator
        if estimator is None:
            self._previous = None
            return
        unseen = np.full((self._n, 2), np.nan)
        if previous is not None:
            estimator.update(previous[0], unseen, previous[1], self._camera)
        still = np.zeros(6) if motion is None else motion
        self._previous = (unseen, still, unseen)

    def __repr__(self) -> str:
        return (
            f"ImageServo({self._robot.name!r}, solver={getattr(self._solver, 'name', self._solver)!r}, "
            f"points={self._n}, limits={list(self._limits)}, terms={list(self._terms)})"
        )
