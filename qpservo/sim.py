"""The closed servo loop of the 2016 experiments, for any step solver.

Each step k: move the marker to pose k, measure the tracked points' pixels, form the error
``dU = gain · (target − pixels)`` and ``Z``, get the step bounds for ``(dt, tau)``, solve, and apply
``dq`` to a kinematic robot. The loop is the same for every solver, so runs differ only in the
solver. Measurement (projection here; rendering and detection in `qpservo.vision`) and a target
motion estimate (feed-forward) plug in through small protocols.
"""

from __future__ import annotations

import gc
import time
from collections import deque
from dataclasses import dataclass
from os import PathLike
from typing import Literal, Protocol

import numpy as np
from numpy.typing import ArrayLike

from ._validation import FloatArray, as_finite_float, as_float_array, positive_float
from .bounds import motion_time
from .camera import Camera
from .controller import ImageServo
from .errors import DepthError, RangeError, ShapeError, TimingError
from .robot import Robot
from .sequences import MARKER_START, load_sequence, marker_points, rpy_from_rotation
from .solvers.base import StepSolver
from .task import Depth, check_depth
from .trace import Trace

__all__ = ["Measurement", "MeasurementSource", "ProjectedPoints", "TargetMotionEstimate", "simulate"]

Tau = float | Literal["measured"]

#: Least budget [s] for the rest of a step (solve, bookkeeping) when tau is measured: the first
#: step that meets a bound costs several times the unconstrained steps before it.
_TAIL_FLOOR = 3e-4


@dataclass(frozen=True, slots=True)
class Measurement:
    """What a measurement source saw at one step.

    Attributes
    ----------
    pixels
        ``(N, 2)`` measured pixels [px], or None when the points were not found.
    depths
        ``(N,)`` true depths [m] where the source knows them (projection), else None.
    elapsed
        Time spent measuring [s] (detection time); part of tau when tau is measured.
    reason
        Why the points were not found, or why ``pixels`` are a prediction (empty when measured).
    predicted
        ``pixels`` are a prediction standing in for a missed measurement: the loop acts on them
        and the trace counts the step as lost.
    truth
        ``(N, 2)`` where the points really are [px], if the source knows it (a simulation does):
        the trace records the tracking error from these, so a detector's own error does not hide
        or inflate it. None: the error is taken from ``pixels``.
    """

    pixels: FloatArray | None
    depths: FloatArray | None
    elapsed: float = 0.0
    reason: str = ""
    predicted: bool = False
    truth: FloatArray | None = None


class MeasurementSource(Protocol):
    """Gives the tracked points' pixels for a camera pose and a marker pose."""

    def measure(self, camera_pose: FloatArray, marker_pose: FloatArray, points: FloatArray) -> Measurement:
        """Measure ``points`` ``(N, 3)`` [m, Marker frame] on the marker at ``marker_pose`` (4, 4)
        as seen from ``camera_pose`` (4, 4, world-from-optical-frame)."""
        ...

    def reset(self) -> None:
        """Forget state between runs (tracking windows, last detection)."""
        ...


#: Smallest depth [m] at which a point counts as in front of the camera (as `Camera.visible`).
_MIN_DEPTH = 1e-6


def marker_points_in_camera(camera_pose: FloatArray, marker_pose: FloatArray, points: FloatArray) -> FloatArray:
    """``(N, 3)`` points given in the Marker frame, expressed in the optical frame [m] (unchecked)."""
    world = points @ marker_pose[:3, :3].T + marker_pose[:3, 3]
    return (world - camera_pose[:3, 3]) @ camera_pose[:3, :3]


class ProjectedPoints:
    """The exact projection of the points (the 2016 simulation's measurement).

    Parameters
    ----------
    camera
        The camera intrinsics.
    margin
        A point closer than this to the image border [px], or behind the camera, is lost.
    """

    def __init__(self, camera: Camera, *, margin: float = 0.0) -> None:
        self.camera = camera
        self.margin = float(margin)

    def measure(self, camera_pose: FloatArray, marker_pose: FloatArray, points: FloatArray) -> Measurement:
        """Project ``points`` (N, 3) [m, Marker frame]; lost if any is outside the image or behind."""
        pc = marker_points_in_camera(camera_pose, marker_pose, points)
        behind = pc[:, 2] <= _MIN_DEPTH
        if behind.any():
            bad = np.flatnonzero(behind).tolist()
            return Measurement(None, None, reason=f"points {bad} behind the camera")
        uv, z = self.camera.project(pc)
        inside = self.camera.in_image(uv, margin=self.margin)
        if not inside.all():
            bad = np.flatnonzero(~inside).tolist()
            return Measurement(None, None, reason=f"points {bad} outside the image")
        return Measurement(uv, z)

    def reset(self) -> None:
        """No state."""


