"""The closed loop under faults: the loop-fault grid, long runs with memory tracking, and timing at 5 ms.

- `FaultyMeasurement` wraps the exact projection (`qpservo.ProjectedPoints`) and damages what it
  returns: pixel noise, dropped frames, outliers, frames or points of NaN or inf, and a detection
  time drawn from a measured distribution (τ jitter, with ``tau="measured"``). The true pixels go in
  ``Measurement.truth``, so the trace's errors are the real tracking errors.
- `run_grid`: every controller of `GRID_CONTROLLERS` under every fault of `GRID_FAULTS`, on the
  course's sequences (and one where the marker leaves the view and comes back): max and RMS error,
  lost steps, recovery after a loss, crashes, limit violations.
- `run_vision_blind`: the rendered camera and detector in the loop while the marker leaves the view,
  with ``policy="predict"`` and ``depth="true"`` (how far it moves blind, whether it crashes).
- `run_long`: a servo loop of ``steps`` periods (noise, dropped frames, a marker that keeps moving),
  with tracemalloc: memory at regular intervals.
- `run_timing`: `qpservo.simulate` at ΔT = 5 ms with ``tau="measured"`` (the deadline is what is left
  of each period): deadline misses, overruns and solve times per controller.
"""

from __future__ import annotations

import contextlib
import math
import os
import time
import tracemalloc
from collections import Counter
from collections.abc import Callable
from typing import Any

import numpy as np

from benchmarks.common import VELOCITY_LIMITS, Controller, all_controller_names, get_controller, pa10_models
from qpservo import MARKER_START, ImageServo, ProjectedPoints, Trace, load_sequence, marker_points, simulate
from qpservo.measurement import Measurement
from qpservo.solvers import QP, StepStatus

__all__ = [
    "GRID_CONTROLLERS",
    "GRID_FAULTS",
    "FaultyMeasurement",
    "detection_times",
    "leaving_sequence",
    "recovery_times",
    "run_grid",
    "run_long",
    "run_timing",
    "run_vision_blind",
]

#: The controllers of the loop-fault grid (names of `benchmarks.common`: solver and limits).
GRID_CONTROLLERS = (
    "pinv-scale",
    "qp-daqp",
    "qp-proxqp",
    "qp-osqp",
    "pinv-scale-acc",
    "qp-daqp-acc",
    "qp-daqp-acc-fov",
    "mpc-daqp-acc",
)

#: The faults of the grid: name → keyword arguments of `FaultyMeasurement` (``"sequence"``: leaving).
GRID_FAULTS: dict[str, dict[str, Any]] = {
    "clean": {},
    "noise 0.5 px": {"noise": 0.5},
    "noise 2 px": {"noise": 2.0},
    "noise 5 px": {"noise": 5.0},
    "drop 10 %": {"drop": 0.10},
    "drop 30 %": {"drop": 0.30},
    "outliers 5 %": {"outliers": 0.05},
    "NaN frames 5 %": {"nan_frames": 0.05},
    "NaN points 5 %": {"nan_points": 0.05},
    "inf points 5 %": {"inf_points": 0.05},
    "leaves the view": {"leave": True},
    "τ jitter (measured)": {"jitter": True},
    "all at once": {"noise": 2.0, "drop": 0.10, "outliers": 0.05, "nan_points": 0.02, "jitter": True},
}


def controller(name: str) -> Controller:
    """A controller of `benchmarks.common` by name, or ``qp-BACKEND`` for any backend (velocity limits)."""
    if name in all_controller_names():
        return get_controller(name)
    if name.startswith("qp-"):
        backend = name[3:]
        return Controller(name, lambda: QP(backend), VELOCITY_LIMITS)
    return get_controller(name)


