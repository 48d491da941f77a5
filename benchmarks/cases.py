"""The field's standard IBVS cases on qpservo: ViSP's ``tutorial-ibvs-4pts`` and Corke's RVC3 §15.2.

    python -m benchmarks.cases                       # the tables (the full runs, about half a minute)
    python -m benchmarks.cases --quick               # shorter runs, the main cases only
    python -m benchmarks.cases --out docs/figures/cases   # + figures, results.md and results.csv

Both families servo a free-flying camera (`qpservo.models.free_camera`) toward four points of a
static object, through `qpservo.sim.simulate` (a single object pose repeated, ``target=`` the desired
features). Each case runs four controllers:

* ``pinv-none``: the classic law, the unsaturated least-norm step ``PseudoInverse("none")``;
* ``qp-daqp``: qpservo's QP, ``QP("daqp")``, on the same camera without bounds (the same step);
* ``pinv-scale+box`` and ``qp-daqp+box``: the same two on a camera whose twist components are
  bounded (`BOX` per family, `qpservo.limits.VelocityLimit`): the classic step scaled into the
  box, and the QP's best step inside it.

Conventions (checked in ``tests/test_cases.py``): qpservo's error is ``dU = gain · (target − s)``
and the step ``dq = Z⁺ dU`` with ``Z = L · J`` and ``J = I`` for the free camera, so ViSP's
``v = −λ L⁺ (s − s*)`` applied for ``Ts`` is ``gain = λ · Ts``; the camera moves by the SE(3)
exponential of the step in its own frame (ViSP's ``vpSimulatorCamera``). Uses only qpservo's public
API.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin
from numpy.typing import ArrayLike

from qpservo import Camera, Robot
from qpservo.limits import VelocityLimit
from qpservo.models import free_camera
from qpservo.sim import simulate
from qpservo.solvers import QP, PseudoInverse, StepSolver
from qpservo.trace import Trace

# ----------------------------------------------------------------------------- geometry


def trans(x: float, y: float, z: float) -> np.ndarray:
    """``(4, 4)`` pure translation [m]."""
    T = np.eye(4)
    T[:3, 3] = (x, y, z)
    return T


def rot_z(angle: float) -> np.ndarray:
    """``(4, 4)`` rotation about z [rad]."""
    T = np.eye(4)
    c, s = math.cos(angle), math.sin(angle)
    T[:2, :2] = ((c, -s), (s, c))
    return T


def pose_thetau(t: Sequence[float], thetau: ArrayLike) -> np.ndarray:
    """``(4, 4)`` pose from a translation [m] and a rotation vector θu [rad] (ViSP's ``vpHomogeneousMatrix``)."""
    T = np.eye(4)
    T[:3, :3] = pin.exp3(np.asarray(thetau, dtype=float))
    T[:3, 3] = t
    return T


def inverse(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid ``(4, 4)`` transform."""
    out = np.eye(4)
    R = T[:3, :3]
    out[:3, :3] = R.T
    out[:3, 3] = -R.T @ T[:3, 3]
    return out


def camera_points(world_from_camera: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``(N, 3)`` world points [m] in the optical frame of a camera at ``world_from_camera``."""
    R, t = world_from_camera[:3, :3], world_from_camera[:3, 3]
    return (points - t) @ R


def pose_error(T: np.ndarray, T_goal: np.ndarray) -> tuple[float, float]:
    """Translation [m] and rotation angle [deg] of ``T_goal⁻¹ T``."""
    D = inverse(T_goal) @ T
    return float(np.linalg.norm(D[:3, 3])), float(np.degrees(np.linalg.norm(pin.log3(D[:3, :3]))))


# ----------------------------------------------------------------------------- the cases


@dataclass(frozen=True)
class Case:
    """One standard case, as its authors state it.

    Attributes
    ----------
    name
        Short identifier (``visp-general-current``), also the figure's name.
    family
        ``"visp"`` or ``"rvc"``.
    title
        One line for tables and figures.
    start, goal
        ``(4, 4)`` world-from-camera start and desired poses [m] (the object frame is the world).
    points
        ``(N, 3)`` object points [m].
    camera
        The camera: normalised (ViSP) or 800 px (RVC).
    target
        ``(N, 2)`` desired features [camera units].
    gain
        λ per period (``dU = gain (target − s)``).
    dt
        Control period [s] (matters only for the twist bounds).
    depth
        Depth in the interaction matrix: ``"true"`` or a fixed value [m].
    interaction, target_depth
        The interaction-matrix choice and the desired depths [m].
    tolerance
        Converged when ``‖e‖`` (the stacked 2N-vector, camera units) falls below this.
    steps
        Step budget of the full run; ``published_steps``: the authors' own run length (ViSP: 150).
    published
        What the authors publish (or the literature reports) for this case, as far as known here.
    """

    name: str
    family: str
    title: str
    start: np.ndarray
    goal: np.ndarray
    points: np.ndarray
    camera: Camera
    target: np.ndarray
    gain: float
    dt: float
    depth: float | str
    interaction: str
    target_depth: float | None
    tolerance: float
    steps: int
    published_steps: int | None = None
    published: str = ""


#: ViSP tutorial-ibvs-4pts: λ = 0.5 s⁻¹, Ts = 0.04 s, 150 iterations.
VISP_LAMBDA = 0.5
VISP_TS = 0.04
VISP_ITERATIONS = 150
VISP_POINTS = np.array([[-0.1, -0.1, 0.0], [0.1, -0.1, 0.0], [0.1, 0.1, 0.0], [-0.1, 0.1, 0.0]])
#: cdMo: the camera 0.75 m in front of the object, no rotation.
VISP_CDMO = pose_thetau((0.0, 0.0, 0.75), (0.0, 0.0, 0.0))
#: cMo at the start: translation (0.15, −0.1, 1), θu = (10°, −10°, 50°).
VISP_CMO = pose_thetau((0.15, -0.1, 1.0), np.radians((10.0, -10.0, 50.0)))
#: Convergence threshold of the full ViSP runs (normalised units; ≈ 0.08 px at f = 800 px).
VISP_TOLERANCE = 1e-4

#: RVC3 §15.2: the default camera (f = 800 px, principal point (500, 500), 1000 × 1000).
RVC_CAMERA = Camera(fx=800.0, fy=800.0, cx=500.0, cy=500.0, width=1000, height=1000)
RVC_POINTS = np.array([[-0.25, -0.25, 3.0], [-0.25, 0.25, 3.0], [0.25, 0.25, 3.0], [0.25, -0.25, 3.0]])
RVC_TARGET = 500.0 + 200.0 * np.array([[-1.0, -1.0], [-1.0, 1.0], [1.0, 1.0], [1.0, -1.0]])
#: The pose where the points project onto RVC_TARGET: 1 m in front of the square, axes as the world's.
RVC_GOAL = trans(0.0, 0.0, 2.0)
RVC_LAMBDA = 0.08
RVC_TOLERANCE = 0.5
#: RVC's examples count steps, not seconds: ΔT = 1 s makes the twist bounds read per step.
RVC_DT = 1.0

#: Twist bounds of the ``+box`` variants: (vx, vy, vz) [m/s], (ωx, ωy, ωz) [rad/s].
BOX = {
    "visp": (0.05, 0.05, 0.05, 0.25, 0.25, 0.25),
    "rvc": (0.25, 0.25, 0.25, 0.1, 0.1, 0.1),
}


def normalized_features(world_from_camera: np.ndarray, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(N, 2)`` normalised image coordinates ``(X/Z, Y/Z)`` and ``(N,)`` depths [m] of world points."""
    pc = camera_points(world_from_camera, points)
    return pc[:, :2] / pc[:, 2:3], pc[:, 2]


_VISP_PUBLISHED = {
    "general-current": (
        "ViSP's tutorial: the error decreases exponentially (λ = 0.5 s⁻¹: about e⁻³ ≈ 5 % of it is left after "
        "the 150 iterations of 0.04 s) and the camera ends near cdMo; with CURRENT the points' image paths are "
        "close to straight lines and the camera path is not (Chaumette & Hutchinson 2006)."
    ),
    "general-desired": (
        "Chaumette & Hutchinson 2006: a constant L, of s* at Z*: it also converges from such a start, but the "
        "image paths are no longer straight lines."
    ),
    "general-mean": (
        "Chaumette & Hutchinson 2006, after Malis: L = ½(L(s) + L(s*)): converges, its image paths and camera "
        "path between the other two."
    ),
    "rot90-current": (
        "Chaumette 1998: for a rotation about the optical axis the points move along straight lines, so the "
        "camera backs away along its axis while it turns (camera retreat), then comes back; it converges."
    ),
    "rot90-desired": (
        "Chaumette & Hutchinson 2006: with L(s*) the camera moves toward the object while it turns, then back; "
        "it converges."
    ),
    "rot90-mean": "Chaumette & Hutchinson 2006: with the mean, a pure rotation about the optical axis, no translation.",
    "rot180-current": (
        "Chaumette 1998: at 180° the straight image paths meet at the image centre; the law commands a pure "
        "retreat along the optical axis and never turns: the camera moves away to infinity, a singularity."
    ),
    "rot180-desired": (
        "(no published figure known here) By the same symmetry L(s*) commands a pure forward motion, toward "
        "the object plane."
    ),
    "rot180-mean": (
        "(no published figure known here) By symmetry ½(L(s) + L(s*)) is singular at the start: its v_z and "
        "ω_z columns vanish and the error is orthogonal to the other four."
    ),
}

_RVC_PUBLISHED = {
    "exact": (
        "RVC3 §15.2: the points move in nearly straight lines to their desired pixels and the camera "
        "converges to the pose 1 m in front of the square (the run stops at ‖e‖ < 0.5 px)."
    ),
    "z1": (
        "RVC3: a constant depth estimate suffices; too small an estimate (1 m, the true depth falls from "
        "6 m to 1 m) makes the translation slower, and the law still converges."
    ),
    "z10": (
        "RVC3: too large an estimate (10 m) makes the translation faster and more aggressive; the law still "
        "converges at λ = 0.08."
    ),
    "estimated": (
        "RVC3: the depth estimated each step from the points' measured motion and the camera's own "
        "(qpservo: `DepthEstimator`, a Kalman filter on inverse depth, started at 0.5 m against a true ~6 m); "
        "the law converges as with exact depth."
    ),
    "rz2": (
        "RVC3: a large rotation about the optical axis: the camera retreats along its axis before it comes "
        "back and converges."
    ),
    "rzpi": (
        "RVC3: a rotation of π about the optical axis: the law commands a pure retreat, the camera moves away "
        "and never turns; point-feature IBVS fails (RVC turns to other image features for this)."
    ),
}


def visp_cases(*, steps: int) -> list[Case]:
    """ViSP ``tutorial-ibvs-4pts``: the stated start, and pure rotations of 90° and 180° about the optical
    axis at the desired distance, each with CURRENT, DESIRED and MEAN.

    Parameters
    ----------
    steps
        Step budget of each run (the tutorial's 150 iterations are reported on the way).

    Returns
    -------
    list of Case
    """
    goal = inverse(VISP_CDMO)
    target, target_z = normalized_features(goal, VISP_POINTS)
    starts = {
        "general": ("start cMo (0.15, −0.1, 1) m, θu (10°, −10°, 50°)", inverse(VISP_CMO)),
        "rot90": ("start (0, 0, 0.75) m turned 90° about z", inverse(VISP_CDMO @ rot_z(math.pi / 2))),
        "rot180": ("start (0, 0, 0.75) m turned 180° about z", inverse(VISP_CDMO @ rot_z(math.pi))),
    }
    out = []
    for key, (text, start) in starts.items():
        for interaction in ("current", "desired", "mean"):
            out.append(
                Case(
                    name=f"visp-{key}-{interaction}",
                    family="visp",
                    title=f"ViSP tutorial-ibvs-4pts, {text}, {interaction.upper()}",
                    start=start,
                    goal=goal,
                    points=VISP_POINTS,
                    camera=Camera.normalized(),
                    target=target,
                    gain=VISP_LAMBDA * VISP_TS,
                    dt=VISP_TS,
                    depth="true",
                    interaction=interaction,
                    target_depth=float(target_z[0]),
                    tolerance=VISP_TOLERANCE,
                    steps=steps,
                    published_steps=VISP_ITERATIONS,
                    published=_VISP_PUBLISHED[f"{key}-{interaction}"],
                )
            )
    return out


def rvc_cases(*, steps: int) -> list[Case]:
    """Corke, RVC3 §15.2: the stated start with exact depth, fixed depth 1 m and 10 m, estimated depth
    (`qpservo.estimation.DepthEstimator`, from 0.5 m), and the starts
    Trans(0, 0, −1)·Rz(2) and Trans(0, 0, −1)·Rz(π) (exact depth).

    Parameters
    ----------
    steps
        Step budget of each run (RVC stops when ‖e‖ < 0.5 px).

    Returns
    -------
    list of Case
    """
    general = trans(1.0, 1.0, -3.0) @ rot_z(0.6)
    specs: list[tuple[str, str, np.ndarray, float | str]] = [
        ("exact", "Trans(1, 1, −3)·Rz(0.6), exact depth", general, "true"),
        ("z1", "Trans(1, 1, −3)·Rz(0.6), fixed depth 1 m", general, 1.0),
        ("z10", "Trans(1, 1, −3)·Rz(0.6), fixed depth 10 m", general, 10.0),
        ("estimated", "Trans(1, 1, −3)·Rz(0.6), estimated depth (from 0.5 m)", general, "estimated"),
        ("rz2", "Trans(0, 0, −1)·Rz(2), exact depth", trans(0.0, 0.0, -1.0) @ rot_z(2.0), "true"),
        ("rzpi", "Trans(0, 0, −1)·Rz(π), exact depth", trans(0.0, 0.0, -1.0) @ rot_z(math.pi), "true"),
    ]
    return [
        Case(
            name=f"rvc-{key}",
            family="rvc",
            title=f"RVC3 §15.2, {text}",
            start=start,
            goal=RVC_GOAL,
            points=RVC_POINTS,
            camera=RVC_CAMERA,
            target=RVC_TARGET,
            gain=RVC_LAMBDA,
            dt=RVC_DT,
            depth=depth,
            interaction="current",
            target_depth=None,
            tolerance=RVC_TOLERANCE,
            steps=steps,
            published=_RVC_PUBLISHED[key],
        )
        for key, text, start, depth in specs
    ]


# ----------------------------------------------------------------------------- controllers and runs


@dataclass(frozen=True)
class Controller:
    """A solver and whether the camera's twist is bounded (`BOX`)."""

    name: str
    solver: Callable[[], StepSolver]
    bounded: bool


CONTROLLERS = (
    Controller("pinv-none", lambda: PseudoInverse("none"), False),
    Controller("qp-daqp", lambda: QP("daqp"), False),
    Controller("pinv-scale+box", lambda: PseudoInverse("scale"), True),
    Controller("qp-daqp+box", lambda: QP("daqp"), True),
)

#: A run "retreats" (diverges) when the camera gets this many times farther from the object than it started.
RETREAT_FACTOR = 10.0


@dataclass
class Result:
    """One case run by one controller.

    Attributes
    ----------
    poses
        ``(K + 1, 4, 4)`` world-from-camera poses: the start, then after each step.
    features
        ``(K + 1, N, 2)`` the features at those poses (NaN where a point is behind the camera).
    errors
        ``(K + 1,)`` ``‖s − s*‖`` of the stacked features (NaN where lost).
    converged
        The first step index k with ``errors[k] < tolerance`` (the number of steps taken), or None.
    verdict
        ``"converges"``, ``"diverges (retreat)"``, ``"diverges (points lost)"``, ``"singular"`` or
        ``"not converged"``.
    """

    case: Case
    controller: str
    trace: Trace
    poses: np.ndarray
    features: np.ndarray
    errors: np.ndarray
    converged: int | None
    verdict: str
    distance: np.ndarray
    seconds: float
    notes: list[str] = field(default_factory=list)

    def at(self, k: int) -> tuple[float, float, float]:
        """``(‖e‖, translation error [m], rotation error [deg])`` after ``k`` steps."""
        k = min(k, self.errors.shape[0] - 1)
        t_err, r_err = pose_error(self.poses[k], self.case.goal)
        return float(self.errors[k]), t_err, r_err


def camera_for(case: Case, controller: Controller) -> Robot:
    """The free camera of a run: at the case's start, with the family's twist bounds if bounded."""
    return free_camera(case.start, velocity_limits=BOX[case.family] if controller.bounded else None)


def features_along(case: Case, poses: np.ndarray) -> np.ndarray:
    """``(K, N, 2)`` features of the case's points at each pose (NaN behind the camera)."""
    out = np.full((poses.shape[0], case.points.shape[0], 2), np.nan)
    cam = case.camera
    for k, T in enumerate(poses):
        pc = camera_points(T, case.points)
        if not np.isfinite(pc).all():
            continue
        front = pc[:, 2] > 1e-9
        x = pc[front, :2] / pc[front, 2:3]
        out[k, front] = np.c_[cam.fx * x[:, 0] + cam.cx, cam.fy * x[:, 1] + cam.cy]
    return out


def run_case(case: Case, controller: Controller, *, steps: int | None = None) -> Result:
    """Run one case with one controller through `simulate`.

    Parameters
    ----------
    case, controller
        What to run.
    steps
        Step budget; default the case's.

    Returns
    -------
    Result
    """
    robot = camera_for(case, controller)
    K = case.steps if steps is None else steps
    t0 = time.perf_counter()
    trace = simulate(
        robot,
        case.camera,
        np.eye(4),  # the object frame is the world: a static scene
        case.points,
        solver=controller.solver(),
        dt=case.dt,
        gain=case.gain,
        depth=case.depth,  # type: ignore[arg-type]
        target=case.target,
        interaction=case.interaction,  # type: ignore[arg-type]
        target_depth=case.target_depth,
        limits=(VelocityLimit(),),
        max_steps=K,
    )
    seconds = time.perf_counter() - t0
    poses = np.empty((K + 1, 4, 4))
    poses[0] = robot.camera_pose(trace.q0)
    for k in range(K):
        poses[k + 1] = robot.camera_pose(trace.q[k])
    features = features_along(case, poses)
    diff = features - case.target
    errors = np.sqrt(np.sum(diff * diff, axis=(1, 2)))
    centre = case.points.mean(axis=0)
    distance = np.linalg.norm(poses[:, :3, 3] - centre, axis=1)
    below = np.flatnonzero(errors < case.tolerance)
    converged = int(below[0]) if below.size else None
    notes: list[str] = []
    lost = np.isnan(errors) | np.r_[trace.lost, False]
    if lost.any():
        notes.append(f"points lost from step {int(np.flatnonzero(lost)[0])}")
    if converged is not None:
        verdict = "converges"
    else:
        reasons = []
        if np.abs(trace.dq[0]).max() < 1e-9:
            reasons.append("singular start")
        if distance.max() > RETREAT_FACTOR * distance[0]:
            reasons.append("retreat")
        if lost.any():
            reasons.append("points lost")
        verdict = f"diverges ({', then '.join(reasons)})" if reasons else "not converged"
    return Result(case, controller.name, trace, poses, features, errors, converged, verdict, distance, seconds, notes)


def run_all(cases: Sequence[Case], controllers: Sequence[Controller] = CONTROLLERS) -> list[Result]:
    """Every case with every controller."""
    return [run_case(case, c) for case in cases for c in controllers]


# ----------------------------------------------------------------------------- tables


def _steps_text(r: Result) -> str:
    if r.converged is not None:
        return str(r.converged)
    return f"{r.verdict} (> {r.errors.shape[0] - 1})" if r.verdict == "not converged" else r.verdict


def _num(x: float, digits: int = 3) -> str:
    if not math.isfinite(x):
        return "lost" if math.isnan(x) else "inf"
    if x == 0.0:
        return "0"
    if abs(x) >= 1e5 or abs(x) < 1e-3:
        return f"{x:.2e}"
    return f"{x:.{digits}g}"


def _distance_text(r: Result) -> str:
    return f"{_num(float(r.distance.min()))}–{_num(float(r.distance.max()))}"


def visp_table(results: Sequence[Result]) -> str:
    """The ViSP cases as two Markdown tables of at most 7 columns: after ViSP's 150 iterations, and at the end."""
    at_150 = (
        "After ViSP's 150 iterations:\n\n"
        "| case | controller | ‖e‖ at 150 | pose error at 150 [mm, °] | steps to ‖e‖ < 1e-4 |\n"
        "|---|---|---|---|---|\n"
    )
    at_end = (
        "At the end of the run:\n\n"
        "| case | controller | final ‖e‖ | final pose error [mm, °] | distance to object [m] |\n"
        "|---|---|---|---|---|\n"
    )
    rows_150, rows_end = [], []
    for r in results:
        if r.case.family != "visp":
            continue
        e150, t150, r150 = r.at(r.case.published_steps or 0)
        ef, tf, rf = r.at(r.errors.shape[0] - 1)
        key = f"| {r.case.name.removeprefix('visp-')} | {r.controller} |"
        rows_150.append(f"{key} {_num(e150)} | {_num(1e3 * t150)}, {_num(r150)} | {_steps_text(r)} |")
        rows_end.append(f"{key} {_num(ef)} | {_num(1e3 * tf)}, {_num(rf)} | {_distance_text(r)} |")
    return at_150 + "\n".join(rows_150) + "\n\n" + at_end + "\n".join(rows_end) + "\n"


def rvc_table(results: Sequence[Result]) -> str:
    """The RVC cases as a Markdown table."""
    head = (
        "| case | controller | steps to ‖e‖ < 0.5 px | final ‖e‖ [px] | final pose error [mm, °] "
        "| distance to object [m] |\n|---|---|---|---|---|---|\n"
    )
    rows = []
    for r in results:
        if r.case.family != "rvc":
            continue
        k = r.converged if r.converged is not None else r.errors.shape[0] - 1
        ef, tf, rf = r.at(k)
        rows.append(
            f"| {r.case.name.removeprefix('rvc-')} | {r.controller} | {_steps_text(r)} | {_num(ef)} "
            f"| {_num(1e3 * tf)}, {_num(rf)} | {_distance_text(r)} |"
        )
    return head + "\n".join(rows) + "\n"


CSV_KEYS = (
    "case",
    "controller",
    "verdict",
    "converged_step",
    "steps",
    "error_start",
    "error_final",
    "translation_error_final_m",
    "rotation_error_final_deg",
    "distance_min_m",
    "distance_max_m",
    "seconds",
)


def records(results: Sequence[Result]) -> list[dict[str, Any]]:
    """One flat record per run, for CSV."""
    out = []
    for r in results:
        ef, tf, rf = r.at(r.errors.shape[0] - 1)
        out.append(
            {
                "case": r.case.name,
                "controller": r.controller,
                "verdict": r.verdict,
                "converged_step": "" if r.converged is None else r.converged,
                "steps": r.errors.shape[0] - 1,
                "error_start": float(r.errors[0]),
                "error_final": ef,
                "translation_error_final_m": tf,
                "rotation_error_final_deg": rf,
                "distance_min_m": float(r.distance.min()),
                "distance_max_m": float(r.distance.max()),
                "seconds": round(r.seconds, 4),
            }
        )
    return out


# ----------------------------------------------------------------------------- figures

_STYLE: dict[str, dict[str, Any]] = {
    "pinv-none": {"color": "tab:blue", "linestyle": "-", "linewidth": 1.6},
    "qp-daqp": {"color": "tab:orange", "linestyle": "--", "linewidth": 1.2},
    "pinv-scale+box": {"color": "tab:green", "linestyle": "-", "linewidth": 1.2},
    "qp-daqp+box": {"color": "tab:red", "linestyle": "-.", "linewidth": 1.2},
}
#: How far from the object a camera path is drawn, in multiples of the start and goal distances.
_PLOT_RADIUS = 2.5


def plot_case(results: Sequence[Result], path: Path) -> None:
    """One case's figure: the features' image paths, ‖e‖ per step, and the camera path in 3D.

    Parameters
    ----------
    results
        The case's runs (one per controller), all of the same case.
    path
        The PNG to write.
    """
    import matplotlib

    matplotlib.use("Agg", force=True)
    from matplotlib.figure import Figure

    case = results[0].case
    fig = Figure(figsize=(13.5, 4.2), layout="constrained")
    ax_img = fig.add_subplot(1, 3, 1)
    ax_err = fig.add_subplot(1, 3, 2)
    ax_3d = fig.add_subplot(1, 3, 3, projection="3d")
    start_features = features_along(case, case.start[None])[0]
    # Image plane: start, goal, and the paths (clipped to a window around them).
    ref = np.vstack([start_features, case.target])
    mid = 0.5 * (ref.min(axis=0) + ref.max(axis=0))
    half = 0.5 * 1.5 * (ref.max(axis=0) - ref.min(axis=0)).max()
    lo, hi = mid - half, mid + half
    for r in results:
        style = _STYLE[r.controller]
        for i in range(case.points.shape[0]):
            ax_img.plot(r.features[:, i, 0], r.features[:, i, 1], label=r.controller if i == 0 else None, **style)
    ax_img.plot(start_features[:, 0], start_features[:, 1], "ko", markersize=5, label="start")
    ax_img.plot(case.target[:, 0], case.target[:, 1], "kx", markersize=8, mew=2, label="goal")
    ax_img.set_xlim(lo[0], hi[0])
    ax_img.set_ylim(hi[1], lo[1])  # image v (or y) down
    if case.camera.width is not None and case.camera.height is not None:
        w, h = case.camera.width, case.camera.height
        ax_img.plot([0, w, w, 0, 0], [0, 0, h, h, 0], color="0.6", linewidth=0.8)
        ax_img.set_xlabel("u [px]")
        ax_img.set_ylabel("v [px]")
    else:
        ax_img.set_xlabel("x = X/Z")
        ax_img.set_ylabel("y = Y/Z")
    ax_img.set_aspect("equal", adjustable="box")
    ax_img.set_title("features in the image", fontsize=10)
    ax_img.legend(fontsize=7, loc="best")
    # The error per step.
    for r in results:
        e = np.where(r.errors > 0, r.errors, np.nan)
        ax_err.semilogy(np.arange(e.shape[0]), e, label=r.controller, **_STYLE[r.controller])
    ax_err.axhline(case.tolerance, color="0.5", linewidth=0.8, linestyle=":")
    low = min(float(np.nanmin(np.where(r.errors > 0, r.errors, np.inf))) for r in results)
    if low < 1e-3 * case.tolerance:
        ax_err.set_ylim(bottom=1e-3 * case.tolerance)
    if case.published_steps:
        ax_err.axvline(case.published_steps, color="0.5", linewidth=0.8, linestyle=":")
    ax_err.set_xlabel("step k")
    ax_err.set_ylabel("‖s − s*‖ [px]" if case.camera.has_border else "‖s − s*‖ (normalised)")
    ax_err.set_title("error (dotted: tolerance" + (", ViSP's 150 steps)" if case.published_steps else ")"), fontsize=10)
    ax_err.grid(True, which="major", alpha=0.3)
    # The camera path: object, start, goal; each path drawn while it stays near the object.
    centre = case.points.mean(axis=0)
    radius = _PLOT_RADIUS * max(
        float(np.linalg.norm(case.start[:3, 3] - centre)), float(np.linalg.norm(case.goal[:3, 3] - centre))
    )
    closed = np.vstack([case.points, case.points[:1]])
    ax_3d.plot(closed[:, 0], closed[:, 1], closed[:, 2], "k-", linewidth=1.5)
    for r in results:
        p = r.poses[:, :3, 3].copy()
        far = np.linalg.norm(p - centre, axis=1) > radius
        p[far] = np.nan
        ax_3d.plot(p[:, 0], p[:, 1], p[:, 2], **_STYLE[r.controller])
    for T, mark in ((case.start, "o"), (case.goal, "x")):
        ax_3d.plot([T[0, 3]], [T[1, 3]], [T[2, 3]], "k" + mark, markersize=6)
        axis = T[:3, 2] * 0.15 * radius / _PLOT_RADIUS
        tip = T[:3, 3] + axis
        ax_3d.plot([T[0, 3], tip[0]], [T[1, 3], tip[1]], [T[2, 3], tip[2]], color="0.4", linewidth=1)
    drawn = np.vstack(
        [case.points, case.start[None, :3, 3], case.goal[None, :3, 3]]
        + [r.poses[np.linalg.norm(r.poses[:, :3, 3] - centre, axis=1) <= radius, :3, 3] for r in results]
    )
    box_mid = 0.5 * (drawn.min(axis=0) + drawn.max(axis=0))
    box_half = 0.55 * (drawn.max(axis=0) - drawn.min(axis=0)).max()
    ax_3d.set_xlim(box_mid[0] - box_half, box_mid[0] + box_half)
    ax_3d.set_ylim(box_mid[1] - box_half, box_mid[1] + box_half)
    ax_3d.set_zlim(box_mid[2] - box_half, box_mid[2] + box_half)
    ax_3d.set_box_aspect((1.0, 1.0, 1.0))
    ax_3d.set_xlabel("x [m]", fontsize=8)
    ax_3d.set_ylabel("y [m]", fontsize=8)
    ax_3d.set_zlabel("z [m]", fontsize=8)
    ax_3d.tick_params(labelsize=7)
    ax_3d.set_title(f"camera path (drawn within {radius:.1f} m of the object)", fontsize=10)
    fig.suptitle(case.title, fontsize=11)
    fig.savefig(path, dpi=72)


# ----------------------------------------------------------------------------- command line


def build_parser() -> argparse.ArgumentParser:
    """The command line."""
    p = argparse.ArgumentParser(prog="python -m benchmarks.cases", description=__doc__.split("\n")[0])
    p.add_argument("--out", type=Path, default=None, help="write results.md, results.csv and one PNG per case here")
    p.add_argument(
        "--quick",
        action="store_true",
        help=f"shorter runs (ViSP 500 steps, RVC 300) of {len(QUICK_CASES)} cases (seconds)",
    )
    return p


#: Step budgets: (ViSP, RVC) for the full and the quick runs.
FULL_STEPS = (1500, 1000)
QUICK_STEPS = (500, 300)
QUICK_CASES = ("visp-general-current", "visp-rot90-current", "visp-rot180-current", "rvc-exact", "rvc-rzpi")


def select_cases(*, quick: bool) -> list[Case]:
    """The cases of a full or a quick run."""
    visp_steps, rvc_steps = QUICK_STEPS if quick else FULL_STEPS
    cases = visp_cases(steps=visp_steps) + rvc_cases(steps=rvc_steps)
    return [c for c in cases if c.name in QUICK_CASES] if quick else cases


def _behaviour(r: Result) -> str:
    """A run in a few words: its verdict, when it converged, how far the camera went."""
    d0 = float(r.distance[0])
    far, near = float(r.distance.max()), float(r.distance.min())
    moves = []
    if far > d0 + 0.01:
        moves.append(f"backs away to {_num(far)} m")
    if near < d0 - 0.01:
        moves.append(f"approaches to {_num(near)} m")
    how = ", ".join(moves) if moves else "keeps its distance"
    when = f" in {r.converged} steps" if r.converged is not None else ""
    return f"{r.verdict}{when}; from {_num(d0)} m it {how}"


def reference_table(results: Sequence[Result]) -> str:
    """Each case's reference behaviour beside what the classic law and the bounded QP do here."""
    head = (
        "| case | reference behaviour | classic law here (pinv-none) | QP in the twist box (qp-daqp+box) |\n"
        "|---|---|---|---|\n"
    )
    rows = []
    seen: list[Case] = []
    for r in results:
        if r.case in seen:
            continue
        seen.append(r.case)
        runs = {x.controller: x for x in results if x.case is r.case}
        classic, boxed = runs.get("pinv-none"), runs.get("qp-daqp+box")
        rows.append(
            f"| {r.case.name} | {r.case.published} | {_behaviour(classic) if classic else ''} "
            f"| {_behaviour(boxed) if boxed else ''} |"
        )
    return head + "\n".join(rows) + "\n"


def markdown(results: Sequence[Result]) -> str:
    """The tables, with their headings."""
    parts = []
    if any(r.case.family == "visp" for r in results):
        parts.append("### ViSP tutorial-ibvs-4pts\n\n" + visp_table(results))
    if any(r.case.family == "rvc" for r in results):
        parts.append("### RVC3 §15.2\n\n" + rvc_table(results))
    parts.append("### Against the reference behaviour\n\n" + reference_table(results))
    return "\n".join(parts)


def visp_errors(results: Sequence[Result]) -> tuple[list[str], list[list[float]]]:
    """‖e‖ at each of ViSP's iterations (k = 0 … 150) for every ViSP run: a header and rows."""
    runs = [r for r in results if r.case.family == "visp"]
    header = ["k"] + [f"{r.case.name}/{r.controller}" for r in runs]
    rows = [[float(k)] + [float(r.errors[k]) for r in runs] for k in range(VISP_ITERATIONS + 1)]
    return header, rows


def main(argv: list[str] | None = None) -> int:
    """Run the cases, print the tables, and write the outputs if ``--out`` is given."""
    args = build_parser().parse_args(argv)
    cases = select_cases(quick=args.quick)
    t0 = time.perf_counter()
    results = run_all(cases)
    text = markdown(results)
    print(text)
    print(f"{len(results)} runs in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    if args.out is not None:
        out: Path = args.out
        out.mkdir(parents=True, exist_ok=True)
        (out / "results.md").write_text(text, encoding="utf-8")
        with (out / "results.csv").open("w", newline="", encoding="utf-8") as fh:
            writer = csv.DictWriter(fh, fieldnames=CSV_KEYS)
            writer.writeheader()
            writer.writerows(records(results))
        header, rows = visp_errors(results)
        if len(header) > 1:
            with (out / "visp_errors.csv").open("w", newline="", encoding="utf-8") as fh:
                writer_e = csv.writer(fh)
                writer_e.writerow(header)
                writer_e.writerows([[int(row[0])] + [f"{v:.6g}" for v in row[1:]] for row in rows])
        for case in cases:
            plot_case([r for r in results if r.case is case], out / f"{case.name}.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
