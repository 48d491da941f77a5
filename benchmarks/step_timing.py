"""Cost of one whole control step per controller, on the same recorded problems.

    python -m benchmarks.step_timing [--repeat 5] [--sequence medium] [--dt 0.01] [--json PATH]

A baseline run of the PA10 tracking 3 points records its configurations and marker poses, and the
points' pixels are projected from them; then each recorded step is timed whole for every controller
(kinematics and camera Jacobian, Z, bounds and the solve: ``ImageServo.step``), in rounds: each
round runs every controller over all problems in turn, so machine noise falls on all alike. Medians and
p99 in µs, and the ratio to the baseline measured in the same run. Optionally (``--pink``),
pink's ``solve_ik`` on a comparable differential-IK step with the same backend and limits.
"""

from __future__ import annotations

import argparse
import gc
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.common import BASELINE, controller_names, environment, make_controller
from qpservo.controller import ImageServo
from qpservo.models import pa10, pa10_camera
from qpservo.sequences import load_sequence, marker_points
from qpservo.sim import simulate
from qpservo.task import points_in_camera


def record_problems(sequence: str, points: int, dt: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Configurations ``(K, n)``, marker poses ``(K, 4, 4)`` and target ``(N, 2)`` of a baseline run."""
    robot, camera = pa10(), pa10_camera()
    trace = simulate(robot, camera, sequence, points, solver=make_controller(BASELINE), dt=dt)
    poses = load_sequence(sequence)
    q_before = np.vstack((trace.q0[None, :], trace.q[:-1]))
    keep = ~trace.lost
    return q_before[keep], poses[: trace.steps][keep], trace.target


StepFn = Callable[[int], object]


def controller_step(
    name: str, qs: np.ndarray, poses: np.ndarray, target: np.ndarray, points: np.ndarray, *, dt: float
) -> tuple[Callable[[], None], StepFn]:
    """``(reset, step)`` for a controller: ``step(i)`` runs one whole control step on problem ``i``."""
    robot, camera = pa10(), pa10_camera()
    servo = ImageServo(robot, camera, make_controller(name), target=target, depth=0.5)
    # The measurement (here the exact projection) is not part of the control step: do it first.
    pixels = []
    for q, pose in zip(qs, poses, strict=True):
        world = points @ pose[:3, :3].T + pose[:3, 3]
        pixels.append(camera.project(points_in_camera(robot.camera_pose(q), world))[0])
    kinematics = robot.camera_kinematics
    step = servo.step

    def one(i: int) -> object:
        q = qs[i]
        _, _, J = kinematics(q)
        return step(q, pixels[i], dt=dt, jacobian=J)

    return servo.reset, one


def pink_step(qs: np.ndarray, *, dt: float, backend: str = "daqp") -> tuple[Callable[[], None], StepFn] | None:
    """``(reset, step)`` for pink's ``solve_ik`` on a camera-frame task with velocity and configuration limits."""
    try:
        import pink
        from pink.limits import ConfigurationLimit, VelocityLimit
        from pink.tasks import FrameTask
    except ImportError:
        return None
    robot = pa10()
    model = robot.model
    data = model.createData()
    task = FrameTask(robot.camera_frame, position_cost=1.0, orientation_cost=1.0)
    task.set_target(pink.Configuration(model, data, qs[0]).get_transform_frame_to_world(robot.camera_frame))
    limits = [ConfigurationLimit(model), VelocityLimit(model)]

    def one(i: int) -> object:
        configuration = pink.Configuration(model, data, qs[i])
        return pink.solve_ik(configuration, [task], dt, solver=backend, limits=limits, safety_break=False)

    return (lambda: None), one


def time_in_rounds(
    steps: dict[str, tuple[Callable[[], None], StepFn]], count: int, repeat: int
) -> dict[str, np.ndarray]:
    """Wall time [s] of every step of every controller, in ``repeat`` rounds.

    In each round every controller runs over all the problems in turn (caches warm, as in a real
    loop that runs one controller); spreading the rounds over time lets machine noise (other
    processes, frequency changes) fall on all controllers alike, so their ratios are robust.
    """
    out = {name: np.empty(repeat * count) for name in steps}
    perf = time.perf_counter
    for r in range(repeat):
        for name, (reset, one) in steps.items():
            reset()
            times = out[name]
            base = r * count
            for i in range(count):
                t0 = perf()
                one(i)
                times[base + i] = perf() - t0
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.step_timing", description=__doc__.split("\n\n")[0])
    parser.add_argument("--sequence", default="medium", help="sequence the problems are recorded on (default medium)")
    parser.add_argument("--points", type=int, default=3, help="tracked points (default 3)")
    parser.add_argument("--dt", type=float, default=0.01, help="control period [s] (default 0.01: bounds bind)")
    parser.add_argument("--repeat", type=int, default=5, help="passes over the recorded problems (default 5)")
    parser.add_argument("--controllers", default=None, help="comma list (default: all known)")
    parser.add_argument("--pink", action="store_true", help="also time pink's solve_ik (needs the bench extra)")
    parser.add_argument(
        "--gc",
        choices=("on", "freeze"),
        default="on",
        help="Python's garbage collector as is (on, default) or frozen after setup (freeze), as a real-time loop would",
    )
    parser.add_argument("--json", type=Path, default=None, help="write the table as JSON here")
    parser.add_argument("--markdown", type=Path, default=None, help="write the table as Markdown here")
    args = parser.parse_args(argv)
    if not (np.isfinite(args.dt) and args.dt > 0):
        parser.error(f"argument --dt: expected a control period > 0 s, got {args.dt}")
    if args.points not in (1, 3, 4):
        parser.error(f"argument --points: expected 1, 3 or 4, got {args.points}")
    if args.repeat < 1:
        parser.error(f"argument --repeat: expected at least 1, got {args.repeat}")
    names = args.controllers.split(",") if args.controllers else controller_names()
    if BASELINE not in names:
        names = [BASELINE, *names]
    qs, poses, target = record_problems(args.sequence, args.points, args.dt)
    points = marker_points(args.points)
    steps = {name: controller_step(name, qs, poses, target, points, dt=args.dt) for name in names}
    if args.pink:
        pink = pink_step(qs, dt=args.dt)
        if pink is not None:
            steps["pink-daqp (solve_ik)"] = pink
    time_in_rounds(steps, min(20, qs.shape[0]), 1)  # warm up
    if args.gc == "freeze":
        gc.collect()
        gc.freeze()
    times = time_in_rounds(steps, qs.shape[0], args.repeat)
    base = float(np.median(times[BASELINE]))
    rows: list[dict[str, Any]] = []
    for name, t in times.items():
        med = float(np.median(t))
        rows.append(
            {
                "controller": name,
                "median_us": med * 1e6,
                "p99_us": float(np.percentile(t, 99)) * 1e6,
                "ratio_to_baseline": med / base,
                "samples": int(t.size),
            }
        )
    env = environment()
    lines = [
        f"One whole control step (kinematics, camera Jacobian, Z, bounds, solve), {args.points} points, "
        f"{args.sequence} sequence, ΔT = {args.dt * 1000:g} ms, {qs.shape[0]} recorded problems × {args.repeat}, "
        f"garbage collector {args.gc}; "
        f"qpservo {env['qpservo']}, commit {env['commit']}, Python {env['python']}, "
        f"{env['machine']['platform']}, {env['machine']['cpus']} CPUs.",
        "",
        f"| controller | median [µs] | p99 [µs] | ratio to {BASELINE} |",
        "|---|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(f"| {r['controller']} | {r['median_us']:.1f} | {r['p99_us']:.1f} | {r['ratio_to_baseline']:.2f} |")
    print("\n".join(lines))
    if args.json:
        args.json.write_text(json.dumps({"environment": env, "rows": rows}, indent=2))
    if args.markdown:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