class FaultyMeasurement:
    """The exact projection, damaged.

    Parameters
    ----------
    camera
        The camera.
    noise
        Standard deviation of Gaussian pixel noise [px].
    drop
        Probability that a frame is lost (no measurement).
    outliers
        Probability that one point of a frame jumps 50-300 px.
    nan_frames, nan_points, inf_points
        Probabilities of a frame of NaN pixels, of one point NaN, of one point inf.
    elapsed
        Detection times [s] to draw each frame's ``elapsed`` from (τ jitter with ``tau="measured"``).
    seed
        Seed of the damage (reset by `reset`).

    Notes
    -----
    The first frame after `reset` is not damaged: `qpservo.simulate` takes the target pixels from it.
    """

    def __init__(
        self,
        camera: Any,
        *,
        noise: float = 0.0,
        drop: float = 0.0,
        outliers: float = 0.0,
        nan_frames: float = 0.0,
        nan_points: float = 0.0,
        inf_points: float = 0.0,
        elapsed: np.ndarray | None = None,
        seed: int = 0,
    ) -> None:
        self.inner = ProjectedPoints(camera)
        self.noise, self.drop, self.outliers = noise, drop, outliers
        self.nan_frames, self.nan_points, self.inf_points = nan_frames, nan_points, inf_points
        self.elapsed = None if elapsed is None else np.asarray(elapsed, dtype=float)
        self.seed = seed
        self.rng = np.random.default_rng(seed)
        self.damaged: Counter[str] = Counter()
        self.calls = 0

    def reset(self) -> None:
        """Restart the damage from the seed."""
        self.rng = np.random.default_rng(self.seed)
        self.damaged = Counter()
        self.calls = 0
        self.inner.reset()

    def measure(self, camera_pose: np.ndarray, marker_pose: np.ndarray, points: np.ndarray) -> Measurement:
        """Project, then damage."""
        m = self.inner.measure(camera_pose, marker_pose, points)
        self.calls += 1
        if self.calls == 1:
            return m
        rng = self.rng
        e = float(rng.choice(self.elapsed)) if self.elapsed is not None and self.elapsed.size else 0.0
        if m.pixels is None:
            return Measurement(None, None, elapsed=e, reason=m.reason)
        truth = np.array(m.pixels, dtype=float)
        if self.drop and rng.random() < self.drop:
            self.damaged["dropped"] += 1
            return Measurement(None, None, elapsed=e, reason="dropped frame")
        px = truth + (rng.normal(size=truth.shape) * self.noise if self.noise else 0.0)
        n = px.shape[0]
        if self.outliers and rng.random() < self.outliers:
            i = int(rng.integers(n))
            a = rng.uniform(0.0, 2.0 * math.pi)
            px[i] += rng.uniform(50.0, 300.0) * np.array([math.cos(a), math.sin(a)])
            self.damaged["outlier"] += 1
        if self.nan_frames and rng.random() < self.nan_frames:
            px[:] = math.nan
            self.damaged["NaN frame"] += 1
        if self.nan_points and rng.random() < self.nan_points:
            px[int(rng.integers(n))] = math.nan
            self.damaged["NaN point"] += 1
        if self.inf_points and rng.random() < self.inf_points:
            px[int(rng.integers(n)), int(rng.integers(2))] = math.inf
            self.damaged["inf point"] += 1
        return Measurement(px, m.depths, elapsed=e, truth=truth)


def detection_times(frames: int, *, seed: int) -> np.ndarray:
    """Full-frame `qpservo.vision.detect_marker1` times [s] on rendered views at random poses."""
    from benchmarks.vision import EYE, random_pose
    from qpservo.errors import MarkerNotFound
    from qpservo.vision import detect_marker1, render_view

    _, camera = pa10_models()
    rng = np.random.default_rng([seed, 4242])
    out = []
    for _ in range(frames):
        img = render_view(camera, EYE, random_pose(camera, rng), blur_sigma=0.8, noise_std=2.0, rng=rng)
        t0 = time.perf_counter()
        with contextlib.suppress(MarkerNotFound):
            detect_marker1(img)
        out.append(time.perf_counter() - t0)
    return np.array(out)


