"""Cost of one whole control step per controller, on the same recorded problems.

    python -m benchmarks.step_timing [--repeat 5] [--sequence medium] [--dt 0.01] [--json PATH]

A baseline run of the PA10 tracking 3 points records its configurations and marker poses, and the
points' pixels are projected from them; then for each controller, each recorded step is timed
whole: kinematics and camera Jacobian, Z, bounds and the solve (``ImageServo.step``). Medians and
p99 in µs, and the ratio to the baseline measured in the same run. Optionally (``--pink``),
pink's ``solve_ik`` on a comparable differential-IK step with the same backend and limits.
"""

from __future__ import annotations

import argparse
import json
import time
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


def time_controller(
    name: str, qs: np.ndarray, poses: np.ndarray, target: np.ndarray, points: np.ndarray, *, dt: float, repeat: int
) -> np.ndarray:
    """Wall time [s] of each whole control step, ``repeat`` passes over the recorded problems."""
    robot, camera = pa10(), pa10_camera()
    servo = ImageServo(robot, camera, make_controller(name), target=target, depth=0.5)
    # The measurement (here the exact projection) is not part of the control step: do it first.
    pixels = []
    for q, pose in zip(qs, poses, strict=True):
        world = points @ pose[:3, :3].T + pose[:3, 3]
        pixels.append(camera.project(points_in_camera(robot.camera_pose(q), world))[0])
    out = np.empty(repeat * qs.shape[0])
    i = 0
    perf = time.perf_counter
    for _ in range(repeat):
        servo.reset()
        for q, uv in zip(qs, pixels, strict=True):
            t0 = perf()
            _, _, J = robot.camera_kinematics(q)
            servo.step(q, uv, dt=dt, jacobian=J)
            out[i] = perf() - t0
            i += 1
    return out


def time_pink(qs: np.ndarray, *, dt: float, repeat: int, backend: str = "daqp") -> np.ndarray | None:
    """Wall time [s] of pink's ``solve_ik`` for a camera-frame task with velocity and configuration limits."""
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
    limits = [ConfigurationLimit(model), VelocityLimit(model)]
    out = np.empty(repeat * qs.shape[0])
    i = 0
    perf = time.perf_counter
    for _ in range(repeat):
        for q in qs:
            t0 = perf()
            configuration = pink.Configuration(model, data, q)
            if i == 0:
                target = configuration.get_transform_frame_to_world(robot.camera_frame)
                task.set_target(target)
            pink.solve_ik(configuration, [task], dt, solver=backend, limits=limits, safety_break=False)
            out[i] = perf() - t0
            i += 1
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.step_timing", description=__doc__.split("\n\n")[0])
    parser.add_argument("--sequence", default="medium", help="sequence the problems are recorded on (default medium)")
    parser.add_argument("--points", type=int, default=3, help="tracked points (default 3)")
    parser.add_argument("--dt", type=float, default=0.01, help="control period [s] (default 0.01: bounds bind)")
    parser.add_argument("--repeat", type=int, default=5, help="passes over the recorded problems (default 5)")
    parser.add_argument("--controllers", default=None, help="comma list (default: all known)")
    parser.add_argument("--pink", action="store_true", help="also time pink's solve_ik (needs the bench extra)")
    parser.add_argument("--json", type=Path, default=None, help="write the table as JSON here")
    parser.add_argument("--markdown", type=Path, default=None, help="write the table as Markdown here")
    args = parser.parse_args(argv)
    names = args.controllers.split(",") if args.controllers else controller_names()
    if BASELINE not in names:
        names = [BASELINE, *names]
    qs, poses, target = record_problems(args.sequence, args.points, args.dt)
    points = marker_points(args.points)
    times: dict[str, np.ndarray] = {}
    for name in names:
        time_controller(name, qs[:20], poses[:20], target, points, dt=args.dt, repeat=1)  # warm up
        times[name] = time_controller(name, qs, poses, target, points, dt=args.dt, repeat=args.repeat)
    if args.pink:
        pink_times = time_pink(qs, dt=args.dt, repeat=args.repeat)
        if pink_times is not None:
            times["pink-daqp (solve_ik)"] = pink_times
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
        f"{args.sequence} sequence, ΔT = {args.dt * 1000:g} ms, {qs.shape[0]} recorded problems × {args.repeat}; "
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
