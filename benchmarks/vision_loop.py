"""The 2016 report's part-2 experiments: marker detection in the servo loop.

    python -m benchmarks.vision_loop --out DIR [--quick]

Slow and medium at ΔT = 50 and 35 ms, fast at 100 and 35 ms; the 2016 baseline (pseudo-inverse,
scaled) and the QP (daqp); τ either the measured time of the step (detection + control, as in
2016) or modelled at 25 ms (the 2016 detection time). The loop tracks Marker1's four circle
centres found by `qpservo.vision.detect_marker1` on rendered views. Writes a table (Markdown and
CSV) of max and RMS error per run, and error-over-time figures.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import environment, make_controller
from qpservo import Trace, pa10, pa10_camera, simulate
from qpservo.plotting import plot_error
from qpservo.vision import marker1_circle_centres
from qpservo.vision.loop import VisionMeasurement

EXPERIMENTS: tuple[tuple[str, float], ...] = (
    ("slow", 0.050),
    ("slow", 0.035),
    ("medium", 0.050),
    ("medium", 0.035),
    ("fast", 0.100),
    ("fast", 0.035),
)
CONTROLLERS = ("pinv-scale", "qp-daqp")
TAUS: tuple[float | str, ...] = ("measured", 0.025)


def run(sequence: str, dt: float, controller: str, tau: float | str, *, max_steps: int | None) -> tuple[Trace, float]:
    """One vision-in-the-loop run; returns the trace and the median detection time [s]."""
    robot, camera = pa10(), pa10_camera()
    source = VisionMeasurement(camera, policy="predict")
    trace = simulate(
        robot,
        camera,
        sequence,
        marker1_circle_centres(),
        solver=make_controller(controller),
        dt=dt,
        tau=tau,
        measurement=source,
        max_steps=max_steps,
    )
    return trace, float(np.median(source.detection_times))


def _tau_text(tau: float | str) -> str:
    """τ as the tables and titles print it: ``"measured"``, or milliseconds with the unit."""
    return tau if isinstance(tau, str) else f"{tau * 1000:g} ms"


def markdown_tables(rows: list[dict[str, Any]]) -> str:
    """The results as two Markdown tables of at most 7 columns (no horizontal scroll on the site).

    Parameters
    ----------
    rows
        One dict a run, with the keys of ``table.csv``.

    Returns
    -------
    str
        The tracking table (errors, lost steps), a blank line, then the limits-and-timing table.
    """

    def label(r: dict[str, Any]) -> str:
        return f"| {r['sequence']}, {float(r['dt_ms']):g} ms, τ {r['tau']} | {r['controller']} |"

    track = ["| run | controller | max error [px] | RMS error [px] | lost steps |", "|---|---|---:|---:|---:|"]
    track += [
        f"{label(r)} {float(r['max_error_px']):.2f} | {float(r['rms_error_px']):.2f} | {r['lost_steps']} |"
        for r in rows
    ]
    cost = [
        "| run | controller | vel. viol. | pos. viol. | τ median [ms] | detection median [ms] |",
        "|---|---|---:|---:|---:|---:|",
    ]
    cost += [
        f"{label(r)} {r['velocity_violations']} | {r['position_violations']} | "
        f"{float(r['tau_median_ms']):.2f} | {float(r['detection_median_ms']):.2f} |"
        for r in rows
    ]
    return "\n".join(track) + "\n\n" + "\n".join(cost)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.vision_loop", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=None, help="write table.md, table.csv and figures here")
    parser.add_argument("--quick", action="store_true", help="first 60 steps of each run")
    args = parser.parse_args(argv)
    rows: list[dict[str, Any]] = []
    traces: dict[tuple[str, float, float | str], list[Trace]] = {}
    for sequence, dt in EXPERIMENTS:
        for tau in TAUS:
            for controller in CONTROLLERS:
                trace, detect = run(sequence, dt, controller, tau, max_steps=60 if args.quick else None)
                s = trace.summary()
                rows.append(
                    {
                        "sequence": sequence,
                        "dt_ms": dt * 1000,
                        "tau": _tau_text(tau),
                        "controller": controller,
                        "max_error_px": s["max_error_after_start_px"],
                        "rms_error_px": s["rms_error_px"],
                        "lost_steps": s["lost_steps"],
                        "velocity_violations": s["velocity_violations"],
                        "position_violations": s["position_violations"],
                        "tau_median_ms": float(np.median(trace.tau)) * 1000,
                        "detection_median_ms": detect * 1000,
                    }
                )
                traces.setdefault((sequence, dt, tau), []).append(trace)
                print(f"{sequence} {dt * 1000:g} ms τ={tau} {controller}: done", file=sys.stderr)
    table = markdown_tables(rows)
    print(table)
    if args.out is not None:
        out: Path = args.out
        out.mkdir(parents=True, exist_ok=True)
        env = environment()
        (out / "table.md").write_text(
            f"Max error excludes step 0 (the jump to the first line). qpservo {env['qpservo']}, "
            f"commit {env['commit']}, {env['machine']['platform']}, {env['machine']['cpus']} CPUs.\n\n{table}\n"
        )
        with (out / "table.csv").open("w", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows(rows)
        (out / "meta.json").write_text(json.dumps(env, indent=2))
        for (sequence, dt, tau), pair in traces.items():
            tau_name = tau if isinstance(tau, str) else f"{tau * 1000:g}ms"
            plot_error(
                pair,
                labels=list(CONTROLLERS),
                title=f"{sequence}, vision in the loop, ΔT = {dt * 1000:g} ms, τ = {_tau_text(tau)}",
                path=out / f"error_{sequence}_{dt * 1000:g}ms_tau-{tau_name}.png",
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