class TargetMotionEstimate(Protocol):
    """Predicts the points' pixel motion over the next period (feed-forward); added to the error."""

    def predict(self, k: int, pixels: FloatArray) -> FloatArray:
        """``(N, 2)`` predicted pixel motion [px] at step ``k`` from the measured ``pixels`` (N, 2)."""
        ...

    def reset(self) -> None:
        """Forget state between runs."""
        ...


def _resolve_sequence(sequence: str | PathLike[str] | ArrayLike) -> tuple[FloatArray, str]:
    if isinstance(sequence, (str, PathLike)):
        return load_sequence(sequence), str(sequence)
    poses = as_float_array(sequence, "sequence", (None, 4, 4), units="[m] (world-from-marker poses)")
    if poses.shape[0] == 0:
        raise ShapeError("sequence: expected at least one pose")
    R = poses[:, :3, :3]
    orthonormal = np.abs(R @ np.swapaxes(R, 1, 2) - np.eye(3)).max(axis=(1, 2)) < 1e-6
    proper = np.linalg.det(R) > 0.0
    bottom = np.abs(poses[:, 3] - [0.0, 0.0, 0.0, 1.0]).max(axis=1) < 1e-12
    bad = np.flatnonzero(~(orthonormal & proper & bottom))
    if bad.size:
        raise ShapeError(
            f"sequence: expected rigid (4, 4) poses [R p; 0 0 0 1] with R a rotation; poses {bad[:10].tolist()} are not"
        )
    return poses, "array"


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
    measurement: MeasurementSource | None = None,
    feedforward: TargetMotionEstimate | None = None,
    max_steps: int | None = None,
) -> Trace:
    """Run the servo loop along a marker sequence.

    Parameters
    ----------
    robot, camera
        The arm (kinematic: ``q ← q + dq``) and its camera.
    sequence
        ``"slow"``, ``"medium"``, ``"fast"``, a motion file's path, or ``(K, 4, 4)`` marker poses.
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
        Depth in the interaction matrix: a fixed number [m] (0.5 reproduces the report) or
        ``"true"`` (each point's depth as measured).
    q0
        Start configuration [rad]; default ``robot.home``. Must lie within the limits.
    marker_start
        ``(4, 4)`` marker pose defining the target pixels; default the workcell's starting pose.
    measurement
        Measurement source; default `ProjectedPoints`.
    feedforward
        Target motion estimate added to the error; default none.
    max_steps
        Stop after this many steps.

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
    """
    poses, seq_name = _resolve_sequence(sequence)
    if max_steps is not None:
        if int(max_steps) != max_steps or max_steps < 1:
            raise RangeError(f"max_steps: expected a whole number of steps >= 1, got {max_steps!r}")
        poses = poses[: int(max_steps)]
    pts = marker_points(points)
    n_pts = pts.shape[0]
    d = as_finite_float(dt, "dt", units="s")
    measured_tau = isinstance(tau, str)
    if measured_tau and tau != "measured":
        raise TimingError(f'tau: expected a compute time in seconds or "measured", got {tau!r}')
    tau_model = 0.0 if measured_tau else as_finite_float(tau, "tau", units="s")  # type: ignore[arg-type]
    motion_time(d, tau_model)
    lam = positive_float(gain, "gain", what="a gain")
    fixed_depth = check_depth(depth)
    q = robot.check_within_limits(robot.home if q0 is None else q0, name="q0").copy()
    start = MARKER_START if marker_start is None else as_float_array(marker_start, "marker_start", (4, 4))
    source: MeasurementSource = ProjectedPoints(camera) if measurement is None else measurement
    source.reset()
    solver.reset()
    if feedforward is not None:
        feedforward.reset()

    R, t, _ = robot.camera_kinematics(q)
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    first = source.measure(T, start, pts)
    if first.pixels is None:
        raise ShapeError(f"marker_start: the points are not visible from q0 ({first.reason})")
    servo = ImageServo(robot, camera, solver, target=first.pixels, gain=lam, depth=depth)
    target = servo.target

    K, n = poses.shape[0], robot.n
    q_log = np.empty((K, n))
    dq_log = np.zeros((K, n))
    errors = np.full((K, n_pts), np.nan)
    pixels_log = np.full((K, n_pts, 2), np.nan)
    tau_log = np.zeros(K)
    solve_log = np.zeros(K)
    status = np.empty(K, dtype=object)
    active = np.zeros(K, dtype=np.int64)
    lost = np.zeros(K, dtype=bool)
    recent_tails: deque[float] = deque(maxlen=20)
    # With tau measured, a garbage collection inside a step would land in that step's time: pause
    # the collector for the run (reference counting still frees everything the loop drops).
    paused = measured_tau and gc.isenabled()
    if paused:
        gc.disable()
    try:
        for k in range(K):
            t0 = time.perf_counter()
            R, t, J = robot.camera_kinematics(q)
            T[:3, :3], T[:3, 3] = R, t
            tm = time.perf_counter()
            m = source.measure(T, poses[k], pts)
            # The source's own wall time (a simulated camera renders here) is replaced by the time it
            # reports for the measurement itself (detection), so tau counts what a real loop would.
            t0 += time.perf_counter() - tm
            q_log[k] = q
            if m.pixels is None:
                lost[k] = True
                status[k] = "lost"
                tau_log[k] = (time.perf_counter() - t0 + m.elapsed) if measured_tau else tau_model
                continue
            uv = m.pixels
            pixels_log[k] = uv
            if m.predicted:
                lost[k] = True
            else:
                seen = uv if m.truth is None else m.truth
                diff = target - seen
                errors[k] = np.hypot(diff[:, 0], diff[:, 1])
            if fixed_depth is None and m.depths is None:
                raise DepthError('depth: "true" needs a measurement source that reports depths; give a number [m]')
            ff = None if feedforward is None else feedforward.predict(k, uv)
            if measured_tau:
                # The bounds must be set before the solve: budget 1.5 × the slowest recent remainder of
                # a step (solve and bookkeeping) so the step's actual time does not exceed the estimate;
                # at least 1 ms until 10 steps are known (the first solves set workspaces up).
                so_far = time.perf_counter() - t0 + m.elapsed
                least = _TAIL_FLOOR if len(recent_tails) >= 10 else 1e-3
                tau_est = so_far + max(1.5 * max(recent_tails, default=0.0), least)
                if tau_est >= d:
                    status[k] = "overrun"
                    tau_log[k] = tau_est
                    continue
            else:
                tau_est = tau_model
            out = servo.step(q, uv, dt=d, tau=tau_est, depths=m.depths, jacobian=J, feedforward=ff)
            step = out.step
            q = q + step.dq
            q_log[k] = q
            dq_log[k] = step.dq
            solve_log[k] = step.solve_time
            status[k] = "predicted" if m.predicted else step.status.value
            active[k] = step.active_bounds
            if measured_tau:
                tau_log[k] = time.perf_counter() - t0 + m.elapsed
                recent_tails.append(tau_log[k] - so_far)
            else:
                tau_log[k] = tau_model
    finally:
        if paused:
            gc.enable()

    tool = np.empty((K, 6))
    for k in range(K):
        P = robot.tool_pose(q_log[k])
        tool[k, :3] = P[:3, 3]
        tool[k, 3:] = rpy_from_rotation(P[:3, :3])
    span = d - tau_log
    params = {
        "robot": robot.name,
        "sequence": seq_name,
        "points": n_pts,
        "solver": getattr(solver, "name", type(solver).__name__),
        "dt": d,
        "tau": "measured" if measured_tau else tau_model,
        "gain": lam,
        "depth": depth,
    }
    return Trace(
        t=np.arange(K, dtype=np.float64) * d,
        q=q_log,
        dq=dq_log,
        joint_velocity=np.divide(dq_log, span[:, None], out=np.zeros_like(dq_log), where=span[:, None] > 0.0),
        tool_pose=tool,
        errors=errors,
        pixels=pixels_log,
        target=target,
        tau=tau_log,
        solve_time=solve_log,
        status=status.astype(str),
        active_bounds=active,
        lost=lost,
        q0=np.asarray(robot.home if q0 is None else q0, dtype=float).copy(),
        v_max=np.array(robot.v_max),
        q_min=np.array(robot.q_min),
        q_max=np.array(robot.q_max),
        dt=d,
        params=params,
    )