def leaving_sequence(steps: int = 200, *, distance: float = 0.8) -> np.ndarray:
    """Marker poses: from the workcell's start, sideways (world y) fast enough to leave the view, then back.

    An eighth of the steps away (a half-cosine), three eighths away, an eighth back, the rest still.
    """
    e = max(steps // 8, 1)
    profile = np.concatenate(
        (
            0.5 - 0.5 * np.cos(np.linspace(0.0, math.pi, e)),
            np.ones(3 * e),
            0.5 + 0.5 * np.cos(np.linspace(0.0, math.pi, e)),
            np.zeros(max(steps - 5 * e, 0)),
        )
    )
    poses = np.repeat(np.asarray(MARKER_START, dtype=float)[None], profile.shape[0], axis=0)
    poses[:, 1, 3] += distance * profile
    return poses


def recovery_times(trace: Trace, clean: np.ndarray | None) -> tuple[list[float], bool]:
    """Steps from the end of each loss until the error is back within ``max(5 px, 2 × clean)``.

    ``clean`` is the step error of the same controller and sequence without faults (None: twice the
    error before the loss). A loss that never recovers gives ``inf``.

    Returns
    -------
    recoveries
        One per loss that ended before the run did.
    lost_at_end
        Whether the run ended lost.
    """
    e = trace.step_error
    lost = np.asarray(trace.lost, dtype=bool)
    out: list[float] = []
    k, K = 0, lost.shape[0]
    while k < K:
        if not lost[k]:
            k += 1
            continue
        start = k
        while k < K and lost[k]:
            k += 1
        if k >= K:
            return out, True
        before = e[start - 1] if start > 0 and np.isfinite(e[start - 1]) else 0.0
        rec = math.inf
        for j in range(k, K):
            if lost[j] or not np.isfinite(e[j]):
                continue
            ref = clean[j] if clean is not None and j < clean.shape[0] and np.isfinite(clean[j]) else before
            if e[j] <= max(5.0, 2.0 * ref):
                rec = float(j - k)
                break
        out.append(rec)
    return out, False


def _cell(trace: Trace, clean: np.ndarray | None, source: FaultyMeasurement | None) -> dict[str, Any]:
    s = trace.summary()
    rec, at_end = recovery_times(trace, clean)
    finite = [r for r in rec if math.isfinite(r)]
    statuses = Counter(str(x) for x in trace.status)
    return {
        "steps": s["steps"],
        "max_error_after_start_px": s["max_error_after_start_px"],
        "rms_error_after_start_px": s["rms_error_after_start_px"],
        "lost_steps": s["lost_steps"],
        "losses": len(rec) + int(at_end),
        "lost_at_end": at_end,
        "recovery_max_steps": max(finite) if finite else (0.0 if not rec else math.inf),
        "never_recovered": sum(1 for r in rec if not math.isfinite(r)),
        "velocity_violations": s["velocity_violations"],
        "position_violations": s["position_violations"],
        "acceleration_violations": s["acceleration_violations"],
        "fallbacks": s["fallbacks"],
        "deadline_misses": s["deadline_misses"],
        "overruns": int(statuses.get("overrun", 0)),
        "nonfinite_steps": int((~np.isfinite(trace.dq)).any(axis=1).sum()),
        "statuses": dict(statuses),
        "damaged": dict(source.damaged) if source is not None else {},
        "crash": "",
    }


def run_grid(
    *,
    seed: int,
    sequences: tuple[str, ...] = ("medium", "fast"),
    max_steps: int | None = None,
    jitter: np.ndarray | None = None,
    controllers: tuple[str, ...] = GRID_CONTROLLERS,
    progress: Callable[[str], None] | None = None,
) -> dict[str, Any]:
    """Every controller under every fault (3 points, ΔT = 10 ms, τ = 2 ms modelled or measured).

    Parameters
    ----------
    seed
        Seed of the damage.
    sequences
        The course's sequences to run (each fault on each).
    max_steps
        Cut the sequences (quick runs).
    jitter
        Detection times [s] for the τ-jitter faults (`detection_times`).
    controllers
        Names of `benchmarks.common` controllers.
    progress
        Called with each controller's name when it starts.

    Returns
    -------
    dict
        ``cells[controller][fault][sequence]``: the figures of the run; ``steps``: total steps.
    """
    robot, camera = pa10_models()
    pts = marker_points(3)
    cells: dict[str, Any] = {}
    total = 0
    leave = leaving_sequence(200 if max_steps is None else max(max_steps, 8))
    for name in controllers:
        if progress is not None:
            progress(name)
        c = controller(name)
        cells[name] = {}
        clean: dict[str, np.ndarray] = {}
        for fault, kw in GRID_FAULTS.items():
            cells[name][fault] = {}
            kw = dict(kw)
            leaving = bool(kw.pop("leave", False))
            use_jitter = bool(kw.pop("jitter", False))
            runs = ("leaving",) if leaving else sequences
            for seq in runs:
                source = FaultyMeasurement(
                    camera, seed=seed + len(cells[name]), elapsed=jitter if use_jitter else None, **kw
                )
                try:
                    trace = simulate(
                        robot,
                        camera,
                        leave if leaving else seq,
                        pts,
                        solver=c.solver(),
                        dt=0.010,
                        tau="measured" if use_jitter else 0.002,
                        measurement=source,
                        marker_start=MARKER_START if leaving else None,
                        **c.servo_options(0.5),  # its limits, terms and estimators (fresh); depth 0.5 m
                        max_steps=max_steps,
                    )
                except Exception as exc:  # a crash of the loop is what this grid looks for
                    cells[name][fault][seq] = {"crash": f"{type(exc).__name__}: {exc}"[:300]}
                    continue
                total += trace.steps
                if fault == "clean":
                    clean[seq] = trace.step_error
                ref = clean.get(seq) if not leaving else None
                cells[name][fault][seq] = _cell(trace, ref, source)
    return {"cells": cells, "steps": total, "sequences": list(sequences), "max_steps": max_steps}


def run_vision_blind(*, max_steps: int | None = None) -> dict[str, Any]:
    """The rendered camera and detector in the loop while the marker leaves the view and comes back.

    ``VisionMeasurement(policy=..., estimate_depth=True)`` with ``depth="true"``, 4 circles, ΔT = 35 ms,
    τ measured, ``qp-daqp``: crashes, steps on a prediction, joint travel while blind, and how far
    outside the image the predicted pixels went.
    """
    from qpservo.vision import marker1_circle_centres
    from qpservo.vision.loop import VisionMeasurement

    robot, camera = pa10_models()
    out: dict[str, Any] = {}
    poses = leaving_sequence(80 if max_steps is None else max(max_steps, 8))
    for policy in ("hold", "predict"):
        for depth in (0.5, "true"):
            key = f"policy={policy}, depth={depth}"
            source = VisionMeasurement(camera, policy=policy, estimate_depth=depth == "true")
            try:
                tr = simulate(
                    robot,
                    camera,
                    poses,
                    marker1_circle_centres(),
                    solver=QP("daqp"),
                    dt=0.035,
                    tau="measured",
                    depth=depth,
                    measurement=source,
                    marker_start=MARKER_START,
                )
            except Exception as exc:  # a crash is what this run looks for
                out[key] = {"crash": f"{type(exc).__name__}: {exc}"[:300]}
                continue
            predicted = np.asarray(tr.status == "predicted")
            blind = np.asarray(tr.lost, dtype=bool)
            travel = float(np.abs(tr.dq[blind]).sum()) if blind.any() else 0.0
            px = tr.pixels[predicted].reshape(-1, 2) if predicted.any() else np.zeros((0, 2))
            beyond = 0.0
            if px.size:
                du = np.maximum(np.maximum(-px[:, 0], px[:, 0] - camera.width), 0.0)
                dv = np.maximum(np.maximum(-px[:, 1], px[:, 1] - camera.height), 0.0)
                beyond = float(np.nanmax(np.hypot(du, dv)))
            s = tr.summary()
            out[key] = {
                "steps": tr.steps,
                "lost_steps": s["lost_steps"],
                "predicted_steps": int(predicted.sum()),
                "blind_joint_travel_rad": travel,
                "predicted_beyond_image_px": beyond,
                "velocity_violations": s["velocity_violations"],
                "position_violations": s["position_violations"],
                "max_error_after_start_px": s["max_error_after_start_px"],
                "crash": "",
            }
    return out


def _rss_bytes() -> int:
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError):  # pragma: no cover - not Linux
        return 0


