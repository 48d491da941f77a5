"""What the estimate of the target's motion costs the predictive step: the same planner fed by
estimates from none to a preview of the true future.

    python -m benchmarks.prediction [--per-run] [--decay D] [--estimates ...] [--markdown docs/results/prediction.md]

On the 12 runs of issue 11 (medium and fast, 1 and 3 points, ΔT = 50, 20 and 10 ms, the workcell's
acceleration limits), ``mpc-daqp-acc``'s planner (`qpservo.solvers.Predictive`, its defaults) is run
with each of these predictions of the target's image motion over the horizon:

- ``still``: none; the target assumed to stand still (`Predictive` with no feed-forward);
- ``finite-difference``: `qpservo.FiniteDifference`, the last period's unexplained image motion;
- ``kalman``: `qpservo.ConstantVelocityKalman`, the benchmark's ``mpc-daqp-acc``;
- ``true-velocity``: the target's true image motion over the last period, seen from the current
  camera pose (no noise, no linearisation error), extrapolated as the estimators' is (the planner's
  ``decay``). It is the best a constant-velocity estimate can be. It reads the simulation's marker
  path, so it is a yardstick, not a controller;
- ``preview``: the target's true image motion over each of the next ``N`` periods, from the current
  camera pose. Not causal: it knows the future.

Each is compared with the one-step ``qp-daqp-acc``: the geometric mean over the runs of the ratio of
their RMS (and largest) errors after step 0, as issue 11 asks. Deterministic (modelled τ = 0): the
numbers do not depend on the machine.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from benchmarks.common import acceleration_limits, environment, pa10_models
from benchmarks.horizon import RUNS, baseline_summaries, geometric_mean
from qpservo import (
    MARKER_START,
    Camera,
    ConstantVelocityKalman,
    FiniteDifference,
    ProjectedPoints,
    Robot,
    load_sequence,
    marker_points,
    simulate,
)
from qpservo._validation import FloatArray
from qpservo.measurement import Measurement, marker_points_in_camera
from qpservo.solvers import Predictive
from qpservo.solvers.predictive import DEFAULT_DECAY

#: The predictions compared, in the order of the table (from none to the true future).
ESTIMATES = ("still", "finite-difference", "kalman", "true-velocity", "preview")
#: Those that read the simulation's marker path (yardsticks, not controllers).
ORACLES = ("true-velocity", "preview")


class MarkerClock:
    """`qpservo.ProjectedPoints` that remembers which pose of the marker path it was last given.

    `simulate` measures once per step, ``poses[k]`` at step ``k`` (with the target given, no
    measurement before the loop), so the count since `reset` is the step.

    Parameters
    ----------
    camera
        The camera model.
    poses
        ``(K, 4, 4)`` the run's world-from-Marker poses (`qpservo.load_sequence`).
    """

    def __init__(self, camera: Camera, poses: FloatArray) -> None:
        self._inner = ProjectedPoints(camera)
        self.poses = poses
        self.step = -1

    def measure(self, camera_pose: FloatArray, marker_pose: FloatArray, points: FloatArray) -> Measurement:
        """Project the points, and count the step (a pose off the path is an error, not a guess)."""
        self.step += 1
        if self.step >= self.poses.shape[0] or not np.array_equal(marker_pose, self.poses[self.step]):
            raise RuntimeError(f"MarkerClock: measure() call {self.step} was not given the path's pose {self.step}")
        return self._inner.measure(camera_pose, marker_pose, points)

    def reset(self) -> None:
        """Start the count again."""
        self._inner.reset()
        self.step = -1


class Oracle(Predictive):
    """`Predictive` whose prediction of the target's image motion comes from the true marker path.

    Parameters
    ----------
    robot, camera
        The models the simulation runs (for the current camera pose and the projection).
    clock
        The run's `MarkerClock` (the step, and the path).
    points
        ``(M, 3)`` the tracked points in the Marker frame [m].
    preview
        True: the true motion over each of the next periods (not causal). False: the true motion of
        the last period, extrapolated by the planner's ``decay`` (the best constant-velocity estimate).
    decay
        `Predictive`'s ``decay``.
    """

    def __init__(
        self,
        robot: Robot,
        camera: Camera,
        clock: MarkerClock,
        points: FloatArray,
        *,
        preview: bool,
        decay: float = DEFAULT_DECAY,
    ) -> None:
        super().__init__(decay=decay)
        self._robot, self._camera, self._clock, self._points, self._preview = robot, camera, clock, points, preview

    def _pixels(self, camera_pose: FloatArray, k: int) -> FloatArray:
        """``(2M,)`` the path's pose ``k`` (held at its last) seen from ``camera_pose`` [px]."""
        poses = self._clock.poses
        pose = poses[min(max(k, 0), poses.shape[0] - 1)]
        return self._camera.project(marker_points_in_camera(camera_pose, pose, self._points))[0].ravel()

    def target_travel(self, context: Any) -> FloatArray:
        """``(N, 2M)`` the target's image displacement after ``1..N`` periods [px], from the true path."""
        T = self._robot.camera_pose(context.q)
        k = self._clock.step
        now = self._pixels(T, k)
        if context.pixels is None or not np.allclose(now, context.pixels.ravel(), rtol=0.0, atol=1e-6):
            raise RuntimeError(f"Oracle: the path's pose {k} does not give the pixels measured at this step")
        N = self._horizon  # this period's (build_period chose it before asking)
        if self._preview:
            return np.array([self._pixels(T, k + j + 1) - now for j in range(N)])
        last = now - self._pixels(T, k - 1) if k > 0 else np.zeros_like(now)
        return self._structure.travel[:N, None] * last


