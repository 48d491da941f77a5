"""The closed servo loop of the 2016 experiments, for any step solver.

Each step k: move the marker to pose k, measure the tracked points' pixels, and let an
`ImageServo` choose ``dq`` (pixel error, ``Z``, the limits' bounds, the solve); the robot moves by
``Robot.integrate(q, dq)``. The loop is the same for every solver, so runs differ only in the solver
(and the limits and terms given). A step without a usable measurement brakes as the limits allow.
Measurement (projection here; rendering and detection in `qpservo.vision`) and a target motion
estimate (feed-forward) plug in through small protocols.
"""

from __future__ import annotations

import gc
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from os import PathLike
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from ._validation import FloatArray, as_finite_float, as_float_array, positive_float
from .bounds import MIN_SPAN, motion_time
from .camera import Camera
from .controller import DEFAULT_LIMITS, ImageServo, ServoStep
from .errors import DepthError, RangeError, ShapeError, TimingError
from .estimation import DepthEstimator, TargetMotionEstimate
from .limits import Limit
from .measurement import MIN_DEPTH, Measurement, MeasurementSource, ProjectedPoints, marker_points_in_camera
from .robot import Robot
from .sequences import MARKER_START, load_sequence, marker_points, rpy_from_rotation
from .solvers.base import StepSolver
from .solvers.problem import row_excess
from .task import Depth, Interaction, check_depth
from .terms import Term
from .trace import Trace

__all__ = ["Measurement", "MeasurementSource", "ProjectedPoints", "TargetMotionEstimate", "simulate"]

Tau = float | Literal["measured"]

#: Least budget [s] for the rest of a step (solve, bookkeeping) when tau is measured: the first
#: step that meets a bound costs several times the unconstrained steps before it.
_TAIL_FLOOR = 3e-4


def _resolve_sequence(sequence: str | PathLike[str] | ArrayLike, max_steps: int | None) -> tuple[FloatArray, str]:
    if isinstance(sequence, (str, PathLike)):
        poses, name = load_sequence(sequence), str(sequence)
    else:
        arr = np.asarray(sequence, dtype=object) if not isinstance(sequence, np.ndarray) else sequence
        if np.ndim(arr) == 2:
            pose = as_float_array(sequence, "sequence", (4, 4), units="[m] (a world-from-marker pose)")
            if max_steps is None:
                raise ShapeError("sequence: a single (4, 4) pose (a static scene) needs max_steps= (how many steps)")
            poses, name = np.repeat(pose[None], max_steps, axis=0), "static"
        else:
            poses = as_float_array(sequence, "sequence", (None, 4, 4), units="[m] (world-from-marker poses)")
            name = "array"
        if poses.shape[0] == 0:
            raise ShapeError("sequence: expected at least one pose")
        R = poses[:, :3, :3]
        orthonormal = np.abs(R @ np.swapaxes(R, 1, 2) - np.eye(3)).max(axis=(1, 2)) < 1e-6
        proper = np.linalg.det(R) > 0.0
        bottom = np.abs(poses[:, 3] - [0.0, 0.0, 0.0, 1.0]).max(axis=1) < 1e-12
        bad = np.flatnonzero(~(orthonormal & proper & bottom))
        if bad.size:
            raise ShapeError(
                "sequence: expected rigid (4, 4) poses [R p; 0 0 0 1] with R a rotation; "
                f"poses {bad[:10].tolist()} are not"
            )
    if max_steps is not None:
        poses = poses[:max_steps]
    return poses, name


def _check_max_steps(max_steps: Any) -> int | None:
    if max_steps is None:
        return None
    whole = isinstance(max_steps, (int, np.integer)) or (
        isinstance(max_steps, (float, np.floating)) and float(max_steps).is_integer()
    )
    if isinstance(max_steps, bool) or not whole:
        raise RangeError(f"max_steps: expected a whole number of steps >= 1, got {max_steps!r}")
    if max_steps < 1:
        raise RangeError(f"max_steps: expected a whole number of steps >= 1, got {max_steps!r}")
    return int(max_steps)


