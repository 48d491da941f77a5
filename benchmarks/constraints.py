"""The constraints a real arm and camera impose, each in the scenario where it matters.

    python -m benchmarks.constraints [--out docs/figures/constraints] [--markdown docs/results/constraints.md]

1. *Braking before a joint limit.* The marker sinks 0.6 m (over 1.8 s, then stays): tracking it drives
   the PA10's joint 4 into its upper limit. With the workcell's acceleration limits, the plain
   position box lets the joint arrive too fast to stop; the viability (braking) bound stops it at the
   limit; joint-limit dampers slow it smoothly before.
2. *The field of view.* A still marker whose target pixels lie near the right border, the arm
   starting at Home: with accelerations bounded, the greedy QP overshoots and the points leave the
   image; the braking field-of-view rows keep them in. The acceleration-aware baseline runs with the
   field of view's rows too, which it ignores: the trace counts the steps that break them.
3. *What the acceleration limits cost.* Max and RMS pixel error after step 0 of the 2016 controllers
   and their acceleration-limited versions on the three sequences, 1 and 3 points, at five ΔT.

Every run is `qpservo.simulate` of the built-in PA10 (τ = 0, depth 0.5 m); figures and tables are
written from the traces.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import FOV_MARGIN, environment, get_controller, pa10_models
from qpservo import Trace, simulate
from qpservo.limits import AccelerationLimit, FieldOfView, JointDamper, Limit, PositionLimit, VelocityLimit
from qpservo.sequences import MARKER_START, SEQUENCE_NAMES
from qpservo.solvers import QP

#: The scenarios' control period [s].
DT = 0.01
#: The joint the braking scenario drives into its limit (0-based: joint 4).
BRAKING_JOINT = 3
#: The field-of-view scenario's target: the start pixels shifted right by this [px].
FOV_SHIFT = 350.0
#: ΔT columns of the cost table [s].
COST_DT = (1.0, 0.05, 0.02, 0.01, 0.005)
#: Controller pairs of the cost table: without and with acceleration limits.
COST_PAIRS = (("pinv-scale", "pinv-scale-acc"), ("qp-daqp", "qp-daqp-acc"))


def braking_sequence(steps: int = 300, drop: float = 0.6) -> np.ndarray:
    """``(steps, 4, 4)`` marker poses: from the workcell's start, down by ``drop`` [m] over 60 % of the steps."""
    poses = np.repeat(MARKER_START[None], steps, axis=0).copy()
    s = np.minimum(np.arange(steps) / (0.6 * steps), 1.0)
    poses[:, 2, 3] -= s * drop
    return poses


def braking_runs() -> dict[str, Trace]:
    """The braking scenario with four limit sets (velocity only; acceleration with the plain position
    box; with braking; with braking and dampers)."""
    robot, camera = pa10_models()
    poses = braking_sequence()
    sets: dict[str, tuple[Limit, ...]] = {
        "no acceleration limit": (VelocityLimit(), PositionLimit()),
        "acceleration, plain position box": (VelocityLimit(), PositionLimit(), AccelerationLimit()),
        "acceleration, braking": (VelocityLimit(), PositionLimit(braking=True), AccelerationLimit()),
        "acceleration, braking, dampers": (
            VelocityLimit(),
            PositionLimit(braking=True),
            AccelerationLimit(),
            JointDamper(influence=0.4, safety=0.02, gain=0.6),
        ),
    }
    return {name: simulate(robot, camera, poses, 3, solver=QP("daqp"), dt=DT, limits=lim) for name, lim in sets.items()}


def fov_runs() -> tuple[dict[str, Trace], np.ndarray]:
    """The field-of-view scenario: a still marker, a target near the right border, 1.5 s."""
    robot, camera = pa10_models()
    start = simulate(robot, camera, MARKER_START, 3, solver=QP("daqp"), dt=DT, max_steps=1).target
    target = start + np.array([FOV_SHIFT, 0.0])
    runs = {}
    for name in ("pinv-scale-acc", "qp-daqp-acc", "qp-daqp-acc-fov"):
        c = get_controller(name)
        limits = c.limits
        if name == "pinv-scale-acc":
            # The baseline ignores rows: given the field of view's, the trace counts what it breaks.
            limits = (*limits, FieldOfView(margin=FOV_MARGIN, braking=True))
            name = f"{name} (+ field-of-view rows, ignored)"
        runs[name] = simulate(
            robot, camera, MARKER_START, 3, solver=c.solver(), dt=DT, limits=limits, target=target, max_steps=150
        )
    return runs, target


