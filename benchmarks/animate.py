"""Animate servo runs: the camera's view as it servos beside the arm, written as GIF (or MP4).

    python -m benchmarks.animate --sequence medium --controller pinv-scale,qp-daqp --out run.gif

Each controller (`benchmarks.common.get_controller`: its solver and limits) runs the same sequence
with the 2016 loop settings (depth 0.5 m, gain 1, τ = 0, projected points), and
`qpservo.animation.animate_run` (also `qpservo.plotting.animate_run`) draws one row a controller:
the rendered camera view with the targets, trails and image border, and the arm as a stick figure
with the marker. The defaults (medium, 3 points, ΔT = 10 ms) are where the 2016 baseline loses the
marker and the QP holds it. A 167-step run of two controllers takes about 15 s, with a progress bar
on stderr.

The documentation's animations::

    python -m benchmarks.animate --sequence medium --dt 0.010 --out docs/figures/animations/medium_3pt_10ms.gif
    python -m benchmarks.animate --sequence fast --dt 0.020 --out docs/figures/animations/fast_3pt_20ms.gif

(``python docs/make_figures.py --only animations`` runs both.)

Uses only qpservo's public API.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from benchmarks.common import all_controller_names, get_controller, robot_models
from qpservo.sequences import SEQUENCE_NAMES
from qpservo.sim import simulate
from qpservo.trace import Trace

#: The 2016 loop settings.
DEPTH = 0.5
TAU = 0.0
GAIN = 1.0


def run(robot_name: str, sequence: str, points: int, dt: float, controller: str, max_steps: int | None) -> Trace:
    """One servo run of a named controller with the 2016 loop settings."""
    robot, camera = robot_models(robot_name)
    c = get_controller(controller)
    seq: Any = sequence
    marker_start: Any = None
    if robot_name == "panda":
        from qpservo.models import PANDA_MARKER_START, panda_marker_poses

        seq, marker_start = panda_marker_poses(), PANDA_MARKER_START
    return simulate(
        robot,
        camera,
        seq,
        points,
        marker_start=marker_start,
        solver=c.solver(),
        dt=dt,
        tau=TAU,
        gain=GAIN,
        **c.servo_options(DEPTH),
        max_steps=max_steps,
    )


def _controllers(text: str) -> list[str]:
    names = [t.strip() for t in text.split(",") if t.strip()]
    known = all_controller_names()
    bad = [n for n in names if n not in known]
    if not names or bad:
        raise argparse.ArgumentTypeError(f"unknown controller(s) {bad}; choose from {', '.join(known)}")
    return names


def _positive(kind: type) -> Any:
    def parse(text: str) -> Any:
        value = kind(text)
        if not value > 0:
            raise argparse.ArgumentTypeError(f"expected a number > 0, got {text}")
        return value

    return parse


def build_parser() -> argparse.ArgumentParser:
    """The command line."""
    p = argparse.ArgumentParser(
        prog="python -m benchmarks.animate",
        description="Animate servo runs (one row a controller): the camera's view and the arm, as GIF or MP4.",
    )
    p.add_argument("--robot", choices=("pa10", "panda"), default="pa10", help="the arm (default pa10)")
    p.add_argument(
        "--sequence",
        choices=SEQUENCE_NAMES,
        default="medium",
        help="marker sequence (default medium; ignored with --robot panda, which has its own)",
    )
    p.add_argument(
        "--controller",
        type=_controllers,
        default=["pinv-scale", "qp-daqp"],
        help="comma list of controllers, one row each (default pinv-scale,qp-daqp: the 2016 baseline and the QP)",
    )
    p.add_argument("--points", type=int, choices=(1, 3, 4), default=3, help="tracked points (default 3)")
    p.add_argument("--dt", type=_positive(float), default=0.010, help="control period [s] (default 0.010)")
    p.add_argument("--max-steps", type=_positive(int), default=None, help="stop after this many steps")
    p.add_argument("--out", type=Path, required=True, help="output file, .gif (or .mp4 where ffmpeg is installed)")
    p.add_argument("--mp4", action="store_true", help="also write an MP4 next to the GIF, if ffmpeg is installed")
    p.add_argument("--fps", type=_positive(float), default=12.0, help="frames per second (default 12)")
    p.add_argument("--stride", type=_positive(int), default=1, help="draw every n-th step (default 1)")
    p.add_argument("--trail", type=_positive(int), default=None, help="trail length [steps] (default: all)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the controllers and write the animation; returns the exit status."""
    from matplotlib import animation

    from qpservo.animation import animate_run

    args = build_parser().parse_args(argv)
    t0 = time.perf_counter()
    traces = [run(args.robot, args.sequence, args.points, args.dt, c, args.max_steps) for c in args.controller]
    t_sim = time.perf_counter() - t0
    robot, camera = robot_models(args.robot)
    poses: Any = None
    if args.robot == "panda":
        from qpservo.models import panda_marker_poses

        poses = panda_marker_poses()
    labels = []
    for name, tr in zip(args.controller, traces, strict=True):
        s = tr.summary()
        lost = f", lost {s['lost_steps']} steps" if s["lost_steps"] else ""
        labels.append(f"{name} (max {s['max_error_after_start_px']:.0f} px{lost})")
    sequence = "panda" if args.robot == "panda" else args.sequence
    title = (
        f"{args.robot.upper() if args.robot == 'pa10' else 'Panda'}, {sequence} sequence, {args.points} points, "
        f"ΔT = {args.dt * 1e3:g} ms: the camera's view (+ targets) and the arm"
    )
    outputs = [args.out]
    if args.mp4 and args.out.suffix.lower() != ".mp4":
        if animation.writers.is_available("ffmpeg"):
            outputs.append(args.out.with_suffix(".mp4"))
        else:
            print("ffmpeg is not installed: no MP4 written", file=sys.stderr)
    for out in outputs:
        t1 = time.perf_counter()
        animate_run(
            traces,
            robot,
            camera,
            poses,
            path=out,
            labels=labels,
            title=title,
            fps=args.fps,
            stride=args.stride,
            trail=args.trail,
            progress=not args.quiet,
        )
        print(
            f"wrote {out} ({out.stat().st_size / 1e6:.2f} MB, {traces[0].steps} steps) in "
            f"{time.perf_counter() - t1:.1f} s (+ {t_sim:.1f} s simulation)"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
