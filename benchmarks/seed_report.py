"""Reproduce the 2016 RoVi1 report's simulation experiments, baseline and QP side by side.

    python -m benchmarks.seed_report --out DIR [--quick] [--workers N]

The 2016 baseline is :class:`~qpservo.solvers.PseudoInverse` ``("clip")`` (``pinv-clip``): the
least-norm step, each joint clipped to its velocity limit, as the 2016 code's ``saturateDQ`` did;
``pinv-scale`` (the step scaled down as a whole, qpservo's other benchmarks' baseline) runs beside it.
The QP is :class:`~qpservo.solvers.QP` ``("daqp")``. All run the same loop: fixed depth 0.5 m in
the interaction matrix, gain 1, modelled compute time τ = 0, the projected (exact) marker points as
measurement. Written to DIR:

* ``joints_<seq>_3pt_1000ms_<controller>.png`` and ``tool_pose_...``: trajectories at ΔT = 1 s;
* ``error_vs_dt.png`` (max error after step 0: the tracking) and ``error_vs_dt_all_steps.png``
  (max error over all steps, dominated by step 0, the marker's jump from its starting pose to the
  first line of the file), from a sweep over ΔT = 1000…50 ms in 50 ms steps and 20…5 ms in 1 ms
  steps, 1 and 3 points, three sequences; ``sweep.csv`` holds every run's summary;
* ``limits_medium_3pt_10ms_<controller>.png``: joint positions and velocities scaled to their
  limits where the baseline saturates, ``error_medium_3pt_10ms.png`` (error over time there) and
  ``image_paths_medium_3pt_10ms.png`` (the points' paths in the image, baseline and QP);
* ``error_<seq>_3pt.png``: error over time at the report's periods (50 and 35 ms; 100 ms on fast);
* ``prediction_slow_1pt_gain<λ>.png``: the simulated error against :mod:`qpservo.analysis`;
* a CSV next to every PNG with the plotted data, and ``summary.md``.

Uses only qpservo's public API.
"""

from __future__ import annotations

import argparse
import csv
import os
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import make_controller, pa10_models
from qpservo import analysis, pa10, plotting
from qpservo.sequences import load_sequence, marker_points
from qpservo.sim import simulate
from qpservo.trace import SUMMARY_KEYS, Trace

SEQUENCES = ("slow", "medium", "fast")
POINT_SETS = (1, 3)
#: Controllers: record name -> how the summary names it.
CONTROLLERS = {
    "pinv-clip": "baseline (pinv-clip, 2016)",
    "pinv-scale": "baseline, scaled (pinv-scale)",
    "qp-daqp": "QP (daqp)",
}
#: The 2016 project's published maxima (its "maxEuc_dU": the largest over all steps of the pixel
#: errors summed over the points) [px], from the tables of one group's public repository
#: (github.com/BatekPetr/FinalProject, results/errors/*.csv for ΔT = 1000-50 ms, flat over ΔT, and
#: results/*.csv for 20-5 ms). Its 20-5 ms tables for slow and medium hold the fast sequence's runs
#: (the plugin always read the fast motion file), so only fast is given there.
REPORT_2016: dict[tuple[str, int, int], int] = {
    **{("slow", 1, d): 52 for d in (1000, 50)},
    **{("slow", 3, d): 156 for d in (1000, 50)},
    **{("medium", 1, d): 41 for d in (1000, 50)},
    **{("medium", 3, d): 123 for d in (1000, 50)},
    **{("fast", 1, d): 60 for d in (1000, 50)},
    **{("fast", 3, d): 191 for d in (1000, 50)},
    ("fast", 1, 20): 60,
    ("fast", 1, 10): 60,
    ("fast", 1, 5): 166,
    ("fast", 3, 20): 191,
    ("fast", 3, 10): 310,
    ("fast", 3, 5): 748,
}
#: The 2016 loop settings, the same for both controllers.
DEPTH = 0.5
TAU = 0.0
GAIN = 1.0
#: The sweep's periods [ms]: the report's grid.
FULL_DT_MS = (*range(1000, 49, -50), *range(20, 4, -1))
QUICK_DT_MS = (1000, 50, 20, 10, 5)
#: Periods of the summary table [ms].
TABLE_DT_MS = (1000, 50, 20, 10, 5)
#: Where the baseline saturates and loses the marker: (sequence, points, ΔT [ms]).
SATURATING_RUN = ("medium", 3, 10)
#: The report's error-over-time periods [ms] per sequence.
REPORT_ERROR_DT_MS = {"slow": (50, 35), "medium": (50, 35), "fast": (100,)}