def run_long(name: str, steps: int, *, seed: int, samples: int = 50, track: bool = True) -> dict[str, Any]:
    """One servo loop of ``steps`` periods with tracemalloc, the marker moving forever.

    ΔT = 10 ms, τ = 2 ms, 3 points, pixel noise σ = 1 px, 2 % dropped frames (the servo brakes);
    the marker wanders smoothly around the workcell's start pose. Memory (tracemalloc's current
    size and the process's RSS) is sampled ``samples`` times after a warm-up of a tenth of the run.

    Returns
    -------
    dict
        Steps, statuses, non-finite or out-of-box steps, exceptions, and the memory samples.
    """
    robot, camera = pa10_models()
    c = controller(name)
    pts = marker_points(3)
    source = FaultyMeasurement(camera, noise=1.0, drop=0.02, seed=seed)
    q = robot.home.copy()
    T = np.eye(4)
    R0, t0 = robot.camera_kinematics(q)[:2]
    T[:3, :3], T[:3, 3] = R0, t0
    start = np.asarray(MARKER_START, dtype=float)
    target = source.inner.measure(T, start, pts).pixels
    servo = ImageServo(robot, camera, c.solver(), target=target, limits=c.limits, terms=c.terms)
    is_qp = isinstance(servo.solver, QP)
    statuses: Counter[str] = Counter()
    nonfinite = out_of_box = exceptions = 0
    errors: list[str] = []
    warm = max(steps // 10, 1)
    every = max((steps - warm) // samples, 1)
    mem: list[tuple[int, int, int]] = []
    pose = start.copy()
    max_err = 0.0
    t_start = time.perf_counter()
    for k in range(steps):
        if track and k == warm:
            tracemalloc.start()
        a = 2.0 * math.pi * k
        pose[:3, 3] = start[:3, 3] + (
            0.05 * math.sin(a / 700.0),
            0.04 * math.sin(a / 1100.0),
            0.03 * math.sin(a / 1700.0),
        )
        R, t, J = robot.camera_kinematics(q)
        T[:3, :3], T[:3, 3] = R, t
        m = source.measure(T, pose, pts)
        try:
            if m.pixels is None:
                out = servo.brake(q, dt=0.010, tau=0.002)
            else:
                out = servo.step(q, m.pixels, dt=0.010, tau=0.002, jacobian=J, deadline=None)
                if m.truth is not None:
                    max_err = max(max_err, float(np.hypot(*(target - m.truth).T).max()))
        except Exception as exc:  # an escape from the servo is what this run looks for
            exceptions += 1
            if len(errors) < 5:
                errors.append(f"step {k}: {type(exc).__name__}: {exc}")
            continue
        step = out.step
        statuses[str(step.status)] += 1
        dq = step.dq
        if not np.isfinite(dq).all():
            nonfinite += 1
            continue
        b = out.bounds
        inside = b.contains(dq, tol=0.0) if is_qp else bool(((dq >= b.velocity_lb) & (dq <= b.velocity_ub)).all())
        if step.status is not StepStatus.UNBOUNDED and not inside:
            out_of_box += 1
        q = robot.integrate(q, dq)
        if track and k >= warm and (k - warm) % every == 0:
            cur, _ = tracemalloc.get_traced_memory()
            mem.append((k, cur, _rss_bytes()))
    elapsed = time.perf_counter() - t_start
    peak = 0
    if track and tracemalloc.is_tracing():
        cur, peak = tracemalloc.get_traced_memory()
        mem.append((steps, cur, _rss_bytes()))
        tracemalloc.stop()
    traced = np.array([m[1] for m in mem], dtype=float)
    ks = np.array([m[0] for m in mem], dtype=float)
    slope = float(np.polyfit(ks, traced, 1)[0]) * 1e5 if ks.size >= 3 else math.nan
    return {
        "controller": name,
        "steps": steps,
        "elapsed_s": elapsed,
        "statuses": dict(statuses),
        "nonfinite": nonfinite,
        "out_of_box": out_of_box,
        "exceptions": exceptions,
        "errors": errors,
        "max_error_px": max_err,
        "memory": mem,
        "traced_first_kib": float(traced[0] / 1024) if traced.size else math.nan,
        "traced_last_kib": float(traced[-1] / 1024) if traced.size else math.nan,
        "traced_growth_kib": float((traced[-1] - traced[0]) / 1024) if traced.size else math.nan,
        "traced_max_growth_kib": float((traced.max() - traced[0]) / 1024) if traced.size else math.nan,
        "traced_peak_kib": peak / 1024,
        "slope_bytes_per_1e5_steps": slope,
        "rss_growth_kib": float((mem[-1][2] - mem[0][2]) / 1024) if mem else math.nan,
    }


def run_timing(name: str, steps: int, *, seed: int, measured: bool = False) -> dict[str, Any]:
    """`qpservo.simulate` at ΔT = 5 ms, the sequences one after another, pixel noise σ = 0.5 px.

    With ``measured=False``, τ is modelled at 1 ms and each solve's deadline is ΔT − τ = 4 ms; with
    ``measured=True``, ``tau="measured"`` and the deadline is what is left of each period. Returns the
    deadline misses, overruns (the step's time reached ΔT: the robot held still), fallbacks, and the
    solve times (median, p99, max) over the steps the solver chose.
    """
    robot, camera = pa10_models()
    c = controller(name)
    order = ("slow", "medium", "fast")
    left = steps
    traces = []
    k = 0
    crash = ""
    while left > 0:
        seq = order[k % len(order)]
        n = min(left, load_sequence(seq).shape[0])
        try:
            traces.append(
                simulate(
                    robot,
                    camera,
                    seq,
                    3,
                    solver=c.solver(),
                    dt=0.005,
                    tau="measured" if measured else 0.001,
                    deadline=None if measured else 0.004,
                    measurement=FaultyMeasurement(camera, noise=0.5, seed=seed + k),
                    limits=c.limits,
                    terms=c.terms,
                    max_steps=n,
                )
            )
        except Exception as exc:  # a crash is what this run looks for
            crash = f"{type(exc).__name__}: {exc}"[:300]
            break
        left -= n
        k += 1
    status = np.concatenate([t.status for t in traces]) if traces else np.zeros(0, dtype=str)
    solve = np.concatenate([t.solve_time[t.solved] for t in traces]) if traces else np.zeros(0)
    tau = np.concatenate([t.tau for t in traces]) if traces else np.zeros(0)
    viol = sum(t.summary()["velocity_violations"] + t.summary()["position_violations"] for t in traces)
    streak = longest = 0
    for t in traces:
        streak = 0
        for s in t.status.tolist():
            streak = streak + 1 if s == "overrun" else 0
            longest = max(longest, streak)
    return {
        "controller": name,
        "tau": "measured" if measured else 0.001,
        "steps": int(status.shape[0]),
        "deadline_misses": int(np.count_nonzero(status == "deadline")),
        "overruns": int(np.count_nonzero(status == "overrun")),
        "longest_overrun_streak": int(longest),
        "runs": len(traces),
        "fallbacks": int(np.count_nonzero(status == "fallback")),
        "violations": int(viol),
        "solve_median_us": float(np.median(solve) * 1e6) if solve.size else math.nan,
        "solve_p99_us": float(np.percentile(solve, 99) * 1e6) if solve.size else math.nan,
        "solve_max_ms": float(solve.max() * 1e3) if solve.size else math.nan,
        "tau_p99_ms": float(np.percentile(tau, 99) * 1e3) if tau.size else math.nan,
        "tau_max_ms": float(tau.max() * 1e3) if tau.size else math.nan,
        "crash": crash,
    }
