"""One control period of an image-based servo, for use in your own control loop.

``ImageServo.step(q, pixels, dt=..., tau=...)`` forms the pixel error, the image Jacobian
``Z = L · J_cam``, the step bounds for ``(dt, tau)`` and asks the solver for ``dq``. The solver object
is kept between periods, so QP backends stay warm.
"""

from __future__ import annotations

import math
from typing import NamedTuple, cast

import numpy as np
from numpy.typing import ArrayLike

from ._validation import FloatArray, as_float_array, matrix_fast, positive_float, vector_fast
from .bounds import Bounds, _step_box, motion_time
from .camera import Camera, _interaction
from .errors import DepthError, NonFiniteError, ShapeError
from .robot import Robot
from .solvers.base import Step, StepSolver
from .task import Depth, check_depth

__all__ = ["ImageServo", "ServoStep"]


class ServoStep(NamedTuple):
    """What one period produced.

    Attributes
    ----------
    step
        The solver's `Step` (``step.dq`` [rad] is the command).
    Z
        ``(2N, n)`` image Jacobian [px/rad].
    dU
        ``(2N,)`` commanded pixel change ``gain · (target − pixels)`` [px].
    bounds
        The step bounds used.
    """

    step: Step
    Z: FloatArray
    dU: FloatArray
    bounds: Bounds


class ImageServo:
    """An image-based servo controller: target pixels, a robot, a camera and a step solver.

    Parameters
    ----------
    robot
        The arm, with its camera frame.
    camera
        The camera intrinsics.
    solver
        A step solver (``QP("daqp")``, ``PseudoInverse()``, ...), reused every period.
    target
        ``(N, 2)`` target pixels [px].
    gain
        λ in ``dU = λ (target − pixels)``, > 0.
    depth
        Depth used in the interaction matrix: a number [m], or ``"true"`` to use the depths given
        to `step` each period.

    Notes
    -----
    The robot's limits and the camera's intrinsics are read once, here: build a new servo after
    changing them.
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
    ) -> None:
        self.robot = robot
        self.camera = camera
        self.solver = solver
        self.target = as_float_array(target, "target", (None, 2), units="[px]").copy()
        if self.target.shape[0] == 0:
            raise ShapeError("target: expected at least one point, shape (N, 2) [px] with N >= 1")
        if not callable(getattr(solver, "solve", None)):
            raise ShapeError(f"solver: expected a step solver with a solve(Z, dU, bounds) method, got {solver!r}")
        self.gain = positive_float(gain, "gain", what="a gain")
        d = check_depth(depth)
        self._fixed: FloatArray | None = None if d is None else np.full(self.target.shape[0], d)
        # Hot-path caches: the solver's unchecked entry point (the servo builds Z, dU and the
        # bounds itself, finite by construction) and the limits.
        self._solve = getattr(solver, "solve_trusted", solver.solve)
        self._limits = (robot.v_max, robot.q_min, robot.q_max)
        self._intrinsics = (camera.fx, camera.fy, camera.cx, camera.cy)
        self._n = self.target.shape[0]

    @property
    def n_points(self) -> int:
        """Number of tracked points N."""
        return int(self.target.shape[0])

    def reset(self) -> None:
        """Forget the solver's warm start (between independent runs)."""
        self.solver.reset()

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
    ) -> ServoStep:
        """Choose the joint step for one period.

        Parameters
        ----------
        q
            ``(n,)`` current configuration [rad].
        pixels
            ``(N, 2)`` measured pixels [px].
        dt
            Control period [s].
        tau
            Compute time [s] (``dt − tau`` is left for motion).
        depths
            ``(N,)`` depths [m]; needed when the servo was made with ``depth="true"``.
        jacobian
            ``(6, n)`` camera Jacobian at ``q`` if already computed (else computed here).
        feedforward
            ``(N, 2)`` predicted pixel motion over the period [px], added to the error.

        Returns
        -------
        ServoStep
            The step (``.step.dq`` [rad]), ``Z``, ``dU`` and the bounds.
        """
        if type(dt) is float and type(tau) is float and 0.0 <= tau < dt < math.inf:
            span = dt - tau
        else:
            span = motion_time(dt, tau)
        robot = self.robot
        n = robot.model.nv
        # Fast path: right types and shapes are checked here, finiteness once on the derived Z and
        # dU below (NaN and inf propagate into them); anything odd goes through the full, named
        # checks so the error says which argument is wrong.
        fast = (
            type(q) is np.ndarray
            and q.dtype == np.float64
            and q.shape == (n,)
            and type(pixels) is np.ndarray
            and pixels.dtype == np.float64
            and pixels.shape == (self._n, 2)
            and (
                jacobian is None
                or (type(jacobian) is np.ndarray and jacobian.dtype == np.float64 and jacobian.shape == (6, n))
            )
        )
        if fast:
            qa, uv = cast(FloatArray, q), cast(FloatArray, pixels)
            J = robot.camera_jacobian(qa) if jacobian is None else cast(FloatArray, jacobian)
        else:
            qa = robot.check_q(q)
            uv = matrix_fast(pixels, "pixels", self._n, 2, units="[px]")
            J = robot.camera_jacobian(qa) if jacobian is None else matrix_fast(jacobian, "jacobian", 6, n)
        if self._fixed is not None:
            z = self._fixed
        else:
            if depths is None:
                raise DepthError('depths: this servo uses depth="true"; give the (N,) depths [m] each step')
            z = vector_fast(depths, "depths", self._n, units="[m]")
            if (z <= 0.0).any():
                raise DepthError(f"depths: expected depths > 0 m (points in front of the camera), got {z.tolist()}")
        err = self.target - uv
        if feedforward is not None:
            err = err + as_float_array(feedforward, "feedforward", self.target.shape, units="[px]")
        dU = err.ravel()
        if self.gain != 1.0:
            dU = self.gain * dU
        fx, fy, cx, cy = self._intrinsics
        Z = _interaction(fx, fy, cx, cy, uv, z) @ J
        if not math.isfinite(float(dU @ dU) + float(Z.ravel() @ Z.ravel()) + float(qa @ qa)):
            # Something was NaN or inf: let the full checks name it.
            robot.check_q(q)
            matrix_fast(pixels, "pixels", self._n, 2, units="[px]")
            if jacobian is not None:
                matrix_fast(jacobian, "jacobian", 6, n)
            raise NonFiniteError("Z, dU: expected finite values; the image Jacobian or error is not finite")
        v_max, q_min, q_max = self._limits
        bounds = _step_box(qa, q_min, q_max, v_max, span)
        return ServoStep(self._solve(Z, dU, bounds), Z, dU, bounds)