class EstimateRow(NamedTuple):
    """One prediction's figures over the runs.

    Attributes
    ----------
    estimate
        Its name (`ESTIMATES`).
    rms_ratio
        Geometric mean over the runs of RMS(mpc) / RMS(qp-daqp-acc), after step 0.
    max_ratio
        The same for the largest error after step 0.
    worst_rms_ratio, worst_max_ratio
        The largest of the per-run ratios.
    lost
        Lost steps summed over the runs.
    violations
        Steps with a velocity, position or acceleration limit violated, summed over the runs.
    per_run
        ``(RMS ratio, max ratio)`` of each run, in `RUNS`' order.
    """

    estimate: str
    rms_ratio: float
    max_ratio: float
    worst_rms_ratio: float
    worst_max_ratio: float
    lost: int
    violations: int
    per_run: tuple[tuple[float, float], ...]


def _violations(summary: dict[str, Any]) -> int:
    return sum(int(summary[key]) for key in ("velocity_violations", "position_violations", "acceleration_violations"))


def run(estimate: str, sequence: str, points: int, dt: float, *, decay: float = DEFAULT_DECAY) -> dict[str, Any]:
    """One run of the planner with one prediction; its `qpservo.Trace.summary`.

    Parameters
    ----------
    estimate
        One of `ESTIMATES`.
    sequence, points, dt
        The run: a built-in sequence, 1 or 3 points, the period [s].
    decay
        The planner's ``decay`` (`Predictive`).

    Returns
    -------
    dict
        The trace's summary.

    Raises
    ------
    RuntimeError
        If a yardstick's step fell back (its prediction raised: the path and the run out of step).
    """
    if estimate not in ESTIMATES:
        raise ValueError(f"estimate: expected one of {', '.join(ESTIMATES)}, got {estimate!r}")
    robot, camera = pa10_models()
    poses = load_sequence(sequence)
    pts = marker_points(points)
    clock = MarkerClock(camera, poses)
    # The target as simulate() sets it (the workcell's marker pose seen from home), given here so the
    # clock sees only the loop's measurements.
    start = marker_points_in_camera(robot.camera_pose(robot.home), MARKER_START, pts)
    target = camera.project(start)[0]
    feedforward: Any = None
    solver: Predictive
    if estimate in ORACLES:
        solver = Oracle(robot, camera, clock, pts, preview=estimate == "preview", decay=decay)
    else:
        solver = Predictive(decay=decay)
        feedforward = {"still": None, "finite-difference": FiniteDifference(), "kalman": ConstantVelocityKalman()}[
            estimate
        ]
    trace = simulate(
        robot,
        camera,
        poses,
        pts,
        solver=solver,
        dt=dt,
        limits=acceleration_limits(),
        feedforward=feedforward,
        measurement=clock,
        target=target,
    )
    summary = trace.summary()
    if estimate in ORACLES and summary["fallbacks"]:
        # The servo guards a solver of its own subclass: an Oracle that raised (a clock out of step
        # with the path) would have fallen back and logged, and its row would be no yardstick.
        raise RuntimeError(f"{estimate} on {sequence}, {points} pt, {dt * 1e3:g} ms: {summary['fallbacks']} fallbacks")
    return summary