def run(
    sequence: str, points: int | np.ndarray, dt_ms: float, controller: str, *, robot: Any = None, **kwargs: Any
) -> Trace:
    """One servo run with the 2016 settings (depth 0.5 m, τ = 0, λ = 1 unless overridden); ``robot``
    (default the PA10 of `pa10_models`) sets the frame whose pose the trace records."""
    default, camera = pa10_models()
    robot = default if robot is None else robot
    options: dict[str, Any] = {"tau": TAU, "gain": GAIN, "depth": DEPTH}
    options.update(kwargs)
    return simulate(robot, camera, sequence, points, solver=make_controller(controller), dt=dt_ms * 1e-3, **options)


def _sweep_job(job: tuple[str, int, float, str]) -> dict[str, Any]:
    sequence, points, dt_ms, controller = job
    trace = run(sequence, points, dt_ms, controller)
    record: dict[str, Any] = {"sequence": sequence, "points": points, "dt": dt_ms * 1e-3, "controller": controller}
    record.update(trace.summary())
    return record


def sweep(dts_ms: Sequence[float], workers: int) -> list[dict[str, Any]]:
    """Summaries of every (sequence, points, ΔT, controller) run, in job order."""
    jobs = [(s, p, float(d), c) for s in SEQUENCES for p in POINT_SETS for c in CONTROLLERS for d in dts_ms]
    if workers <= 1:
        return [_sweep_job(j) for j in jobs]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(_sweep_job, jobs, chunksize=max(1, len(jobs) // (4 * workers))))


def marker_image_motion(trace: Trace, sequence: str, points: int) -> np.ndarray:
    """``w`` of :mod:`qpservo.analysis` for one point: the change of ``e = target − pixel`` that the
    marker alone causes over each period, ``(K, 2)`` [px per period].

    ``w[0] = e[0]`` (the start jump, entered as an initial error); for ``k >= 1`` the marker's move
    from pose ``k − 1`` to pose ``k`` seen from the camera where step ``k − 1`` left it:
    ``w[k] = −(proj(q[k−1], pose k) − proj(q[k−1], pose k−1))``, and ``proj(q[k−1], pose k)`` is
    ``trace.pixels[k]``.
    """
    robot, camera = pa10_models()
    poses = load_sequence(sequence)[: trace.steps]
    pts = marker_points(points)[:1]
    w = np.empty((trace.steps, 2))
    w[0] = trace.target[0] - trace.pixels[0, 0]
    for k in range(1, trace.steps):
        T = robot.camera_pose(trace.q[k - 1])
        P = poses[k - 1]
        world = pts @ P[:3, :3].T + P[:3, 3]
        before, _ = camera.project((world - T[:3, 3]) @ T[:3, :3])
        w[k] = -(trace.pixels[k, 0] - before[0])
    return w


def _save(fig: Any, out: Path, stem: str, written: list[Path]) -> None:
    written.append(plotting.save_figure(fig, out / f"{stem}.png"))
    written.append(plotting.figure_to_csv(fig, out / f"{stem}.csv"))


def _fmt(value: float, lost: int) -> str:
    text = "nan" if not np.isfinite(value) else f"{value:.1f}"
    return f"{text} (lost {lost})" if lost else text


def _grid(cell: Any) -> list[str]:
    """A Markdown table, a row per (sequence, points), a column per ΔT of `TABLE_DT_MS`; then a blank line."""
    lines = ["| sequence | points | " + " | ".join(f"ΔT = {d} ms" for d in TABLE_DT_MS) + " |"]
    lines.append("|---|---|" + "---|" * len(TABLE_DT_MS))
    for seq in SEQUENCES:
        for pts in POINT_SETS:
            lines.append(f"| {seq} | {pts} | " + " | ".join(cell(seq, pts, d) for d in TABLE_DT_MS) + " |")
    lines.append("")
    return lines


def summary_markdown(
    records: Sequence[dict[str, Any]],
    notes: Sequence[str],
    texture: dict[tuple[str, int, int], dict[str, Any]] | None = None,
) -> str:
    """The summary tables: max error per sequence, point set and ΔT, baselines vs QP; with
    ``texture`` (summaries of the 2016-convention runs by (sequence, points, ΔT [ms])) first the
    2016 report's own figure against its published tables."""
    index = {(r["sequence"], r["points"], round(r["dt"] * 1e3), r["controller"]): r for r in records}
    ctrls = list(CONTROLLERS)
    lines = ["# 2016 experiments: baseline vs QP", ""]
    lines += [
        f"Loop: depth {DEPTH} m (fixed), gain λ = {GAIN}, τ = {TAU} s, projected marker points, "
        "f = 823.49 px. Each cell: " + " / ".join(CONTROLLERS.values()) + ". "
        "'lost n': the marker left the image on n steps (the robot held still); the maximum then "
        "covers only the steps on which it was seen.",
        "",
    ]
    if texture:
        lines += ["## The 2016 report's figure: errors summed over the points, all steps [px]", ""]
        lines.append(
            "`max_summed_error_px` of the 2016 code's step (`pinv-2016`: RobWork's truncated "
            "pseudo-inverse, each joint clipped) with the points on the `MarkerTexture` frame "
            '(`marker_points(..., frame="texture")`, where the 2016 code put them) / the 2016 table '
            "(`REPORT_2016`; '–' where it has none)."
        )
        lines.append("")

        def against_2016(seq: str, pts: int, d: int) -> str:
            r = texture.get((seq, pts, d))
            ours = "–" if r is None else _fmt(float(r["max_summed_error_px"]), int(r["lost_steps"]))
            theirs = REPORT_2016.get((seq, pts, d))
            return f"{ours} / {theirs if theirs is not None else '–'}"

        lines += _grid(against_2016)
    for key, heading in (
        ("max_error_after_start_px", "Maximum pixel error after step 0 [px]"),
        ("max_error_px", "Maximum pixel error, all steps (step 0 is the start jump) [px]"),
    ):
        lines += [f"## {heading}", ""]

        def side_by_side(seq: str, pts: int, d: int, key: str = key) -> str:
            rs = [index.get((seq, pts, d, c)) for c in ctrls]
            if any(r is None for r in rs):
                return "–"
            return " / ".join(_fmt(float(r[key]), int(r["lost_steps"])) for r in rs if r is not None)

        lines += _grid(side_by_side)
    viol = [r for r in records if r["velocity_violations"] or r["position_violations"]]
    lines += ["## Limits", ""]
    if viol:
        lines.append("Runs that violated a limit:")
        for r in viol:
            lines.append(
                f"- {r['controller']} {r['sequence']} {r['points']} pt ΔT = {r['dt'] * 1e3:g} ms: "
                f"{r['velocity_violations']} velocity, {r['position_violations']} position violations"
            )
    else:
        lines.append(f"No run of the sweep ({len(records)} runs) violated a velocity or position limit.")
    lost = [r for r in records if r["lost_steps"]]
    by_ctrl = {c: sum(1 for r in lost if r["controller"] == c) for c in ctrls}
    lines.append("Runs that lost the marker: " + ", ".join(f"{CONTROLLERS[c]}: {n}" for c, n in by_ctrl.items()) + ".")
    lines.append("")
    if notes:
        lines += ["## Notes", "", *[f"- {n}" for n in notes], ""]
    return "\n".join(lines)


def _write_records(records: Sequence[dict[str, Any]], path: Path) -> None:
    cols = ["sequence", "points", "dt", "controller", *SUMMARY_KEYS]
    with path.open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=cols)
        w.writeheader()
        for r in records:
            w.writerow({k: r[k] for k in cols})


def main(argv: Sequence[str] | None = None) -> int:
    """Run the experiments and write the figures, CSVs and summary; returns the exit status."""
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.seed_report",
        description="Reproduce the 2016 PA10 visual-servoing experiments (baseline vs QP): figures, CSVs, summary.md.",
    )
    parser.add_argument("--out", type=Path, required=True, help="output folder (created)")
    parser.add_argument(
        "--quick", action="store_true", help=f"sweep only ΔT = {', '.join(map(str, QUICK_DT_MS))} ms (a small subset)"
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=min(2, os.cpu_count() or 1),
        help="processes for the ΔT sweep (default: min(2, CPUs); 1 runs in this process)",
    )
    args = parser.parse_args(argv)
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    written: list[Path] = []
    notes: list[str] = []
    t_start = time.perf_counter()

    # Trajectories at ΔT = 1 s, 3 points.
    # The tool pose as the 2016 report gave it: RobWork's CameraSim frame (the joints are the same).
    camera_sim = pa10(tool_frame="camera_sim")
    for seq in SEQUENCES:
        traces = {c: run(seq, 3, 1000, c, robot=camera_sim) for c in CONTROLLERS}
        for c, tr in traces.items():
            _save(plotting.plot_joints(tr), out, f"joints_{seq}_3pt_1000ms_{c}", written)
            _save(plotting.plot_tool_pose(tr), out, f"tool_pose_{seq}_3pt_1000ms_{c}", written)
        qp = traces["qp-daqp"]
        apart = max(float(np.abs(tr.q - qp.q).max()) for c, tr in traces.items() if c != "qp-daqp")
        notes.append(
            f"{seq}, 3 points, ΔT = 1000 ms: the baselines' and the QP's joint paths differ by at most "
            f"{apart:.1e} rad (no bound is active)."
        )
    print(f"trajectories: {time.perf_counter() - t_start:.1f} s", flush=True)

    # Max error against ΔT.
    t0 = time.perf_counter()
    dts = QUICK_DT_MS if args.quick else FULL_DT_MS
    records = sweep(dts, args.workers)
    _write_records(records, out / "sweep.csv")
    written.append(out / "sweep.csv")
    fig = plotting.plot_error_vs_dt(
        records,
        key="max_error_after_start_px",
        title="Tracking: maximum pixel error after step 0 [px] against the control period ΔT [ms]",
    )
    _save(fig, out, "error_vs_dt", written)
    fig = plotting.plot_error_vs_dt(
        records,
        key="max_error_px",
        title="Maximum pixel error over all steps [px] against ΔT [ms]: step 0's start jump dominates slow and medium",
    )
    _save(fig, out, "error_vs_dt_all_steps", written)
    print(f"sweep: {len(records)} runs in {time.perf_counter() - t0:.1f} s ({args.workers} workers)", flush=True)

    # Where the baseline saturates: limits and error over time.
    seq, pts, dt_ms = SATURATING_RUN
    sat = {c: run(seq, pts, dt_ms, c) for c in CONTROLLERS}
    for c, tr in sat.items():
        _save(plotting.plot_limits(tr), out, f"limits_{seq}_{pts}pt_{dt_ms}ms_{c}", written)
        s = tr.summary()
        notes.append(
            f"{seq}, {pts} points, ΔT = {dt_ms} ms, {CONTROLLERS[c]}: max error {s['max_error_px']:.1f} px, "
            f"{s['lost_steps']} lost steps, {int(np.count_nonzero(tr.active_bounds))} steps on a velocity bound, "
            f"largest |velocity|/v_max {np.nanmax(np.abs(tr.joint_velocity / tr.v_max)):.3f}."
        )
    fig = plotting.plot_error(
        list(sat.values()),
        labels=list(CONTROLLERS.values()),
        title=f"Pixel error [px], {seq}, {pts} points, ΔT = {dt_ms} ms, τ = {TAU * 1e3:g} ms",
    )
    _save(fig, out, f"error_{seq}_{pts}pt_{dt_ms}ms", written)
    _, camera = pa10_models()
    fig = plotting.plot_image_paths(
        list(sat.values()),
        width=camera.width,
        height=camera.height,
        labels=list(CONTROLLERS.values()),
        title=f"Image-plane paths [px], {seq}, {pts} points, ΔT = {dt_ms} ms",
    )
    _save(fig, out, f"image_paths_{seq}_{pts}pt_{dt_ms}ms", written)

    # Error over time at the report's periods.
    for seq, periods in REPORT_ERROR_DT_MS.items():
        runs = [(d, c, run(seq, 3, d, c)) for d in periods for c in CONTROLLERS]
        fig = plotting.plot_error(
            [tr for _, _, tr in runs],
            labels=[f"{CONTROLLERS[c]}, ΔT = {d} ms" for d, c, _ in runs],
            title=f"Pixel error [px] over time, {seq}, 3 points, τ = {TAU * 1e3:g} ms",
        )
        _save(fig, out, f"error_{seq}_3pt", written)

    # The loop analysis against the simulation: slow, 1 point, ΔT = 1 s, exact depth.
    for gain in (1.0, 0.5):
        tr = run("slow", 1, 1000, "qp-daqp", depth="true", gain=gain)
        w = marker_image_motion(tr, "slow", 1)
        pred = analysis.predicted_tracking_error(w, gain, tr.dt)
        e = tr.target[0] - tr.pixels[:, 0]
        diff = np.abs(e - pred.e).max(axis=1)
        notes.append(
            f"slow, 1 point, ΔT = 1 s, depth 'true', λ = {gain:g}: the simulated error (u, v) differs from "
            f"python-control's prediction by at most {diff[1:].max():.3f} px after step 0 and "
            f"{diff[5:].max():.4f} px from step 5 on (the linearisation error of the 52 px start jump "
            f"decays); |e| after step 5 is at most {np.abs(e[5:]).max():.2f} px."
        )
        fig = plotting.plot_prediction(
            tr, pred, title=f"Slow, 1 point, ΔT = 1 s, depth true, λ = {gain:g}: simulation vs loop analysis"
        )
        _save(fig, out, f"prediction_slow_1pt_gain{gain:g}", written)

    # The 2016 group's own conventions where they differ from the course text: per-joint clipping,
    # the points on the MarkerTexture frame, the summed error; against its published tables.
    texture = {
        (seq, pts, d): run(seq, marker_points(pts, frame="texture"), d, "pinv-2016").summary()  # type: ignore[arg-type]
        for seq in SEQUENCES
        for pts in POINT_SETS
        for d in TABLE_DT_MS
    }
    (out / "summary.md").write_text(summary_markdown(records, notes, texture), encoding="utf-8")
    written.append(out / "summary.md")
    print(f"wrote {len(written)} files to {out} in {time.perf_counter() - t_start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