@dataclass
class _Log:
    """The per-step records of a run, filled by `_loop`."""

    K: int
    nq: int
    n: int
    n_pts: int
    q: FloatArray = field(init=False)
    dq: FloatArray = field(init=False)
    span: FloatArray = field(init=False)
    errors: FloatArray = field(init=False)
    pixels: FloatArray = field(init=False)
    tau: FloatArray = field(init=False)
    solve: FloatArray = field(init=False)
    status: np.ndarray = field(init=False)
    active: np.ndarray = field(init=False)
    lost: np.ndarray = field(init=False)
    slack: FloatArray = field(init=False)
    row_excess: FloatArray = field(init=False)
    iterations: np.ndarray = field(init=False)
    depths: FloatArray = field(init=False)
    lost_errors: FloatArray = field(init=False)

    def __post_init__(self) -> None:
        K = self.K
        self.q = np.empty((K, self.nq))
        self.dq = np.zeros((K, self.n))
        self.span = np.zeros(K)
        self.errors = np.full((K, self.n_pts), np.nan)
        self.pixels = np.full((K, self.n_pts, 2), np.nan)
        self.tau = np.zeros(K)
        self.solve = np.zeros(K)
        self.status = np.empty(K, dtype=object)
        self.active = np.zeros(K, dtype=np.int64)
        self.lost = np.zeros(K, dtype=bool)
        self.slack = np.zeros(K)
        self.row_excess = np.zeros(K)
        self.iterations = np.zeros(K, dtype=np.int64)
        self.depths = np.full((K, self.n_pts), np.nan)
        self.lost_errors = np.full((K, self.n_pts), np.nan)


@dataclass
class _Run:
    """A prepared run: everything `_loop` needs."""

    robot: Robot
    servo: ImageServo
    source: MeasurementSource
    feedforward: TargetMotionEstimate | None
    poses: FloatArray
    points: FloatArray
    q0: FloatArray
    dt: float
    tau_model: float
    measured_tau: bool
    needs_depths: bool
    deadline: float | Literal["auto"] | None