def cost_records() -> list[dict[str, Any]]:
    """Max and RMS error after step 0 of each controller pair on every sequence, point set and ΔT."""
    robot, camera = pa10_models()
    out = []
    for seq in SEQUENCE_NAMES:
        for points in (1, 3):
            for dt in COST_DT:
                for pair in COST_PAIRS:
                    for name in pair:
                        c = get_controller(name)
                        s = simulate(
                            robot, camera, seq, points, solver=c.solver(), dt=dt, limits=c.limits, terms=c.terms
                        ).summary()
                        out.append({"sequence": seq, "points": points, "dt": dt, "controller": name, **s})
    return out


def _overshoot(trace: Trace, joint: int) -> float:
    """How far the joint went beyond its limits [rad] (0 if never)."""
    q = trace.q[:, joint]
    return float(max(np.max(q - trace.q_max[joint]), np.max(trace.q_min[joint] - q), 0.0))


def braking_table(runs: dict[str, Trace]) -> list[str]:
    lines = [
        "| limits | beyond joint 4's limit [rad] | position viol. | accel. viol. | max Δv/(a ΔT) | relaxed steps |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for name, t in runs.items():
        s = t.summary()
        relaxed = int(np.count_nonzero(t.status == "relaxed"))
        lines.append(
            f"| {name} | {_overshoot(t, BRAKING_JOINT):.4f} | {s['position_violations']} | "
            f"{s['acceleration_violations']} | {s['max_acceleration_ratio']:.2f} | {relaxed} |"
        )
    return lines


def fov_table(runs: dict[str, Trace]) -> list[str]:
    lines = [
        "| controller | lost steps | steps breaking the field-of-view rows | largest slack [px] | max u seen [px] | "
        "final error [px] |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for name, t in runs.items():
        final = t.step_error[-1]
        with_rows = any(text.startswith("FieldOfView(") for text in t.params.get("limits", ()))
        rows = str(t.summary()["row_violations"]) if with_rows else "-"
        lines.append(
            f"| {name} | {int(t.lost.sum())} | {rows} | {float(t.slack.max()):.1f} | "
            f"{float(np.nanmax(t.pixels[..., 0])):.1f} | {'lost' if np.isnan(final) else f'{final:.2f}'} |"
        )
    return lines


def cost_table(records: list[dict[str, Any]]) -> list[str]:
    head = "| sequence | points | ΔT [ms] | " + " | ".join(f"{a} / {b}" for a, b in COST_PAIRS) + " |"
    lines = [
        "Max / RMS pixel error after step 0 [px] (lost steps in brackets), without / with the acceleration limits:",
        "",
        head,
        "|---|---:|---:|" + "---|" * len(COST_PAIRS),
    ]

    def cell(r: dict[str, Any]) -> str:
        lost = f" ({r['lost_steps']})" if r["lost_steps"] else ""
        return f"{r['max_error_after_start_px']:.1f} / {r['rms_error_after_start_px']:.1f}{lost}"

    for seq in SEQUENCE_NAMES:
        for points in (1, 3):
            for dt in COST_DT:
                mine = {
                    r["controller"]: r for r in records if (r["sequence"], r["points"], r["dt"]) == (seq, points, dt)
                }
                cells = [f"{cell(mine[a])} → {cell(mine[b])}" for a, b in COST_PAIRS]
                lines.append(f"| {seq} | {points} | {dt * 1000:g} | " + " | ".join(cells) + " |")
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.constraints", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=None, help="write the figures to this folder")
    parser.add_argument("--markdown", type=Path, default=None, help="write the tables as Markdown here")
    parser.add_argument("--no-cost", action="store_true", help="skip the cost table (the longest part)")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    braking = braking_runs()
    fov, _ = fov_runs()
    records = [] if args.no_cost else cost_records()
    env = environment()
    lines = [
        f"qpservo {env['qpservo']}, commit {env['commit']}; PA10, τ = 0, depth 0.5 m, ΔT = {DT * 1e3:g} ms for the "
        "scenarios.",
        "",
        "#### Braking before a joint limit",
        "",
        *braking_table(braking),
        "",
        "#### The field of view",
        "",
        *fov_table(fov),
        "",
    ]
    if records:
        lines += ["#### What the acceleration limits cost", "", *cost_table(records), ""]
    text = "\n".join(lines)
    print(text)
    if args.markdown:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(text + "\n")
    if args.out:
        from qpservo.plotting import plot_image_paths, plot_joint_motion

        _, camera = pa10_models()
        plot_joint_motion(
            list(braking.values()),
            BRAKING_JOINT,
            labels=list(braking),
            title="Joint 4 driven into its limit (ΔT = 10 ms): position, velocity, acceleration",
            path=args.out / "braking_joint4.png",
        )
        plot_image_paths(
            list(fov.values()),
            width=camera.width,
            height=camera.height,
            labels=list(fov),
            title=f"A target {FOV_SHIFT:g} px right of the start, accelerations bounded (ΔT = 10 ms)",
            path=args.out / "fov_image_paths.png",
        )
    print(f"done in {time.perf_counter() - t0:.1f} s", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