def measure(
    estimates: Sequence[str] = ESTIMATES,
    *,
    decay: float = DEFAULT_DECAY,
    progress: Callable[[str], None] | None = None,
) -> tuple[list[EstimateRow], dict[str, int]]:
    """The figures of each prediction against ``qp-daqp-acc``.

    Parameters
    ----------
    estimates
        Names from `ESTIMATES`.
    decay
        The planner's ``decay`` in every row (`Predictive`).
    progress
        Called with each estimate's name as it starts (None: silent).

    Returns
    -------
    rows, baseline
        One `EstimateRow` per estimate; the baseline's lost steps and violations summed over the runs.
    """
    base = baseline_summaries()
    rows = []
    for name in estimates:
        if progress is not None:
            progress(name)
        rms, big, lost, bad = [], [], 0, 0
        for (s, n, dt), b in zip(RUNS, base, strict=True):
            m = run(name, s, n, dt, decay=decay)
            rms.append(m["rms_error_after_start_px"] / b["rms_error_after_start_px"])
            big.append(m["max_error_after_start_px"] / b["max_error_after_start_px"])
            lost += int(m["lost_steps"])
            bad += _violations(m)
        per_run = tuple(zip(rms, big, strict=True))
        rows.append(EstimateRow(name, geometric_mean(rms), geometric_mean(big), max(rms), max(big), lost, bad, per_run))
    baseline = {"lost": sum(int(b["lost_steps"]) for b in base), "violations": sum(_violations(b) for b in base)}
    return rows, baseline


def markdown(rows: Sequence[EstimateRow], baseline: dict[str, int], meta: dict[str, Any], *, per_run: bool) -> str:
    """The table as markdown (and, with ``per_run``, each run's ratios)."""
    command = meta.get("command", "python -m benchmarks.prediction")
    lines = [
        "# What the estimate of the target's motion costs",
        "",
        f"qpservo {meta['qpservo']}, commit {meta['commit']}; `{command}`; "
        f"{len(RUNS)} runs per row, all rows in {meta['wall_time_s']:.0f} s. Runs: medium and fast, 1 and 3 points, "
        "ΔT = 50, 20, 10 ms, acceleration limits. Every row is the same planner (`Predictive`, "
        f"decay {meta['decay']:g}) with another prediction of the target's image motion, against "
        f"`qp-daqp-acc` ({baseline['lost']} lost steps, {baseline['violations']} violations in all). Rows marked "
        "*yardstick* read the simulation's marker path: they are not controllers.",
        "",
        "| prediction | RMS ratio (geo. mean) | worst run's RMS ratio | max-error ratio (geo. mean) | "
        "worst run's max ratio | lost steps | violations |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        label = f"`{r.estimate}`" + (" *(yardstick)*" if r.estimate in ORACLES else "")
        if r.estimate == "kalman" and meta["decay"] == DEFAULT_DECAY:
            label += " **(mpc-daqp-acc)**"
        lines.append(
            f"| {label} | {r.rms_ratio:.3f} | {r.worst_rms_ratio:.3f} | {r.max_ratio:.3f} | {r.worst_max_ratio:.3f} | "
            f"{r.lost} | {r.violations} |"
        )
    if per_run:
        lines += [
            "",
            "Each run: RMS ratio / max-error ratio against `qp-daqp-acc`.",
            "",
            "| run | " + " | ".join(f"`{r.estimate}`" for r in rows) + " |",
            "|---|" + "---:|" * len(rows),
        ]
        for i, (s, n, dt) in enumerate(RUNS):
            cells = " | ".join(f"{r.per_run[i][0]:.3f} / {r.per_run[i][1]:.3f}" for r in rows)
            lines.append(f"| {s}, {n} pt, {dt * 1e3:.0f} ms | {cells} |")
    lines.append("")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the comparison and print (and optionally write) the table."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks.prediction", description=__doc__.split("\n")[0])
    parser.add_argument(
        "--estimates", default=",".join(ESTIMATES), help=f"comma list of predictions, from {', '.join(ESTIMATES)}"
    )
    parser.add_argument(
        "--decay", type=float, default=DEFAULT_DECAY, help=f"the planner's decay in (0, 1] (default {DEFAULT_DECAY})"
    )
    parser.add_argument("--per-run", action="store_true", help="also print each run's ratios")
    parser.add_argument("--markdown", type=Path, default=None, help="write the table here")
    args = parser.parse_args(argv)
    names = [e.strip() for e in args.estimates.split(",") if e.strip()]
    unknown = [e for e in names if e not in ESTIMATES]
    if not names or unknown:
        parser.error(f"argument --estimates: expected names from {', '.join(ESTIMATES)}, got {args.estimates!r}")
    if not 0.0 < args.decay <= 1.0:
        parser.error(f"argument --decay: expected a factor per period in (0, 1], got {args.decay!r}")
    t0 = time.perf_counter()
    rows, baseline = measure(names, decay=args.decay)
    env = environment()
    meta = {
        "qpservo": env.get("qpservo", "?"),
        "commit": env.get("commit", "?"),
        "wall_time_s": time.perf_counter() - t0,
        "decay": args.decay,
        "command": " ".join(["python -m benchmarks.prediction", *(sys.argv[1:] if argv is None else argv)]),
    }
    text = markdown(rows, baseline, meta, per_run=args.per_run)
    sys.stdout.write(text)
    if args.markdown is not None:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