def _sanitised(m: Measurement) -> tuple[FloatArray | None, str]:
    """The measurement's pixels with non-finite rows as NaN (points not found), or None if none is usable."""
    uv = m.pixels
    if uv is None:
        return None, m.reason or "not measured"
    arr = np.asarray(uv, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != 2:
        return None, f"measurement returned pixels of shape {arr.shape}"
    bad = ~np.isfinite(arr).all(axis=1)
    if bad.all():
        return None, m.reason or "measurement returned no finite pixel"
    if bad.any():
        arr = arr.copy()
        arr[bad] = np.nan
    return arr, ""


def _loop(run: _Run, log: _Log) -> None:
    """Run the steps, filling ``log``."""
    robot, servo, source, d = run.robot, run.servo, run.source, run.dt
    target = servo.target
    q = run.q0.copy()
    T = np.eye(4)
    recent_tails: deque[float] = deque(maxlen=20)
    last_depths: FloatArray | None = None
    for k in range(log.K):
        t0 = time.perf_counter()
        R, t, J = robot.camera_kinematics(q)
        T[:3, :3], T[:3, 3] = R, t
        tm = time.perf_counter()
        m = source.measure(T, run.poses[k], run.points)
        # The source's own wall time (a simulated camera renders here) is replaced by the time it
        # reports for the measurement itself (detection), so tau counts what a real loop would.
        t0 += time.perf_counter() - tm
        uv, reason = _sanitised(m)
        depths = m.depths
        if uv is not None and run.needs_depths:
            if depths is None and m.predicted:
                depths = last_depths
            if depths is None:
                if not m.predicted and k == 0:
                    raise DepthError('depth: "true" needs a measurement source that reports depths; give a number [m]')
                uv, reason = None, "no depths for the prediction"
            elif not m.predicted:
                last_depths = np.asarray(depths, dtype=float)
        if uv is not None:
            log.pixels[k] = uv
            if m.predicted:
                log.lost[k] = True
            else:
                seen = uv if m.truth is None else np.asarray(m.truth, dtype=float)
                diff = target - seen
                log.errors[k] = np.hypot(diff[:, 0], diff[:, 1])
        else:
            log.lost[k] = True
        if log.lost[k] and m.truth is not None:
            # Where the lost points really were (a simulation knows): the error a lost step hides.
            diff = target - np.asarray(m.truth, dtype=float)
            log.lost_errors[k] = np.hypot(diff[:, 0], diff[:, 1])
        so_far = time.perf_counter() - t0 + m.elapsed
        if run.measured_tau:
            # The bounds must be set before the solve: budget 1.5 × the slowest recent remainder of a
            # step (solve and bookkeeping) so the step's actual time does not exceed the estimate; at
            # least 1 ms until 10 steps are known (the first solves set workspaces up).
            least = _TAIL_FLOOR if len(recent_tails) >= 10 else 1e-3
            tau_est = so_far + max(1.5 * max(recent_tails, default=0.0), least)
            if tau_est > d - MIN_SPAN:
                log.status[k] = "overrun"
                log.tau[k] = tau_est
                log.q[k] = q
                servo.hold()
                if recent_tails:
                    # Forget the oldest remainder: one slow step must not hold the arm for good (no
                    # solve runs while it is held, so nothing else would bring the estimate down).
                    recent_tails.popleft()
                continue
        else:
            tau_est = run.tau_model
        out: ServoStep
        if uv is None:
            out = servo.brake(q, dt=d, tau=tau_est, reason=reason)
        else:
            out = servo.step(q, uv, dt=d, tau=tau_est, depths=depths, jacobian=J, deadline=run.deadline)
        step = out.step
        q = robot.integrate(q, step.dq)
        log.q[k] = q
        log.dq[k] = step.dq
        log.solve[k] = step.solve_time
        if out.context.depths is not None and out.context.depths.shape[0] == log.depths.shape[1]:
            log.depths[k] = out.context.depths
        log.status[k] = "predicted" if m.predicted and uv is not None else step.status.value
        log.active[k] = step.active_bounds
        log.slack[k] = step.slack
        if out.rows:
            # What the step taken broke of the rows it was given (a baseline ignores them).
            log.row_excess[k] = row_excess(out.rows, step.dq)
        log.iterations[k] = step.iterations
        if run.measured_tau:
            log.tau[k] = time.perf_counter() - t0 + m.elapsed
            recent_tails.append(log.tau[k] - so_far)
        else:
            log.tau[k] = run.tau_model


def _trace(run: _Run, log: _Log, params: dict[str, Any]) -> Trace:
    robot, d = run.robot, run.dt
    tool = np.empty((log.K, 6))
    for k in range(log.K):
        P = robot.tool_pose(log.q[k])
        tool[k, :3] = P[:3, 3]
        tool[k, 3:] = rpy_from_rotation(P[:3, :3])
    span = d - log.tau
    velocity = np.divide(log.dq, span[:, None], out=np.zeros_like(log.dq), where=span[:, None] > 0.0)
    return Trace(
        t=np.arange(log.K, dtype=np.float64) * d,
        q=log.q,
        dq=log.dq,
        joint_velocity=velocity,
        tool_pose=tool,
        errors=log.errors,
        lost_errors=log.lost_errors,
        pixels=log.pixels,
        target=np.array(run.servo.target),
        tau=log.tau,
        solve_time=log.solve,
        status=log.status.astype(str),
        active_bounds=log.active,
        lost=log.lost,
        q0=run.q0.copy(),
        v_max=np.array(robot.v_max),
        q_min=np.array(robot.q_min),
        q_max=np.array(robot.q_max),
        dt=d,
        params=params,
        a_max=np.array(robot.a_max),
        slack=log.slack,
        row_excess=log.row_excess,
        iterations=log.iterations,
        depths=log.depths,
    )


def simulate(
    robot: Robot,
    camera: Camera,
    sequence: str | PathLike[str] | ArrayLike,
    points: int | ArrayLike,
    *,
    solver: StepSolver,
    dt: float,
    tau: Tau = 0.0,
    gain: float = 1.0,
    depth: Depth = 0.5,
    q0: ArrayLike | None = None,
    marker_start: ArrayLike | None = None,
    target: ArrayLike | None = None,
    measurement: MeasurementSource | None = None,
    feedforward: TargetMotionEstimate | None = None,
    limits: Sequence[Limit] = DEFAULT_LIMITS,
    terms: Sequence[Term] = (),
    interaction: Interaction = "current",
    target_depth: float | ArrayLike | None = None,
    deadline: float | None = None,
    depth_estimator: DepthEstimator | None = None,
    max_steps: int | None = None,
) -> Trace:
    """Run the servo loop along a marker sequence.

    Parameters
    ----------
    robot, camera
        The robot (kinematic: ``q ← integrate(q, dq)``) and its camera.
    sequence
        ``"slow"``, ``"medium"``, ``"fast"``, a motion file's path, ``(K, 4, 4)`` marker poses, or one
        ``(4, 4)`` pose (a static scene, repeated ``max_steps`` times).
    points
        ``1``, ``3``, ``4`` or ``(N, 3)`` points in the Marker frame [m] (`marker_points`).
    solver
        Any step solver (``PseudoInverse``, ``QP``, ...); reset at the start of the run.
    dt
        Control period [s] (one sequence line a period).
    tau
        Compute time: seconds (modelled, deterministic) or ``"measured"`` (each step's own
        wall-clock time of measurement, task and solve, as in 2016). With ``"measured"`` the bounds
        use the time spent so far in the step plus 1.5 × the slowest of the last 20 step remainders
        (solve and bookkeeping; at least 1 ms for the first 10 steps, 0.3 ms after); the velocity
        check uses the step's actual time. A measurement source's own wall time is replaced by the
        ``elapsed`` it reports.
    gain
        λ in ``dU = λ (target − pixels)``, > 0.
    depth
        Depth in the interaction matrix: a fixed number [m] (0.5 reproduces the report), ``"true"``
        (each point's depth as measured) or ``"estimated"`` (online, `qpservo.estimation.DepthEstimator`;
        the trace records the estimates).
    q0
        Start configuration [rad]; default ``robot.home``. Must lie within the limits.
    marker_start
        ``(4, 4)`` marker pose defining the target pixels; default the workcell's starting pose for the
        course's sequences (named or a motion file), the first pose for an array or a static scene.
    target
        ``(N, 2)`` target pixels [px], given directly; default the points' projection from ``q0``
        with the marker at ``marker_start`` (as in 2016).
    measurement
        Measurement source; default `ProjectedPoints`.
    feedforward
        A target-motion estimate (`qpservo.estimation`) whose prediction the step cancels; default none.
    limits, terms
        The servo's limits and objective terms (`ImageServo`); default velocity and position limits.
    interaction, target_depth
        The interaction matrix choice and the target's depths (`ImageServo`).
    deadline
        Time budget of each solve [s]; default None (no limit: runs with modelled tau are
        deterministic). With ``tau="measured"`` the default is what is left of the period.
    depth_estimator
        The estimator of ``depth="estimated"`` (default ``DepthEstimator(initial=0.5)``).
    max_steps
        Stop after this many steps (a whole number >= 1).

    Returns
    -------
    Trace
        The run, step by step; ``trace.summary()`` for its figures.

    Raises
    ------
    TimingError
        If ``dt <= tau`` (modelled) or ``dt <= 0``.
    JointLimitError
        If ``q0`` is outside the position limits.
    ShapeError
        If the points are not visible at the start (without ``target``), or an argument has the wrong
        shape.
    DepthError
        If a tracked point is behind the camera at ``q0`` on the sequence's first pose.
    """
    run, params = _prepare(
        robot,
        camera,
        sequence,
        points,
        solver=solver,
        dt=dt,
        tau=tau,
        gain=gain,
        depth=depth,
        q0=q0,
        marker_start=marker_start,
        target=target,
        measurement=measurement,
        feedforward=feedforward,
        limits=limits,
        terms=terms,
        interaction=interaction,
        target_depth=target_depth,
        deadline=deadline,
        depth_estimator=depth_estimator,
        max_steps=max_steps,
    )
    log = _Log(run.poses.shape[0], robot.nq, robot.n, run.points.shape[0])
    # With tau measured, a garbage collection inside a step would land in that step's time: pause
    # the collector for the run (reference counting still frees everything the loop drops).
    paused = run.measured_tau and gc.isenabled()
    if paused:
        gc.disable()
    try:
        _loop(run, log)
    finally:
        if paused:
            gc.enable()
    return _trace(run, log, params)


def _prepare(
    robot: Robot,
    camera: Camera,
    sequence: str | PathLike[str] | ArrayLike,
    points: int | ArrayLike,
    *,
    solver: StepSolver,
    dt: float,
    tau: Tau,
    gain: float,
    depth: Depth,
    q0: ArrayLike | None,
    marker_start: ArrayLike | None,
    target: ArrayLike | None,
    measurement: MeasurementSource | None,
    feedforward: TargetMotionEstimate | None,
    limits: Sequence[Limit],
    terms: Sequence[Term],
    interaction: Interaction,
    target_depth: float | ArrayLike | None,
    deadline: float | None,
    depth_estimator: DepthEstimator | None,
    max_steps: int | None,
) -> tuple[_Run, dict[str, Any]]:
    """Check the arguments and build the servo and the run."""
    if not isinstance(robot, Robot):
        raise ShapeError(f"robot: expected a qpservo.Robot, got {type(robot).__name__}")
    if not isinstance(camera, Camera):
        raise ShapeError(f"camera: expected a qpservo.Camera, got {type(camera).__name__}")
    steps = _check_max_steps(max_steps)
    poses, seq_name = _resolve_sequence(sequence, steps)
    pts = marker_points(points)
    d = as_finite_float(dt, "dt", units="s")
    measured_tau = isinstance(tau, str)
    if measured_tau and tau != "measured":
        raise TimingError(f'tau: expected a compute time in seconds or "measured", got {tau!r}')
    tau_model = 0.0 if measured_tau else as_finite_float(tau, "tau", units="s")  # type: ignore[arg-type]
    motion_time(d, tau_model)
    lam = positive_float(gain, "gain", what="a gain")
    estimated_depth = isinstance(depth, str) and depth == "estimated"
    fixed_depth = 0.0 if estimated_depth else check_depth(depth)
    q = robot.check_within_limits(robot.home if q0 is None else q0, name="q0").copy()
    if measurement is None:
        source: MeasurementSource = ProjectedPoints(camera)
    elif callable(getattr(measurement, "measure", None)) and callable(getattr(measurement, "reset", None)):
        source = measurement
    else:
        raise ShapeError(f"measurement: expected a source with measure() and reset() methods, got {measurement!r}")
    if feedforward is not None and not all(
        callable(getattr(feedforward, name, None)) for name in ("update", "predict", "reset")
    ):
        raise ShapeError(
            f"feedforward: expected a target-motion estimate with update(), predict() and reset(), got {feedforward!r}"
        )
    if not callable(getattr(solver, "solve", None)) or not callable(getattr(solver, "reset", None)):
        raise ShapeError(f"solver: expected a step solver with solve() and reset() methods, got {solver!r}")
    source.reset()
    R, t, _ = robot.camera_kinematics(q)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    behind = np.flatnonzero(marker_points_in_camera(T, poses[0], pts)[:, 2] <= MIN_DEPTH)
    if behind.size:
        raise DepthError(
            f"sequence: points {behind.tolist()} are behind the camera at q0 (the sequence's first pose); "
            "expected every tracked point in front of the camera"
        )
    if target is None:
        if marker_start is not None:
            start = as_float_array(marker_start, "marker_start", (4, 4))
        else:
            # The course's files start from the workcell's marker pose (the 2016 targets); a sequence
            # of your own starts from its first pose.
            start = MARKER_START if seq_name not in ("array", "static") else poses[0]
        first = source.measure(T, start, pts)
        uv, reason = _sanitised(first)
        if uv is None or np.isnan(uv).any():
            raise ShapeError(f"marker_start: the points are not visible from q0 ({reason or 'some not found'})")
        goal = uv
    else:
        goal = as_float_array(target, "target", (pts.shape[0], 2), units="[px]")
    servo = ImageServo(
        robot,
        camera,
        solver,
        target=goal,
        gain=lam,
        depth=depth,
        limits=limits,
        terms=terms,
        interaction=interaction,
        target_depth=target_depth,
        feedforward=feedforward,
        depth_estimator=depth_estimator,
    )
    servo.reset()
    run_deadline: float | Literal["auto"] | None = deadline
    if deadline is None and measured_tau:
        run_deadline = "auto"
    run = _Run(
        robot=robot,
        servo=servo,
        source=source,
        feedforward=feedforward,
        poses=poses,
        points=pts,
        q0=q,
        dt=d,
        tau_model=tau_model,
        measured_tau=measured_tau,
        needs_depths=fixed_depth is None,
        deadline=run_deadline,
    )
    params = {
        "robot": robot.name,
        "sequence": seq_name,
        "points": int(pts.shape[0]),
        "solver": getattr(solver, "name", type(solver).__name__),
        "dt": d,
        "tau": "measured" if measured_tau else tau_model,
        "gain": lam,
        "depth": depth,
        "limits": [repr(lim) for lim in servo.limits],
        "terms": [repr(t) for t in servo.terms],
        "interaction": interaction,
    }
    return run, params
