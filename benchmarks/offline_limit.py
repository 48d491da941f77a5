"""The offline limit: the best any controller could do, knowing the marker's whole path in advance.

    python -m benchmarks.offline_limit --sequence medium --points 3 --dt 0.01 --limits acceleration
    python -m benchmarks.offline_limit --sequence fast --dt 0.02 --metric rms --max-steps 20 --quiet
    python -m benchmarks.offline_limit --sweep          # issue 11's 12 runs -> docs/results/offline_limit.md

Over a whole sequence of K marker poses, choose every joint step ``dq_0 … dq_{K−1}`` at once so that
the largest (``--metric max``) or the RMS (``--metric rms``) pixel error after step 0 is as small as
it can be, subject to every joint limit of the run's family at every step (`benchmarks.common`:
velocity and position for ``velocity``; velocity, position and acceleration for ``acceleration``).
The error at step k depends on the configuration ``q_k = q_0 + Σ_{i<k} dq_i`` only, exactly as in
`qpservo.simulate` with τ = 0 (each step moves for the whole period). A causal controller sees the
marker only up to now; this plan sees all of it, so no controller under the same limits can do better
than the plan's global optimum: it is the yardstick for the others.

The problem is not convex (the projection): it is solved by sequential convex programming (SCP).
Each iteration linearises every step's pixels around the current path (the exact image Jacobian
``L·J`` at the true depths), solves one sparse convex QP over the whole path with OSQP (or ProxQP)
inside a trust region on the change of ``q``, and keeps the new path only if its exact (nonlinear)
cost is lower. Each point's L2 error is bounded below by a regular polygon aligned with its current
residual (exact at the current path), so the QP has linear rows only. SCP finds a local optimum: the
bound is the best path found, and `scipy_check` solves the same problem with ``scipy.optimize``
(SLSQP on the exact constraints) as a cross-check on short problems.

Every path is replayed through `qpservo.simulate` with the family's own limits (a step "solver" that
returns the planned steps, clipped to the servo's bounds, which with braking can be tighter than the
plain position box), so the figures are `Trace.summary`'s, computed by the same code as every
controller's.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from os import PathLike
from pathlib import Path
from typing import Any, Literal, NoReturn

import numpy as np
from numpy.typing import ArrayLike
from scipy import sparse

from benchmarks.common import (
    VELOCITY_LIMITS,
    acceleration_limits,
    environment,
    get_controller,
    pa10_models,
    whole_number,
)
from benchmarks.horizon import RUNS
from qpservo import Camera, Robot, Trace, simulate
from qpservo._validation import FloatArray
from qpservo.bounds import Bounds
from qpservo.camera import point_interaction
from qpservo.errors import RangeError, ShapeError
from qpservo.limits import Limit
from qpservo.measurement import MIN_DEPTH, Measurement, ProjectedPoints, marker_points_in_camera
from qpservo.sequences import MARKER_START, SEQUENCE_NAMES, load_sequence, marker_points
from qpservo.solvers import Step, StepStatus
from qpservo.solvers.problem import LinearInequality, QuadraticTerm

__all__ = [
    "DEFAULT_CONTROLLERS",
    "FAMILIES",
    "METRICS",
    "SWEEP_RUNS",
    "OfflineProblem",
    "OfflineResult",
    "build_parser",
    "compare_controllers",
    "limit_violation",
    "main",
    "offline_problem",
    "path_errors",
    "project_feasible",
    "replay",
    "scipy_check",
    "solve_offline",
    "sweep",
]

Metric = Literal["max", "rms"]
Family = Literal["velocity", "acceleration"]
Backend = Literal["osqp", "proxqp"]

METRICS: tuple[Metric, ...] = ("max", "rms")
FAMILIES: tuple[Family, ...] = ("acceleration", "velocity")
BACKENDS: tuple[Backend, ...] = ("osqp", "proxqp")
#: The controllers compared with the limit by default, per limits family (`benchmarks.common`).
DEFAULT_CONTROLLERS: dict[str, tuple[str, ...]] = {
    "acceleration": ("pinv-scale-acc", "qp-daqp-acc", "qp-daqp-acc-ff", "mpc-daqp-acc"),
    "velocity": ("pinv-scale", "qp-daqp", "qp-daqp-ff"),
}
#: Issue 11's runs (those of `benchmarks.horizon`): medium and fast, 1 and 3 points, ΔT 50, 20, 10 ms.
SWEEP_RUNS: tuple[tuple[str, int, float], ...] = RUNS
#: Where the command writes by default.
DEFAULT_OUT = Path("docs/results/offline_limit")
#: Where ``--sweep`` writes its table by default.
DEFAULT_MARKDOWN = Path("docs/results/offline_limit.md")
#: Sides of the polygon that stands for each point's L2 error circle in the QP.
POLYGON_SIDES = 8
#: The controllers' depth in the interaction matrix [m] (the benchmarks' default, as in 2016).
CONTROLLER_DEPTH = 0.5
#: What ProxQP is given for "no bound" (OSQP takes inf).
_INF = 1e20
#: A replayed step may leave the servo's bounds by this much before the replay clips it [rad].
_CLIP_TOL = 1e-9


# ----------------------------------------------------------------------------- the problem


@dataclass(frozen=True)
class OfflineProblem:
    """One run's offline problem: the robot, the marker's whole path, the target and the limits.

    Attributes
    ----------
    robot, camera
        The arm (revolute or prismatic joints: ``q`` moves by ``q + dq``) and its camera.
    poses
        ``(K, 4, 4)`` world-from-Marker pose at each step [m].
    points
        ``(N, 3)`` the tracked points in the Marker frame [m].
    target
        ``(N, 2)`` target pixels [px]: the points seen from ``q0`` with the marker at ``marker_start``.
    marker_start
        ``(4, 4)`` the marker pose that defines the target [m].
    q0
        ``(n,)`` configuration at the start of step 0 [rad].
    dt
        Control period [s].
    limits
        ``"acceleration"`` (velocity, position, acceleration) or ``"velocity"`` (velocity and position,
        the 2016 limits).
    sequence
        The sequence's name, for records (``"array"`` for poses given as an array).
    """

    robot: Robot
    camera: Camera
    poses: FloatArray
    points: FloatArray
    target: FloatArray
    marker_start: FloatArray
    q0: FloatArray
    dt: float
    limits: Family
    sequence: str = "array"

    @property
    def steps(self) -> int:
        """K, the number of steps (marker poses)."""
        return int(self.poses.shape[0])

    @property
    def n(self) -> int:
        """Joints."""
        return int(self.robot.n)

    @property
    def n_points(self) -> int:
        """N, tracked points."""
        return int(self.points.shape[0])

    @property
    def step_max(self) -> FloatArray:
        """``(n,)`` the largest joint step, ``v_max dt`` [rad]."""
        return np.asarray(self.robot.v_max * self.dt)

    @property
    def change_max(self) -> FloatArray:
        """``(n,)`` the largest change of the joint step between periods, ``a_max dt²`` [rad] (``inf``
        for the velocity limits)."""
        if self.limits == "velocity":
            return np.full(self.n, np.inf)
        return np.asarray(self.robot.a_max * self.dt * self.dt)

    def servo_limits(self) -> tuple[Limit, ...]:
        """The limits a controller of this family enforces (`benchmarks.common`)."""
        return acceleration_limits() if self.limits == "acceleration" else VELOCITY_LIMITS

    def label(self) -> str:
        """``medium_3pt_10ms_acceleration``: the run, for file names."""
        return f"{self.sequence}_{self.n_points}pt_{self.dt * 1e3:g}ms_{self.limits}"


def offline_problem(
    robot: Robot,
    camera: Camera,
    sequence: str | PathLike[str] | ArrayLike,
    points: int | ArrayLike,
    *,
    dt: float,
    limits: Family = "acceleration",
    max_steps: int | None = None,
) -> OfflineProblem:
    """The offline problem of the run ``simulate(robot, camera, sequence, points, dt=dt, limits=...)``.

    Parameters
    ----------
    robot, camera
        The arm and its camera; the arm must have as many coordinates as motions (``robot.simple``).
    sequence
        ``"slow"``, ``"medium"``, ``"fast"``, a motion file, or ``(K, 4, 4)`` marker poses [m].
    points
        ``1``, ``3``, ``4`` or ``(N, 3)`` points in the Marker frame [m].
    dt
        Control period [s], > 0.
    limits
        ``"acceleration"`` or ``"velocity"``: the family of `benchmarks.common`.
    max_steps
        Keep only the first ``max_steps`` poses (>= 1).

    Returns
    -------
    OfflineProblem
        With the target pixels of `qpservo.simulate` (the points seen from ``robot.home`` with the
        marker at `MARKER_START` for a named sequence or a file, at the first pose for an array).

    Raises
    ------
    ShapeError
        For an unknown sequence, a robot whose configurations are not its motions, or points not
        visible at the start.
    RangeError
        For ``dt <= 0``, an unknown ``limits`` or ``max_steps < 1``.
    """
    if not isinstance(robot, Robot) or not robot.simple:
        raise ShapeError("robot: expected a qpservo.Robot with revolute or prismatic joints only (robot.simple)")
    if not isinstance(camera, Camera):
        raise ShapeError(f"camera: expected a qpservo.Camera, got {type(camera).__name__}")
    try:
        d = float(dt)
    except (TypeError, ValueError):
        raise RangeError(f"dt: expected a control period > 0 s, got {dt!r}") from None
    if not math.isfinite(d) or d <= 0.0:
        raise RangeError(f"dt: expected a control period > 0 s, got {dt!r}")
    if limits not in FAMILIES:
        raise RangeError(f"limits: expected one of {FAMILIES}, got {limits!r}")
    if limits == "acceleration" and not np.isfinite(robot.a_max).all():
        raise RangeError("limits: the acceleration limits need finite robot.a_max")
    named = isinstance(sequence, (str, PathLike))
    if named:
        poses, name = load_sequence(sequence), str(sequence)  # type: ignore[arg-type]
    else:
        poses, name = np.asarray(sequence, dtype=float), "array"
        if poses.ndim != 3 or poses.shape[1:] != (4, 4) or poses.shape[0] == 0:
            raise ShapeError(f"sequence: expected (K, 4, 4) marker poses [m], got shape {poses.shape}")
    if max_steps is not None:
        if int(max_steps) != max_steps or int(max_steps) < 1:
            raise RangeError(f"max_steps: expected a whole number of steps >= 1, got {max_steps!r}")
        poses = poses[: int(max_steps)]
    pts = marker_points(points)
    q0 = np.array(robot.home, dtype=float)
    start = np.array(MARKER_START if named else poses[0], dtype=float)
    first = ProjectedPoints(camera).measure(robot.camera_pose(q0), start, pts)
    if first.pixels is None:
        raise ShapeError(f"sequence: the points are not visible from q0 at the marker's start ({first.reason})")
    return OfflineProblem(
        robot=robot,
        camera=camera,
        poses=np.ascontiguousarray(poses),
        points=pts,
        target=np.array(first.pixels),
        marker_start=start,
        q0=q0,
        dt=d,
        limits=limits,
        sequence=name,
    )


# ----------------------------------------------------------------------------- exact evaluation


def _configurations(problem: OfflineProblem, dq: FloatArray) -> FloatArray:
    """``(K + 1, n)``: ``q_0`` then the configuration after each step [rad], summed as `Robot.integrate`."""
    Q = np.empty((dq.shape[0] + 1, problem.n))
    Q[0] = problem.q0
    for k in range(dq.shape[0]):
        Q[k + 1] = Q[k] + dq[k]
    return Q


def _check_path(problem: OfflineProblem, dq: ArrayLike) -> FloatArray:
    d = np.asarray(dq, dtype=float)
    if d.shape != (problem.steps, problem.n):
        raise ShapeError(f"dq: expected ({problem.steps}, {problem.n}) joint steps [rad], got {d.shape}")
    return d


def path_errors(problem: OfflineProblem, dq: ArrayLike) -> FloatArray:
    """The exact per-point pixel error ``‖target − s_k‖`` at every step of a planned path.

    Parameters
    ----------
    problem
        The offline problem.
    dq
        ``(K, n)`` the joint steps [rad].

    Returns
    -------
    errors : ndarray
        ``(K, N)`` [px], as `Trace.errors` (NaN where a point is behind the camera; a point outside
        the image still has its error here, where the trace would count the step as lost).
    """
    Q = _configurations(problem, _check_path(problem, dq))
    cam = problem.camera
    out = np.empty((problem.steps, problem.n_points))
    for k in range(problem.steps):
        pc = marker_points_in_camera(problem.robot.camera_pose(Q[k]), problem.poses[k], problem.points)
        z = np.where(pc[:, 2] > MIN_DEPTH, pc[:, 2], np.nan)
        du = problem.target[:, 0] - (cam.cx + cam.fx * pc[:, 0] / z)
        dv = problem.target[:, 1] - (cam.cy + cam.fy * pc[:, 1] / z)
        out[k] = np.hypot(du, dv)
    return out


def _cost(errors: FloatArray, metric: Metric) -> float:
    """The metric after step 0: the largest step error [px], or the mean squared step error (RMS²) [px²]."""
    e = errors[1:]
    if e.size == 0:
        return 0.0
    if not np.isfinite(e).all():
        return math.inf
    step = e.max(axis=1)
    return float(step.max()) if metric == "max" else float(np.mean(step * step))


def _figure(cost: float, metric: Metric) -> float:
    """The cost in pixels: the largest error, or the RMS (the square root of the mean square) [px]."""
    return cost if metric == "max" else math.sqrt(cost)


def project_feasible(problem: OfflineProblem, dq: ArrayLike) -> FloatArray:
    """The nearest path, step by step, that meets the exact limits.

    Each step in turn is clipped to the velocity box, the acceleration box around the previous step
    (the velocity before step 0 is 0) and the position box from where the path has got to. Where the
    acceleration and position boxes do not meet (not reached from a path the QP returns, whose residual
    is far below the limits' margins) the acceleration box wins and `limit_violation` reports it.

    Parameters
    ----------
    problem
        The offline problem.
    dq
        ``(K, n)`` joint steps [rad].

    Returns
    -------
    dq : ndarray
        ``(K, n)`` the projected steps [rad].
    """
    d = np.array(_check_path(problem, dq))
    robot = problem.robot
    vel, acc = problem.step_max, problem.change_max
    q = problem.q0.copy()
    prev = np.zeros(problem.n)
    for k in range(d.shape[0]):
        lo = np.maximum(-vel, prev - acc)
        hi = np.minimum(vel, prev + acc)
        plo = np.maximum(lo, robot.q_min - q)
        phi = np.minimum(hi, robot.q_max - q)
        ok = plo <= phi
        d[k] = np.clip(d[k], np.where(ok, plo, lo), np.where(ok, phi, hi))
        q = q + d[k]
        prev = d[k]
    return d


def limit_violation(problem: OfflineProblem, dq: ArrayLike) -> float:
    """The largest violation of the exact limits along a path, relative to each limit.

    Parameters
    ----------
    problem
        The offline problem.
    dq
        ``(K, n)`` joint steps [rad].

    Returns
    -------
    float
        The largest of ``|dq| / (v_max dt) − 1``, ``|dq_k − dq_{k−1}| / (a_max dt²) − 1`` (acceleration
        limits) and the distance outside the position limits over their range; <= 0 for a feasible path.
    """
    d = _check_path(problem, dq)
    Q = _configurations(problem, d)[1:]
    robot = problem.robot
    worst = float(np.max(np.abs(d) / problem.step_max - 1.0))
    if problem.limits == "acceleration":
        change = np.diff(d, axis=0, prepend=np.zeros((1, problem.n)))
        worst = max(worst, float(np.max(np.abs(change) / problem.change_max - 1.0)))
    span = robot.q_max - robot.q_min
    outside = np.maximum(Q - robot.q_max, robot.q_min - Q) / span
    return max(worst, float(np.max(outside)))


# ----------------------------------------------------------------------------- replay through simulate


class _CountingSource:
    """`ProjectedPoints` that counts the steps (`simulate` measures once a step), for `_Replay`."""

    def __init__(self, camera: Camera) -> None:
        self._source = ProjectedPoints(camera)
        self.step = -1

    def measure(self, camera_pose: FloatArray, marker_pose: FloatArray, points: FloatArray) -> Measurement:
        self.step += 1
        return self._source.measure(camera_pose, marker_pose, points)

    def reset(self) -> None:
        self.step = -1


class _Replay:
    """A step "solver" that returns the planned step of the current step, clipped to the servo's bounds."""

    name = "offline"

    def __init__(self, dq: FloatArray, clock: _CountingSource) -> None:
        self._dq = dq
        self._clock = clock
        self.clipped = 0.0  # the largest clip of a planned step [rad]

    def reset(self) -> None:
        self.clipped = 0.0

    def solve(
        self,
        Z: FloatArray,
        dU: FloatArray,
        bounds: Bounds,
        *,
        constraints: Sequence[LinearInequality] = (),
        terms: Sequence[QuadraticTerm] = (),
        deadline: float | None = None,
    ) -> Step:
        return self.solve_trusted(Z, dU, bounds, constraints, terms, deadline)

    def solve_trusted(
        self,
        Z: FloatArray,
        dU: FloatArray,
        bounds: Bounds,
        constraints: Sequence[LinearInequality],
        terms: Sequence[QuadraticTerm],
        deadline: float | None,
    ) -> Step:
        plan = self._dq[self._clock.step]
        dq = np.clip(plan, bounds.lb, bounds.ub)
        self.clipped = max(self.clipped, float(np.max(np.abs(dq - plan))))
        r = Z @ dq - dU
        active = int(np.count_nonzero((dq <= bounds.lb + 1e-9) | (dq >= bounds.ub - 1e-9)))
        return Step(dq, StepStatus.OPTIMAL, 0.0, 0.5 * float(r @ r), active)


def replay(problem: OfflineProblem, dq: ArrayLike) -> tuple[Trace, float]:
    """Run `qpservo.simulate` with the planned steps and the family's limits: the controllers' own code.

    Parameters
    ----------
    problem
        The offline problem.
    dq
        ``(K, n)`` joint steps [rad].

    Returns
    -------
    trace : Trace
        The run; ``summary()`` gives the path's figures. A step where the points leave the image is
        lost there, as for any controller, and the servo brakes instead of taking the planned step.
    clipped : float
        The largest change the servo's bounds (velocity, position with braking, acceleration) made to
        a planned step [rad]; 0 when the plan meets them as planned.
    """
    d = _check_path(problem, dq)
    clock = _CountingSource(problem.camera)
    solver = _Replay(d, clock)
    trace = simulate(
        problem.robot,
        problem.camera,
        problem.poses,
        problem.points,
        solver=solver,
        dt=problem.dt,
        target=problem.target,
        marker_start=problem.marker_start,
        measurement=clock,
        limits=problem.servo_limits(),
    )
    return trace, solver.clipped if solver.clipped > _CLIP_TOL else 0.0


# ----------------------------------------------------------------------------- the convex sub-problem


def _linearise(problem: OfflineProblem, Q: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Residuals and Jacobians of the pixels at steps 1 … K − 1 of a path.

    Parameters
    ----------
    problem
        The offline problem.
    Q
        ``(K + 1, n)`` the path's configurations [rad] (`_configurations`).

    Returns
    -------
    res : ndarray
        ``(K − 1, N, 2)`` ``target − s_k`` [px].
    jac : ndarray
        ``(K − 1, N, 2, n)`` ``ds_k / dq_k`` = ``L·J`` at the true depths [px/rad].
    """
    K, N, n = problem.steps, problem.n_points, problem.n
    cam = problem.camera
    res = np.empty((K - 1, N, 2))
    jac = np.empty((K - 1, N, 2, n))
    T = np.eye(4)
    for k in range(1, K):
        R, t, J = problem.robot.camera_kinematics(Q[k])
        T[:3, :3], T[:3, 3] = R, t
        pc = marker_points_in_camera(T, problem.poses[k], problem.points)
        z = pc[:, 2]
        if (z <= MIN_DEPTH).any():
            raise ShapeError(f"dq: the path puts points behind the camera at step {k}")
        uv = np.column_stack((cam.cx + cam.fx * pc[:, 0] / z, cam.cy + cam.fy * pc[:, 1] / z))
        res[k - 1] = problem.target - uv
        jac[k - 1] = (point_interaction(cam.fx, cam.fy, cam.cx, cam.cy, uv, z) @ J).reshape(N, 2, n)
    return res, jac


class _Backend:
    """OSQP or ProxQP (sparse), set up once; later solves change the vectors and the cut rows' values."""

    def __init__(self, name: Backend, *, tolerance: float) -> None:
        self.name = name
        self.tolerance = tolerance
        self._solver: Any = None

    def solve(
        self, P: sparse.csc_matrix, g: FloatArray, A: sparse.csc_matrix, lo: FloatArray, hi: FloatArray
    ) -> tuple[FloatArray | None, int]:
        """The minimiser of ``½ xᵀPx + gᵀx`` s.t. ``lo <= A x <= hi`` (None if not solved), and the iterations."""
        if self.name == "osqp":
            return self._osqp(P, g, A, lo, hi)
        return self._proxqp(P, g, A, np.maximum(lo, -_INF), np.minimum(hi, _INF))

    def _osqp(
        self, P: sparse.csc_matrix, g: FloatArray, A: sparse.csc_matrix, lo: FloatArray, hi: FloatArray
    ) -> tuple[FloatArray | None, int]:
        import osqp

        if self._solver is None:
            self._solver = osqp.OSQP()
            self._solver.setup(
                P=sparse.triu(P, format="csc"),
                q=g,
                A=A,
                l=lo,
                u=hi,
                verbose=False,
                eps_abs=self.tolerance,
                eps_rel=self.tolerance,
                max_iter=50_000,
                polishing=False,  # fails on these problems more often than not, and costs a solve
                warm_starting=True,
            )
        else:
            self._solver.update(q=g, l=lo, u=hi, Ax=A.data)
        r = self._solver.solve(raise_error=False)
        x = np.asarray(r.x, dtype=float)
        solved = r.info.status_val in (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)
        return (x if solved and np.isfinite(x).all() else None), int(r.info.iter)

    def _proxqp(
        self, P: sparse.csc_matrix, g: FloatArray, A: sparse.csc_matrix, lo: FloatArray, hi: FloatArray
    ) -> tuple[FloatArray | None, int]:
        import proxsuite

        px = proxsuite.proxqp
        if self._solver is None:
            self._solver = px.sparse.QP(P.shape[0], 0, A.shape[0])
            settings = self._solver.settings
            settings.eps_abs, settings.eps_rel, settings.verbose = self.tolerance, 0.0, False
            settings.max_iter = 50_000
            self._solver.init(P, g, None, None, A, lo, hi)
        else:
            # Without a new preconditioner ProxQP 0.8 calls the updated problem primal infeasible.
            self._solver.update(g=g, C=A, l=lo, u=hi, update_preconditioner=True)
        self._solver.solve()
        info = self._solver.results.info
        x = np.array(self._solver.results.x, dtype=float)
        solved = info.status == px.QPSolverOutput.PROXQP_SOLVED
        return (x if solved and np.isfinite(x).all() else None), int(info.iter)


@dataclass
class _SubProblem:
    """The QP of one SCP iteration, in the sparse state-space form of a predictive controller.

    The unknowns are changes to the current path, each scaled by its own limit so that every box is
    of order one (OSQP's iterations depend on it: unscaled, the acceleration tube ``a_max dt²`` is 100
    times narrower than the steps it constrains):

    - ``a_k`` (acceleration family only): the change of the step change ``dq_k − dq_{k−1}``, in units of
      ``a_max dt²``;
    - ``v_k``: the change of the step ``dq_k``, in units of ``v_max dt``;
    - ``p_k``: the change of ``q_{k+1}``, in units of ``SCALE_Q`` [rad];
    - ``τ`` (``metric="max"``, one) or ``τ_k`` (``"rms"``, one a step k >= 1), in units of ``scale_px``.

    Equality rows chain them (``v_k = v_{k−1} + a_k``, ``p_k = p_{k−1} + v_k``, zero before step 0);
    boxes hold the velocity, acceleration and position limits and the trust region; and the cuts
    ``uᵀ(r̄_kj − Z̄_kj δq_k) <= τ`` bound each point's error at each step k >= 1 from below by a
    regular polygon aligned with its residual. The cost is ``½τ²`` (the same minimiser as ``τ``, and
    strictly convex) or ``mean τ_k²`` [px²], plus a proximal term ``½ ρ‖δq‖²``.
    """

    problem: OfflineProblem
    metric: Metric
    sides: int
    prox: float
    backend: _Backend
    scale_px: float = 100.0
    A: sparse.csc_matrix = field(init=False)
    P: sparse.csc_matrix = field(init=False)
    g: FloatArray = field(init=False)
    n_tau: int = field(init=False)
    _cut_entries: np.ndarray = field(init=False)

    #: The unit of the position unknowns [rad].
    SCALE_Q = 0.01

    def __post_init__(self) -> None:
        pb = self.problem
        K, n, N, M = pb.steps, pb.n, pb.n_points, self.sides
        Kn = K * n
        acc = pb.limits == "acceleration"
        nt = 1 if self.metric == "max" else K - 1
        self.n_tau = nt
        w = np.tile(pb.step_max, K)
        I = sparse.identity(Kn, format="csc")
        shift = sparse.kron(sparse.eye(K, k=-1), sparse.identity(n), format="csc")  # x_{k−1}
        Z = sparse.csc_matrix((Kn, Kn))
        # Unknowns [a?, v, p, τ]; the chains are divided by their left side's unit.
        blocks_eq = []
        if acc:
            c = np.tile(pb.change_max, K)
            blocks_eq.append([-sparse.diags(c / w), I - shift, Z])
        blocks_eq.append([*([Z] if acc else []), -sparse.diags(w / self.SCALE_Q), I - shift])
        n_x = (3 if acc else 2) * Kn
        eq = sparse.bmat(blocks_eq, format="coo")
        box = sparse.identity(n_x, format="coo")
        lin = sparse.vstack((eq, box), format="coo")
        n_lin = lin.shape[0]
        p0 = n_x - Kn  # where p starts
        # Cut rows, k = 1 … K − 1 (on p_{k−1}), point j, direction m: n entries on p, one on τ.
        kk, jj, mm = np.meshgrid(np.arange(K - 1), np.arange(N), np.arange(M), indexing="ij")
        cut = (kk * N * M + jj * M + mm).ravel()
        cut_rows = n_lin + nt + np.repeat(cut, n + 1)
        cols_q = p0 + kk.ravel()[:, None] * n + np.arange(n)[None, :]
        cols_t = n_x + (np.zeros_like(cut) if nt == 1 else kk.ravel())
        cut_cols = np.column_stack((cols_q, cols_t)).ravel()
        rows = np.concatenate((lin.row, n_lin + np.arange(nt), cut_rows))
        cols = np.concatenate((lin.col, n_x + np.arange(nt), cut_cols))
        fixed = np.concatenate((lin.data, np.ones(nt)))
        # Tag each entry with its place in our order, so the CSC data array can be written in it later.
        tags = np.arange(1, rows.size + 1, dtype=float)
        A = sparse.csc_matrix((tags, (rows, cols)), shape=(n_lin + nt + cut.size, n_x + nt))
        where = np.empty(rows.size, dtype=np.int64)
        where[A.data.astype(np.int64) - 1] = np.arange(rows.size)
        A.data[where[: fixed.size]] = fixed
        A.data[where[fixed.size :]] = 1.0  # placeholders, overwritten by every solve
        self.A = A
        self._cut_entries = where[fixed.size :]
        self._n_eq = eq.shape[0]
        self._n_x = n_x
        weight = self.scale_px**2 * (1.0 if nt == 1 else 2.0 / nt)
        diag = np.zeros(n_x + nt)
        diag[p0:n_x] = self.prox * self.SCALE_Q**2
        diag[n_x:] = weight
        self.P = sparse.diags(diag, format="csc")
        self.g = np.zeros(n_x + nt)

    def solve(
        self, Q: FloatArray, res: FloatArray, jac: FloatArray, radius: float
    ) -> tuple[FloatArray | None, float, int]:
        """The QP's answer around the path ``Q``.

        Parameters
        ----------
        Q
            ``(K + 1, n)`` the current path's configurations [rad].
        res, jac
            Its residuals ``(K − 1, N, 2)`` [px] and Jacobians ``(K − 1, N, 2, n)`` [px/rad] (`_linearise`).
        radius
            Trust radius on each ``|δq|`` [rad].

        Returns
        -------
        delta : ndarray or None
            ``(K, n)`` the change of ``q_1 … q_K`` [rad], or None if the backend returned nothing.
        model : float
            The polygon model's cost at ``delta`` (`_cost`'s units), evaluated from ``delta`` itself.
        iterations : int
            The backend's iterations.
        """
        pb = self.problem
        K, n, M = pb.steps, pb.n, self.sides
        robot = pb.robot
        sq, st = self.SCALE_Q, self.scale_px
        dq = np.diff(Q, axis=0)
        lo = [np.zeros(self._n_eq)]
        hi = [np.zeros(self._n_eq)]
        if pb.limits == "acceleration":
            change = np.diff(dq, axis=0, prepend=np.zeros((1, n)))
            lo.append(((-pb.change_max - change) / pb.change_max).ravel())
            hi.append(((pb.change_max - change) / pb.change_max).ravel())
        lo.append(((-pb.step_max - dq) / pb.step_max).ravel())
        hi.append(((pb.step_max - dq) / pb.step_max).ravel())
        lo.append((np.maximum(robot.q_min - Q[1:], -radius) / sq).ravel())
        hi.append((np.minimum(robot.q_max - Q[1:], radius) / sq).ravel())
        lo.append(np.zeros(self.n_tau))
        hi.append(np.full(self.n_tau, np.inf))
        U = _polygon(res, M)
        # uᵀ(r̄ − Z̄ sq p) <= st τ  ⇔  −sq uᵀZ̄ p − st τ <= −uᵀr̄.
        coef = -sq * np.einsum("knmc,kncj->knmj", U, jac)
        data = np.concatenate((coef, np.full((*coef.shape[:-1], 1), -st)), axis=-1).ravel()
        self.A.data[self._cut_entries] = data
        lo.append(np.full(coef.shape[0] * coef.shape[1] * M, -np.inf))
        hi.append(-np.einsum("knmc,knc->knm", U, res).ravel())
        x, iters = self.backend.solve(self.P, self.g, self.A, np.concatenate(lo), np.concatenate(hi))
        if x is None:
            return None, math.nan, iters
        delta = sq * x[self._n_x - K * n : self._n_x].reshape(K, n)
        return delta, _model_cost(res, jac, U, delta, self.metric), iters


def _polygon(res: FloatArray, sides: int) -> FloatArray:
    """``(K − 1, N, M, 2)`` unit directions ``rot(2πm/M) r̄/‖r̄‖`` of the polygon cuts of each residual."""
    norm = np.linalg.norm(res, axis=-1, keepdims=True)
    unit = np.where(norm > 0.0, res / np.where(norm > 0.0, norm, 1.0), np.array([1.0, 0.0]))
    ang = 2.0 * np.pi * np.arange(sides) / sides
    c, s = np.cos(ang), np.sin(ang)
    U = np.empty((*res.shape[:2], sides, 2))
    U[..., 0] = c * unit[..., 0:1] - s * unit[..., 1:2]
    U[..., 1] = s * unit[..., 0:1] + c * unit[..., 1:2]
    return U


def _model_cost(res: FloatArray, jac: FloatArray, U: FloatArray, delta: FloatArray, metric: Metric) -> float:
    """The polygon model's cost of the change ``delta`` ``(K, n)`` [rad] (`_cost`'s units)."""
    lin = res - np.einsum("kncj,kj->knc", jac, delta[:-1])
    step = np.maximum(np.einsum("knmc,knc->knm", U, lin).max(axis=(1, 2)), 0.0)
    if step.size == 0:
        return 0.0
    return float(step.max()) if metric == "max" else float(np.mean(step * step))


# ----------------------------------------------------------------------------- SCP


@dataclass(frozen=True)
class OfflineResult:
    """The best path the SCP found, replayed through `qpservo.simulate`.

    Attributes
    ----------
    problem
        The offline problem.
    metric
        What was minimised: ``"max"`` (the largest step error after step 0) or ``"rms"``.
    dq
        ``(K, n)`` the planned joint steps [rad], meeting the exact limits.
    trace
        The replay (`replay`) of the path: ``trace.q`` ``(K, n)`` the configuration after each step
        [rad], ``trace.errors`` ``(K, N)`` the per-point pixel errors [px].
    summary
        ``trace.summary()``.
    violation
        `limit_violation` of the plan: the largest relative violation of the exact limits (<= 0: none).
    clipped
        The largest change the servo's bounds made to a planned step in the replay [rad] (`replay`).
    iterations
        SCP iterations (QP solves).
    accepted
        Iterations whose path lowered the exact cost.
    qp_iterations
        The backend's iterations, summed.
    wall_time_s
        Wall time of the SCP and the replay [s].
    solver
        The QP backend.
    converged
        Whether the SCP stopped on its tolerance (else on its iteration limit).
    history
        The exact cost after each accepted iteration (the first is the start path's), in pixels:
        the largest step error, or the RMS [px].
    """

    problem: OfflineProblem
    metric: Metric
    dq: FloatArray
    trace: Trace
    summary: dict[str, Any]
    violation: float
    clipped: float
    iterations: int
    accepted: int
    qp_iterations: int
    wall_time_s: float
    solver: str
    converged: bool
    history: tuple[float, ...]

    @property
    def max_error_px(self) -> float:
        """The largest pixel error after step 0 of the path (`Trace.summary`) [px]."""
        return float(self.summary["max_error_after_start_px"])

    @property
    def rms_error_px(self) -> float:
        """The RMS pixel error after step 0 of the path (`Trace.summary`) [px]."""
        return float(self.summary["rms_error_after_start_px"])

    @property
    def bound_px(self) -> float:
        """The minimised figure [px]: ``max_error_px`` or ``rms_error_px``."""
        return self.max_error_px if self.metric == "max" else self.rms_error_px

    @property
    def violations(self) -> int:
        """Steps of the replay that violate a limit of the family (velocity, position, acceleration), summed."""
        return _violations(self.summary, self.problem.limits)

    def record(self) -> dict[str, Any]:
        """The result's figures as JSON-ready values."""
        pb = self.problem
        return {
            "sequence": pb.sequence,
            "points": pb.n_points,
            "dt": pb.dt,
            "steps": pb.steps,
            "limits": pb.limits,
            "metric": self.metric,
            "bound_px": self.bound_px,
            "max_error_after_start_px": self.max_error_px,
            "rms_error_after_start_px": self.rms_error_px,
            "lost_steps": int(self.summary["lost_steps"]),
            "violations": self.violations,
            "limit_violation": self.violation,
            "replay_clip_rad": self.clipped,
            "solver": self.solver,
            "converged": self.converged,
            "iterations": self.iterations,
            "accepted": self.accepted,
            "qp_iterations": self.qp_iterations,
            "wall_time_s": self.wall_time_s,
            "history_px": list(self.history),
        }


def solve_offline(
    problem: OfflineProblem,
    *,
    metric: Metric = "max",
    solver: Backend = "osqp",
    initial: ArrayLike | None = None,
    radius: float = 0.02,
    tolerance: float = 1e-3,
    max_iterations: int = 100,
    sides: int = POLYGON_SIDES,
    prox: float = 1.0,
    qp_tolerance: float = 1e-4,
    verbose: bool = False,
) -> OfflineResult:
    """The best path for ``metric`` by sequential convex programming with a trust region.

    From the start path (the robot standing still, unless ``initial`` is given), each iteration
    linearises every step's pixels around the current path, solves the sparse QP (`_SubProblem`)
    within ``‖q − q̄‖∞ <= radius``, projects the answer onto the exact limits (`project_feasible`) and
    evaluates it exactly. It is kept if the exact cost fell. The radius doubles when the model
    predicted the fall well (ratio > 0.75) and the step reached the radius, and halves when it did not
    (ratio < 0.25, or a rejected step). It stops when the model's predicted fall is below
    ``tolerance`` times the cost, in pixels (a local optimum of the polygon model, to that
    tolerance), when the radius falls below 1e-6 rad, or after ``max_iterations`` solves.

    Parameters
    ----------
    problem
        The offline problem.
    metric
        ``"max"``: the largest step error after step 0; ``"rms"``: their RMS.
    solver
        ``"osqp"`` or ``"proxqp"`` (sparse).
    initial
        ``(K, n)`` joint steps [rad] to start from (projected onto the limits); default all zero.
    radius
        The first trust radius [rad], > 0.
    tolerance
        Relative tolerance on the predicted fall of the cost [px/px], > 0.
    max_iterations
        The most QP solves, >= 1.
    sides
        Sides of the polygon that stands for each point's error circle, >= 4.
    prox
        Weight ρ of the proximal term ``½ ρ ‖q − q̄‖²`` [px²/rad²], >= 0.
    qp_tolerance
        The backend's absolute and relative tolerance, > 0.
    verbose
        Print one line an iteration on stderr.

    Returns
    -------
    OfflineResult
        The path, feasible for the exact limits, replayed through `qpservo.simulate`.

    Raises
    ------
    RangeError
        For an unknown metric or solver, or a bad radius, tolerance, iteration limit, polygon or prox.
    """
    if metric not in METRICS:
        raise RangeError(f"metric: expected one of {METRICS}, got {metric!r}")
    if solver not in BACKENDS:
        raise RangeError(f"solver: expected one of {BACKENDS}, got {solver!r}")
    for name, value, ok in (
        ("radius", radius, radius > 0.0),
        ("tolerance", tolerance, tolerance > 0.0),
        ("max_iterations", max_iterations, int(max_iterations) >= 1),
        ("sides", sides, int(sides) >= 4),
        ("prox", prox, prox >= 0.0),
        ("qp_tolerance", qp_tolerance, qp_tolerance > 0.0),
    ):
        if not ok or not math.isfinite(value):
            raise RangeError(f"{name}: got {value!r}; see solve_offline's parameters for the range")
    t0 = time.perf_counter()
    K, n = problem.steps, problem.n
    dq = project_feasible(problem, np.zeros((K, n)) if initial is None else initial)
    Q = _configurations(problem, dq)
    cost = _cost(path_errors(problem, dq), metric)
    history = [_figure(cost, metric)]
    iterations = accepted = qp_iters = 0
    converged = K < 2
    if K >= 2:
        sub = _SubProblem(problem, metric, int(sides), float(prox), _Backend(solver, tolerance=qp_tolerance))
        res, jac = _linearise(problem, Q)
        while iterations < max_iterations and not converged:
            iterations += 1
            delta, model, it = sub.solve(Q, res, jac, radius)
            qp_iters += it
            if delta is None:
                radius *= 0.5
                converged = radius < 1e-6
                continue
            predicted = cost - model
            if _figure(cost, metric) - _figure(max(model, 0.0), metric) <= tolerance * _figure(cost, metric):
                converged = True
                break
            trial = project_feasible(problem, np.diff(Q[:1], axis=0, append=Q[1:] + delta))
            trial_cost = _cost(path_errors(problem, trial), metric)
            ratio = (cost - trial_cost) / predicted
            reach = float(np.max(np.abs(delta)))
            if verbose:
                print(
                    f"  SCP {iterations:3d}: cost {_figure(cost, metric):9.4f} px, "
                    f"model {_figure(model, metric):9.4f}, trial {_figure(trial_cost, metric):9.4f}, "
                    f"radius {radius:.1e} rad, QP {it} iterations",
                    file=sys.stderr,
                )
            if trial_cost < cost:
                dq, cost = trial, trial_cost
                Q = _configurations(problem, dq)
                res, jac = _linearise(problem, Q)
                accepted += 1
                history.append(_figure(cost, metric))
                if ratio > 0.75 and reach > 0.9 * radius:
                    radius = min(2.0 * radius, 1.0)
                elif ratio < 0.25:
                    radius *= 0.5
            else:
                radius = 0.5 * min(radius, reach)
                converged = radius < 1e-6
    trace, clipped = replay(problem, dq)
    return OfflineResult(
        problem=problem,
        metric=metric,
        dq=dq,
        trace=trace,
        summary=trace.summary(),
        violation=limit_violation(problem, dq),
        clipped=clipped,
        iterations=iterations,
        accepted=accepted,
        qp_iterations=qp_iters,
        wall_time_s=time.perf_counter() - t0,
        solver=solver,
        converged=converged,
        history=tuple(history),
    )


# ----------------------------------------------------------------------------- the scipy cross-check


def scipy_check(problem: OfflineProblem, *, metric: Metric = "max", initial: ArrayLike | None = None) -> float:
    """The same problem solved by ``scipy.optimize`` (SLSQP on the exact, nonlinear error constraints).

    Unknowns: the joint steps ``dq`` and an epigraph variable: ``metric="max"``, one ``t >= e_kj`` for
    every step k >= 1 and point j, the cost ``t`` [px]; ``"rms"``, one ``t_k >= e_kj²`` a step (smooth
    everywhere, where ``t_k >= e_kj`` is not at 0), the cost ``mean t_k`` [px²]. The limits are linear
    rows on ``dq``. Dense and slow: for short problems only (tens of steps).

    Parameters
    ----------
    problem
        The offline problem.
    metric
        ``"max"`` or ``"rms"``.
    initial
        ``(K, n)`` joint steps to start from [rad]; default all zero.

    Returns
    -------
    float
        The figure of scipy's path, projected onto the limits and evaluated exactly: the largest or the
        RMS step error after step 0 [px].
    """
    from scipy.optimize import minimize

    if metric not in METRICS:
        raise RangeError(f"metric: expected one of {METRICS}, got {metric!r}")
    K, n, N = problem.steps, problem.n, problem.n_points
    if K < 2:
        return 0.0
    nd = K * n
    nt = 1 if metric == "max" else K - 1
    lower = np.tril(np.ones((K, K)), k=-1)  # q_k − q_0 = Σ_{i<k} dq_i, k = 0 … K − 1
    reach = np.kron(np.tril(np.ones((K, K))), np.eye(n))  # q_{k+1} − q_0, k = 0 … K − 1
    tcol = np.zeros((K - 1, nt))
    tcol[:, 0 if nt == 1 else slice(None)] = 1.0 if nt == 1 else np.eye(K - 1)
    tcol = np.repeat(tcol, N, axis=0)  # the epigraph variable of each (step, point)

    def split(x: FloatArray) -> tuple[FloatArray, FloatArray]:
        return x[:nd].reshape(K, n), x[nd:]

    def errors(x: FloatArray) -> FloatArray:
        dq, t = split(x)
        res, _ = _linearise(problem, _configurations(problem, dq))
        e = np.linalg.norm(res, axis=-1).ravel()
        return np.asarray(t[0] - e if nt == 1 else t[np.arange(K - 1).repeat(N)] - e * e)

    def errors_jac(x: FloatArray) -> FloatArray:
        dq, _ = split(x)
        res, jac = _linearise(problem, _configurations(problem, dq))
        # d‖r‖ / dq_k = −r̂ᵀZ (max), d‖r‖² / dq_k = −2rᵀZ (rms)
        w = res / np.maximum(np.linalg.norm(res, axis=-1, keepdims=True), 1e-12) if nt == 1 else 2.0 * res
        de_dq = -np.einsum("knc,kncj->knj", w, jac).reshape((K - 1) * N, n)
        before = np.repeat(lower[1:], N, axis=0)  # (step, point) × i: whether dq_i moves q_k
        dense = (before[:, :, None] * de_dq[:, None, :]).reshape((K - 1) * N, nd)
        return np.hstack((-dense, tcol))

    def cost(x: FloatArray) -> float:
        return float(x[nd]) if nt == 1 else float(np.mean(x[nd:]))

    def cost_grad(x: FloatArray) -> FloatArray:
        g = np.zeros_like(x)
        g[nd:] = 1.0 / nt
        return g

    robot = problem.robot
    step = np.tile(problem.step_max, K)
    linear = [(reach, np.tile(robot.q_min - problem.q0, K), np.tile(robot.q_max - problem.q0, K))]
    if problem.limits == "acceleration":
        D = np.kron(np.eye(K) - np.eye(K, k=-1), np.eye(n))
        linear.append((D, -np.tile(problem.change_max, K), np.tile(problem.change_max, K)))
    constraints: list[dict[str, Any]] = [{"type": "ineq", "fun": errors, "jac": errors_jac}]
    for M, lo, hi in linear:
        Mx = np.hstack((M, np.zeros((M.shape[0], nt))))
        constraints.append({"type": "ineq", "fun": lambda x, M=Mx, lo=lo: M @ x - lo, "jac": lambda x, M=Mx: M})
        constraints.append({"type": "ineq", "fun": lambda x, M=Mx, hi=hi: hi - M @ x, "jac": lambda x, M=Mx: -M})
    dq0 = project_feasible(problem, np.zeros((K, n)) if initial is None else initial)
    e0 = path_errors(problem, dq0)[1:].max(axis=1)
    x0 = np.concatenate((dq0.ravel(), [e0.max()] if nt == 1 else e0 * e0))
    out = minimize(
        cost,
        x0,
        jac=cost_grad,
        method="SLSQP",
        bounds=[(-s, s) for s in step] + [(0.0, None)] * nt,
        constraints=constraints,
        options={"maxiter": 150, "ftol": 1e-9},
    )
    dq = project_feasible(problem, split(out.x)[0])
    return _figure(_cost(path_errors(problem, dq), metric), metric)


# ----------------------------------------------------------------------------- the controllers


def compare_controllers(problem: OfflineProblem, names: Sequence[str]) -> list[dict[str, Any]]:
    """Run each named controller (`benchmarks.common`) on the problem's run and return its figures.

    Parameters
    ----------
    problem
        The offline problem; the controllers run `qpservo.simulate` on the same poses and target.
    names
        Controller names, each of the problem's limits family.

    Returns
    -------
    list of dict
        ``{"controller": name, **Trace.summary()}`` per controller.

    Raises
    ------
    RangeError
        For a controller of another limits family (its limits differ, so the bound does not apply).
    """
    rows = []
    for name in names:
        controller = get_controller(name)
        if controller.family != problem.limits:
            raise RangeError(
                f"controllers: {name!r} is of the {controller.family} family; this limit is for {problem.limits}"
            )
        trace = simulate(
            problem.robot,
            problem.camera,
            problem.poses,
            problem.points,
            solver=controller.solver(),
            dt=problem.dt,
            target=problem.target,
            marker_start=problem.marker_start,
            **controller.servo_options(CONTROLLER_DEPTH),
        )
        rows.append({"controller": name, **trace.summary()})
    return rows


# ----------------------------------------------------------------------------- reports

#: Below this the limit counts as 0 [px]: the plan tracks the points exactly, and ratios are infinite.
ZERO_PX = 1e-3


def _ratio(value: float, limit: float) -> float:
    """``value / limit``, ``inf`` for a zero limit."""
    return math.inf if limit < ZERO_PX else value / limit


def _fmt_ratio(r: float) -> str:
    return "∞" if math.isinf(r) else f"{r:.2f}"


def _violations(summary: dict[str, Any], family: str) -> int:
    """Steps that violate a limit of the family (`Trace.summary` counts accelerations in every run)."""
    keys = ["velocity_violations", "position_violations"] + (
        ["acceleration_violations"] if family == "acceleration" else []
    )
    return sum(int(summary[k]) for k in keys)


@dataclass(frozen=True)
class RunReport:
    """One run: its limits (one per metric) and the controllers' figures.

    Attributes
    ----------
    problem
        The offline problem.
    limits
        The `OfflineResult` of each metric solved, by metric.
    controllers
        `compare_controllers`'s rows.
    """

    problem: OfflineProblem
    limits: dict[str, OfflineResult]
    controllers: list[dict[str, Any]]

    def limit_px(self, metric: Metric) -> float:
        """The bound on ``metric`` [px]: the minimised figure of that metric's path, else the best figure found."""
        if metric in self.limits:
            return self.limits[metric].bound_px
        key = "max_error_after_start_px" if metric == "max" else "rms_error_after_start_px"
        return min(float(r.summary[key]) for r in self.limits.values())

    def table(self) -> str:
        """The comparison as markdown: the limit, then each controller with its ratios to the limit."""
        lm, lr = self.limit_px("max"), self.limit_px("rms")
        lines = [
            "| controller | max error [px] | RMS error [px] | lost steps | violations | max / limit | RMS / limit |",
            "|---|---:|---:|---:|---:|---:|---:|",
        ]
        for metric, res in self.limits.items():
            lines.append(
                f"| **offline limit ({metric})** | {res.max_error_px:.2f} | {res.rms_error_px:.2f} | "
                f"{res.summary['lost_steps']} | {res.violations} | {_fmt_ratio(_ratio(res.max_error_px, lm))} | "
                f"{_fmt_ratio(_ratio(res.rms_error_px, lr))} |"
            )
        for row in self.controllers:
            mx, rms = row["max_error_after_start_px"], row["rms_error_after_start_px"]
            bad = _violations(row, self.problem.limits)
            lines.append(
                f"| {row['controller']} | {mx:.2f} | {rms:.2f} | {row['lost_steps']} | {bad} | "
                f"{_fmt_ratio(_ratio(mx, lm))} | {_fmt_ratio(_ratio(rms, lr))} |"
            )
        return "\n".join(lines)

    def beaten(self) -> list[str]:
        """Controllers whose max or RMS error is below the limit (by more than 0.1 %): none, if the limit holds."""
        lm, lr = self.limit_px("max"), self.limit_px("rms")
        return [
            row["controller"]
            for row in self.controllers
            if row["max_error_after_start_px"] < lm * (1 - 1e-3) or row["rms_error_after_start_px"] < lr * (1 - 1e-3)
        ]

    def record(self) -> dict[str, Any]:
        """JSON-ready: the run, each limit's record, the controllers' summaries and ratios."""
        lm, lr = self.limit_px("max"), self.limit_px("rms")

        def finite(r: float) -> float | None:
            return None if math.isinf(r) else r

        return {
            "limit_max_px": lm,
            "limit_rms_px": lr,
            "limits": {m: r.record() for m, r in self.limits.items()},
            "controllers": [
                {
                    **row,
                    "max_ratio": finite(_ratio(row["max_error_after_start_px"], lm)),
                    "rms_ratio": finite(_ratio(row["rms_error_after_start_px"], lr)),
                }
                for row in self.controllers
            ],
        }

    def write(self, out: Path) -> list[Path]:
        """Write each limit's path (``<run>_<metric>.npz``) and the summary (``<run>.json``) under ``out``."""
        out.mkdir(parents=True, exist_ok=True)
        written = []
        for metric, res in self.limits.items():
            path = out / f"{self.problem.label()}_{metric}.npz"
            np.savez_compressed(
                path,
                dq=res.dq,  # (K, n) planned joint steps [rad]
                q=res.trace.q,  # (K, n) configuration after each step [rad]
                q0=self.problem.q0,  # (n,) [rad]
                errors=res.trace.errors,  # (K, N) per-point pixel error [px]
                step_error=res.trace.step_error,  # (K,) largest error over the points [px]
                target=self.problem.target,  # (N, 2) [px]
                dt=np.array(self.problem.dt),  # [s]
            )
            written.append(path)
        path = out / f"{self.problem.label()}.json"
        path.write_text(json.dumps({**self.record(), "environment": environment()}, indent=1) + "\n")
        return [*written, path]


def run_limit(
    problem: OfflineProblem,
    *,
    metrics: Sequence[Metric] = METRICS,
    controllers: Sequence[str] = (),
    solver: Backend = "osqp",
    verbose: bool = False,
) -> RunReport:
    """Solve the problem for each metric and run the controllers.

    The RMS path is solved first (from the robot standing still), and the largest error's path starts
    from it: the max metric's landscape is flat almost everywhere but at its worst step, so a good
    start matters more there.

    Parameters
    ----------
    problem
        The offline problem.
    metrics
        ``"max"``, ``"rms"`` or both.
    controllers
        Controller names to compare (`compare_controllers`).
    solver
        The QP backend.
    verbose
        SCP progress on stderr.

    Returns
    -------
    RunReport
    """
    limits: dict[str, OfflineResult] = {}
    start = None
    for metric in sorted(set(metrics), key=lambda m: m != "rms"):
        limits[metric] = solve_offline(problem, metric=metric, solver=solver, initial=start, verbose=verbose)
        start = limits[metric].dq
    return RunReport(problem, limits, compare_controllers(problem, controllers))


# ----------------------------------------------------------------------------- the sweep


def _geo(values: Sequence[float]) -> float:
    finite = [v for v in values if math.isfinite(v) and v > 0.0]
    return float(math.exp(np.mean(np.log(finite)))) if finite else math.nan


def _run_name(problem: OfflineProblem) -> str:
    return f"{problem.sequence}, {problem.n_points} pt, {problem.dt * 1e3:g} ms"


def sweep_markdown(reports: Sequence[RunReport], *, wall_time_s: float, meta: dict[str, Any]) -> str:
    """The sweep's tables: the limits, then each controller's max and RMS errors as ratios to them."""
    names = [row["controller"] for row in reports[0].controllers]
    lines = [
        "# The offline limit against the controllers",
        "",
        f"qpservo {meta['qpservo']}, commit {meta['commit']}; `python -m benchmarks.offline_limit --sweep`; "
        f"{len(reports)} runs in {wall_time_s:.0f} s. Each run: the whole marker path known in advance, every "
        "joint step planned at once under the workcell's limits (velocity, position, acceleration), the RMS "
        "then the largest pixel error after step 0 minimised by sequential convex programming (OSQP), and "
        "the path replayed through `qpservo.simulate` (its figures are `Trace.summary`'s, 0 violations).",
        "",
        "## The limits",
        "",
        "| run | steps | limit: max error [px] | limit: RMS error [px] | SCP iterations (RMS, max) "
        "| SCP wall time [s] |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for rep in reports:
        it = ", ".join(str(rep.limits[m].iterations) for m in ("rms", "max") if m in rep.limits)
        wall = sum(r.wall_time_s for r in rep.limits.values())
        lines.append(
            f"| {_run_name(rep.problem)} | {rep.problem.steps} | {rep.limit_px('max'):.2f} | "
            f"{rep.limit_px('rms'):.2f} | {it} | {wall:.1f} |"
        )
    for metric, key, title in (
        ("max", "max_error_after_start_px", "Largest error after step 0"),
        ("rms", "rms_error_after_start_px", "RMS error after step 0"),
    ):
        lines += [
            "",
            f"## {title}: each controller as a ratio to the limit",
            "",
            "Each cell: the controller's error divided by the run's limit, and the error itself [px]; "
            "∞ where the limit is 0 (the plan keeps the points exactly on target).",
            "",
            "| run | " + " | ".join(names) + " |",
            "|---|" + "---:|" * len(names),
        ]
        ratios: dict[str, list[float]] = {n: [] for n in names}
        for rep in reports:
            limit = rep.limit_px(metric)  # type: ignore[arg-type]
            cells = []
            for row in rep.controllers:
                r = _ratio(row[key], limit)
                ratios[row["controller"]].append(r)
                cells.append(f"{_fmt_ratio(r)} ({row[key]:.1f})")
            lines.append(f"| {_run_name(rep.problem)} | " + " | ".join(cells) + " |")
        counted = sum(math.isfinite(r) for r in ratios[names[0]])
        lines.append(
            f"| geometric mean ({counted} runs with a limit > 0) | "
            + " | ".join(f"{_geo(ratios[n]):.2f}" for n in names)
            + " |"
        )
    offline_lost = sum(int(r.summary["lost_steps"]) for rep in reports for r in rep.limits.values())
    offline_bad = sum(r.violations for rep in reports for r in rep.limits.values())
    lines += [
        "",
        "## Lost steps and violations",
        "",
        "Each cell: lost steps / steps with a limit violated. A controller's errors are over the steps "
        "it saw: lost steps are left out, which flatters a controller that loses the marker. The offline "
        f"paths: {offline_lost} lost steps and {offline_bad} violations over all runs and both metrics.",
        "",
        "| run | " + " | ".join(names) + " |",
        "|---|" + "---:|" * len(names),
    ]
    for rep in reports:
        cells = [f"{row['lost_steps']} / {_violations(row, rep.problem.limits)}" for row in rep.controllers]
        lines.append(f"| {_run_name(rep.problem)} | " + " | ".join(cells) + " |")
    beaten = [f"{_run_name(rep.problem)}: {', '.join(rep.beaten())}" for rep in reports if rep.beaten()]
    lines += [
        "",
        "No controller beats the limit." if not beaten else "**Beaten in**: " + "; ".join(beaten),
        "",
    ]
    return "\n".join(lines)


def sweep(
    *,
    runs: Sequence[tuple[str, int, float]] = SWEEP_RUNS,
    limits: Family = "acceleration",
    controllers: Sequence[str] | None = None,
    solver: Backend = "osqp",
    max_steps: int | None = None,
    out: Path | None = DEFAULT_OUT,
    verbose: bool = False,
) -> tuple[list[RunReport], float]:
    """Every run's limits (both metrics) and controllers; each run's files under ``out`` (None: none).

    Returns
    -------
    reports, wall_time_s
        One `RunReport` a run, and the sweep's wall time [s].
    """
    robot, camera = pa10_models()
    names = DEFAULT_CONTROLLERS[limits] if controllers is None else tuple(controllers)
    t0 = time.perf_counter()
    reports = []
    for sequence, points, dt in runs:
        problem = offline_problem(robot, camera, sequence, points, dt=dt, limits=limits, max_steps=max_steps)
        report = run_limit(problem, controllers=names, solver=solver, verbose=verbose)
        if out is not None:
            report.write(out)
        print(
            f"{_run_name(problem)}: limit {report.limit_px('max'):.2f} px max, {report.limit_px('rms'):.2f} px RMS "
            f"({sum(r.wall_time_s for r in report.limits.values()):.1f} s)",
            file=sys.stderr,
        )
        reports.append(report)
    return reports, time.perf_counter() - t0


# ----------------------------------------------------------------------------- the command


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        """One line on stderr, exit 2."""
        self.exit(2, f"{self.prog}: error: {message}\n")


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number of seconds > 0, got {text!r}") from None
    if not math.isfinite(value) or value <= 0.0:
        raise argparse.ArgumentTypeError(f"expected a control period > 0 s, got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    """The command's flags."""
    p = _Parser(
        prog="python -m benchmarks.offline_limit",
        description=__doc__.split("\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Controllers by default: "
        + "; ".join(f"{family}: {', '.join(names)}" for family, names in DEFAULT_CONTROLLERS.items()),
    )
    p.add_argument("--sequence", choices=SEQUENCE_NAMES, default="medium", help="marker sequence (default medium)")
    p.add_argument("--points", type=int, choices=(1, 3, 4), default=3, help="tracked points (default 3)")
    p.add_argument("--dt", type=_positive, default=0.01, help="control period [s] (default 0.01)")
    p.add_argument("--limits", choices=FAMILIES, default="acceleration", help="limits family (default acceleration)")
    p.add_argument(
        "--metric",
        choices=(*METRICS, "both"),
        default="both",
        help="minimise the largest error, the RMS error, or both, each on its own path (default both)",
    )
    p.add_argument("--solver", choices=BACKENDS, default="osqp", help="the SCP's sparse QP backend (default osqp)")
    p.add_argument("--controllers", default=None, help="comma list of controllers to compare (default: the family's)")
    p.add_argument("--max-steps", type=whole_number, default=None, help="keep only the sequence's first steps")
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"where to write the paths (default {DEFAULT_OUT})")
    p.add_argument(
        "--check", action="store_true", help="also solve the first steps (8, or --max-steps) with scipy.optimize"
    )
    p.add_argument("--sweep", action="store_true", help="issue 11's 12 runs (sequence, points, dt flags ignored)")
    p.add_argument(
        "--markdown", type=Path, default=DEFAULT_MARKDOWN, help=f"the sweep's table (default {DEFAULT_MARKDOWN})"
    )
    p.add_argument("--verbose", action="store_true", help="SCP progress on stderr")
    p.add_argument("--quiet", action="store_true", help="print the bound only")
    return p


def _controller_list(parser: argparse.ArgumentParser, text: str | None, family: str) -> tuple[str, ...]:
    if text is None:
        return DEFAULT_CONTROLLERS[family]
    names = tuple(n.strip() for n in text.split(",") if n.strip())
    for name in names:
        try:
            controller = get_controller(name)
        except ValueError as err:
            parser.error(f"argument --controllers: {err}")
        if controller.family != family:
            parser.error(f"argument --controllers: {name!r} is of the {controller.family} family, not {family}")
    return names


def main(argv: Sequence[str] | None = None) -> int:
    """Print the offline limit of one run (or write the sweep's tables) and compare the controllers."""
    parser = build_parser()
    args = parser.parse_args(argv)
    names = _controller_list(parser, args.controllers, args.limits)
    if args.sweep:
        reports, wall = sweep(
            limits=args.limits,
            controllers=names,
            solver=args.solver,
            max_steps=args.max_steps,
            out=args.out,
            verbose=args.verbose,
        )
        env = environment()
        text = sweep_markdown(reports, wall_time_s=wall, meta=env)
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(text)
        sys.stdout.write(text if not args.quiet else f"{len(reports)} runs in {wall:.0f} s: {args.markdown}\n")
        return 0
    robot, camera = pa10_models()
    problem = offline_problem(
        robot, camera, args.sequence, args.points, dt=args.dt, limits=args.limits, max_steps=args.max_steps
    )
    metrics: tuple[Metric, ...] = METRICS if args.metric == "both" else (args.metric,)
    report = run_limit(problem, metrics=metrics, controllers=names, solver=args.solver, verbose=args.verbose)
    written = report.write(args.out)
    for metric, res in report.limits.items():
        print(
            f"offline limit ({metric}), {_run_name(problem)}, {problem.limits} limits, {problem.steps} steps: "
            f"max error {res.max_error_px:.3f} px, RMS {res.rms_error_px:.3f} px after step 0 "
            f"({res.summary['lost_steps']} lost, {res.violations} violations; {res.iterations} SCP iterations, "
            f"{'converged' if res.converged else 'NOT converged'}, {res.wall_time_s:.1f} s)"
        )
    if not args.quiet:
        print()
        print(report.table())
        print()
        beaten = report.beaten()
        print("No controller beats the limit." if not beaten else f"BEATEN by {', '.join(beaten)}: investigate.")
        print("Wrote " + ", ".join(str(p) for p in written))
    if args.check:
        short = offline_problem(
            robot, camera, args.sequence, args.points, dt=args.dt, limits=args.limits, max_steps=args.max_steps or 8
        )
        for metric in metrics:
            scp = solve_offline(short, metric=metric, solver=args.solver).bound_px
            ref = scipy_check(short, metric=metric)
            print(f"check ({metric}, {short.steps} steps): SCP {scp:.4f} px, scipy SLSQP {ref:.4f} px")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
