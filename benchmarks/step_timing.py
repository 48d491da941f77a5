"""Cost of one whole control step per controller, on the same recorded problems.

    python -m benchmarks.step_timing [--repeat 10] [--pink] [--breakdown] [--rows K] [--gc freeze]

A baseline run of the PA10 tracking 3 points (medium sequence, ΔT = 10 ms: the velocity bounds
bind) records its configurations, velocities and marker poses, and the points' pixels are projected
from them; then each recorded period is timed whole for every controller: ``ImageServo.step``, which
computes the camera Jacobian, ``Z``, the limits' bounds and rows, the terms, and solves. Controllers
run in rounds (each round runs every controller over all problems in turn), so machine noise falls on
all alike; medians and p99 in µs, and the ratio to the baseline measured in the same run.

``--breakdown`` times the parts of a step on the same problems (kinematics, Z and the error, limits
and terms, the solve; bookkeeping is the rest); for a predictive servo, the planner's build of its
condensed QP and its backend, inside the whole step (the rest is everything else). ``--rows K``
adds K hard field-of-view rows (the points kept inside the image) to every servo, to show what
general rows cost. ``--pink`` adds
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

from benchmarks.common import BASELINE, controller_names, environment, get_controller
from qpservo import ImageServo, pa10, pa10_camera, simulate
from qpservo.limits import Constraint, FieldOfView, Limit, StepContext, bounds_from_limits
from qpservo.measurement import marker_points_in_camera
from qpservo.sequences import load_sequence, marker_points
from qpservo.solvers import PseudoInverse
from qpservo.task import task_matrix

PARTS = ("kinematics", "Z", "limits", "solve", "bookkeeping")


class FieldOfViewRows(Limit):
    """The first ``k`` rows of a hard field of view (margin 0): ``k`` general rows, usually inactive."""

    name = "rows"
    needs_image = True
    trusted = True

    def __init__(self, k: int) -> None:
        self.k = k
        self._fov = FieldOfView(margin=0.0, soft=False)

    def check(self, robot: Any, camera: Any) -> None:
        self._fov.check(robot, camera)

    def compute(self, context: StepContext) -> Constraint:
        rows = self._fov.compute(context).rows
        assert rows is not None
        return Constraint(rows=rows._replace(G=rows.G[: self.k], h=rows.h[: self.k]))


def record_problems(sequence: str, points: int, dt: float) -> dict[str, np.ndarray]:
    """Configurations, previous velocities, marker poses, pixels and target of a baseline run."""
    robot, camera = pa10(), pa10_camera()
    trace = simulate(robot, camera, sequence, points, solver=PseudoInverse("scale"), dt=dt)
    poses = load_sequence(sequence)[: trace.steps]
    q_before = np.vstack((trace.q0[None, :], trace.q[:-1]))
    v_before = np.vstack((np.zeros((1, robot.n)), trace.joint_velocity[:-1]))
    keep = ~trace.lost
    pts = marker_points(points)
    pixels = np.array(
        [
            camera.project(marker_points_in_camera(robot.camera_pose(q), P, pts))[0]
            for q, P in zip(q_before[keep], poses[keep], strict=True)
        ]
    )
    return {"q": q_before[keep], "v": v_before[keep], "pixels": pixels, "target": trace.target}


StepFn = Callable[[int], Any]


def make_servo(name: str, problems: dict[str, np.ndarray], rows: int) -> ImageServo:
    """The servo of a controller, with ``rows`` extra field-of-view rows."""
    robot, camera = pa10(), pa10_camera()
    c = get_controller(name)
    options = c.servo_options(0.5)
    if rows:
        options["limits"] = (*c.limits, FieldOfViewRows(rows))
    return ImageServo(robot, camera, c.solver(), target=problems["target"], **options)


def servo_step(servo: ImageServo, problems: dict[str, np.ndarray], *, dt: float) -> tuple[Callable[[], None], StepFn]:
    """``(reset, step)``: ``step(i)`` runs one whole control step on problem ``i``."""
    qs, vs, pixels = list(problems["q"]), list(problems["v"]), list(problems["pixels"])
    step = servo.step

    def one(i: int) -> Any:
        return step(qs[i], pixels[i], dt=dt, v_prev=vs[i])

    return servo.reset, one


def servo_parts(servo: ImageServo, problems: dict[str, np.ndarray], *, dt: float) -> Callable[[int], list[float]]:
    """``parts(i)``: the same step as `servo_step`, its parts timed one after the other [s]."""
    qs, vs, pixels = list(problems["q"]), list(problems["v"]), list(problems["pixels"])
    robot, camera = servo.robot, servo.camera
    target = servo.target
    intrinsics = (camera.fx, camera.fy, camera.cx, camera.cy)
    depths = np.full(servo.n_points, 0.5)
    limits, terms, solve = servo.limits, servo.terms, servo.solver.solve_trusted
    perf = time.perf_counter

    def parts(i: int) -> list[float]:
        q, uv = qs[i], pixels[i]
        t0 = perf()
        J = robot.camera_jacobian_unchecked(q)
        t1 = perf()
        Z = task_matrix(intrinsics, uv, depths, J)
        dU = (target - uv).ravel()
        t2 = perf()
        ctx = StepContext.trusted(q, vs[i], dt, 0.0, uv, depths, Z, robot, camera, target, None)
        bounds, rows, _ = bounds_from_limits(limits, ctx)
        objective = [t.compute(ctx) for t in terms]
        t3 = perf()
        solve(Z, dU, bounds, rows, objective, dt)
        t4 = perf()
        return [t1 - t0, t2 - t1, t3 - t2, t4 - t3]

    return parts


PLANNER_PARTS = ("build", "backend", "rest")


def planner_parts(servo: ImageServo, problems: dict[str, np.ndarray], *, dt: float) -> Callable[[int], list[float]]:
    """``parts(i)``: one whole step of a predictive servo [s], split into the planner's two parts.

    The step is the real ``ImageServo.step`` (with its feed-forward estimate and the warm start
    carried from the last problem); the planner's ``build_period`` (the condensed QP and its rows)
    and its backend's ``solve`` (workspace update and solve) are timed inside it by wrapping them on
    the instances, and *rest* is everything else: kinematics, ``Z``, the limits, the estimate, the
    warm start, clipping the step. Call `restore_planner` afterwards to remove the wrappers.
    """
    solver = servo.solver
    backend = solver.backend
    perf = time.perf_counter
    spent = [0.0, 0.0]

    def timed(fn: Callable[..., Any], slot: int) -> Callable[..., Any]:
        def wrapper(*args: Any, **kwargs: Any) -> Any:
            t = perf()
            try:
                return fn(*args, **kwargs)
            finally:
                spent[slot] += perf() - t

        return wrapper

    solver.build_period = timed(solver.build_period, 0)  # instance attributes shadow the methods while timing
    backend.solve = timed(backend.solve, 1)
    _, one = servo_step(servo, problems, dt=dt)

    def parts(i: int) -> list[float]:
        spent[0] = spent[1] = 0.0
        t0 = perf()
        one(i)
        total = perf() - t0
        return [spent[0], spent[1], total - spent[0] - spent[1]]

    return parts


def restore_planner(servo: ImageServo) -> None:
    """Remove the wrappers `planner_parts` put on a predictive servo's planner and backend."""
    vars(servo.solver).pop("build_period", None)
    vars(servo.solver.backend).pop("solve", None)


def pink_step(qs: np.ndarray, *, dt: float, backend: str = "daqp") -> tuple[Callable[[], None], StepFn] | None:
    """``(reset, step)`` for pink's ``solve_ik`` on a camera-frame task with velocity and configuration limits."""
    try:
        import pink
        from pink.limits import ConfigurationLimit
        from pink.limits import VelocityLimit as PinkVelocityLimit
        from pink.tasks import FrameTask
    except ImportError:
        return None
    robot = pa10()
    model = robot.model
    data = model.createData()
    task = FrameTask(robot.camera_frame, position_cost=1.0, orientation_cost=1.0)
    task.set_target(pink.Configuration(model, data, qs[0]).get_transform_frame_to_world(robot.camera_frame))
    limits = [ConfigurationLimit(model), PinkVelocityLimit(model)]

    def one(i: int) -> Any:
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


def backend_share(servo: ImageServo, problems: dict[str, np.ndarray], *, dt: float) -> float:
    """Fraction of the recorded steps on which the solver called its backend (``Step.iterations > 0``)."""
    reset, one = servo_step(servo, problems, dt=dt)
    reset()
    calls = sum(1 for i in range(problems["q"].shape[0]) if one(i).step.iterations > 0)
    return calls / problems["q"].shape[0]


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m benchmarks.step_timing", description=__doc__.split("\n\n")[0])
    parser.add_argument("--sequence", default="medium", help="sequence the problems are recorded on (default medium)")
    parser.add_argument("--points", type=int, default=3, help="tracked points (default 3)")
    parser.add_argument("--dt", type=float, default=0.01, help="control period [s] (default 0.01: bounds bind)")
    parser.add_argument("--repeat", type=int, default=10, help="passes over the recorded problems (default 10)")
    parser.add_argument("--controllers", default=None, help="comma list (default: the velocity family)")
    parser.add_argument("--pink", action="store_true", help="also time pink's solve_ik (needs the bench extra)")
    parser.add_argument("--breakdown", action="store_true", help="also time the parts of each controller's step")
    parser.add_argument("--rows", type=int, default=0, help="add K hard field-of-view rows to every servo (default 0)")
    parser.add_argument(
        "--gc",
        choices=("on", "freeze"),
        default="on",
        help="Python's garbage collector as is (on, default) or frozen after setup (freeze), as a real-time loop would",
    )
    parser.add_argument("--json", type=Path, default=None, help="write the table as JSON here")
    parser.add_argument("--markdown", type=Path, default=None, help="write the table as Markdown here")
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = _parser()
    args = parser.parse_args(argv)
    if not (np.isfinite(args.dt) and args.dt > 0):
        parser.error(f"argument --dt: expected a control period > 0 s, got {args.dt}")
    if args.points not in (1, 3, 4):
        parser.error(f"argument --points: expected 1, 3 or 4, got {args.points}")
    if args.repeat < 1:
        parser.error(f"argument --repeat: expected at least 1, got {args.repeat}")
    if not 0 <= args.rows <= 4 * args.points:
        parser.error(
            f"argument --rows: expected 0 to {4 * args.points} (the field-of-view rows of {args.points} points)"
        )
    names = args.controllers.split(",") if args.controllers else controller_names("velocity")
    try:
        for name in names:
            get_controller(name)
    except ValueError as exc:
        parser.error(f"argument --controllers: {exc}")
    if BASELINE not in names:
        names = [BASELINE, *names]
    problems = record_problems(args.sequence, args.points, args.dt)
    count = problems["q"].shape[0]
    servos = {name: make_servo(name, problems, args.rows) for name in names}
    steps = {name: servo_step(s, problems, dt=args.dt) for name, s in servos.items()}
    shares = {name: backend_share(s, problems, dt=args.dt) for name, s in servos.items()}
    if args.pink:
        pink = pink_step(problems["q"], dt=args.dt)
        if pink is not None:
            steps["pink-daqp (solve_ik)"] = pink
    time_in_rounds(steps, min(20, count), 1)  # warm up
    if args.gc == "freeze":
        gc.collect()
        gc.freeze()
    times = time_in_rounds(steps, count, args.repeat)
    breakdown: dict[str, dict[str, float]] = {}
    planner_breakdown: dict[str, dict[str, float]] = {}
    skipped: list[str] = []
    if args.breakdown:
        for name, servo in servos.items():
            if callable(getattr(servo.solver, "solve_period", None)):
                servo.reset()
                timed = planner_parts(servo, problems, dt=args.dt)
                try:
                    samples = np.array([timed(i) for _ in range(args.repeat) for i in range(count)])
                finally:
                    restore_planner(servo)
                med = np.median(samples, axis=0) * 1e6
                planner_breakdown[name] = dict(zip(PLANNER_PARTS, med.tolist(), strict=True))
                continue
            if servo.feedforward or servo.depth_estimator:
                skipped.append(name)  # the parts below are those of a one-step servo with a fixed depth
                continue
            servo.reset()
            parts = servo_parts(servo, problems, dt=args.dt)
            samples = np.array([parts(i) for _ in range(args.repeat) for i in range(count)])
            med = np.median(samples, axis=0) * 1e6
            total = float(np.median(times[name])) * 1e6
            breakdown[name] = dict(zip(PARTS, [*med.tolist(), total - float(med.sum())], strict=True))
    base = float(np.median(times[BASELINE]))
    rows: list[dict[str, Any]] = []
    for name, t in times.items():
        med = float(np.median(t))
        rows.append(
            {
                "controller": name,
                "median_us": med * 1e6,
                "p99_us": float(np.percentile(t, 99)) * 1e6,
                "max_us": float(t.max()) * 1e6,
                "ratio_to_baseline": med / base,
                "backend_calls": shares.get(name),
                "samples": int(t.size),
            }
        )
    env = environment()
    extra = f", {args.rows} extra hard rows" if args.rows else ""
    lines = [
        f"One whole control step (`ImageServo.step`: camera Jacobian, Z, limits, solve), {args.points} points, "
        f"{args.sequence} sequence, ΔT = {args.dt * 1000:g} ms{extra}, {count} recorded problems × {args.repeat}, "
        f"garbage collector {args.gc}; qpservo {env['qpservo']}, commit {env['commit']}, Python {env['python']}, "
        f"{env['machine']['platform']}, {env['machine']['cpus']} CPUs.",
        "",
        f"| controller | median [µs] | p99 [µs] | max [µs] | ratio to {BASELINE} | backend called |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        share = "" if r["backend_calls"] is None else f"{100 * r['backend_calls']:.0f} %"
        lines.append(
            f"| {r['controller']} | {r['median_us']:.1f} | {r['p99_us']:.1f} | {r['max_us']:.0f} | "
            f"{r['ratio_to_baseline']:.2f} | {share} |"
        )
    if breakdown:
        lines += [
            "",
            "Median of each part [µs] (parts timed one after the other on the same problems; bookkeeping is the rest):",
            "",
        ]
        lines += ["| controller | " + " | ".join(PARTS) + " |", "|---|" + "---:|" * len(PARTS)]
        for name, parts_us in breakdown.items():
            lines.append(f"| {name} | " + " | ".join(f"{parts_us[p]:.1f}" for p in PARTS) + " |")
    if planner_breakdown:
        lines += [
            "",
            "Predictive servos, median of each part [µs] (each step timed whole, the planner's parts inside it; "
            "medians of parts need not add up to the step's):",
            "",
            "| controller | build the plan (condensed QP, rows) | backend (workspace update, solve) "
            "| rest (kinematics, Z, limits, estimate, warm start, step) |",
            "|---|---:|---:|---:|",
        ]
        for name, parts_us in planner_breakdown.items():
            lines.append(f"| {name} | " + " | ".join(f"{parts_us[p]:.1f}" for p in PLANNER_PARTS) + " |")
    if skipped:
        lines += [
            "",
            f"No breakdown for {', '.join(skipped)} (the parts are those of a one-step servo with a fixed depth).",
        ]
    print("\n".join(lines))
    if args.json:
        payload = {"environment": env, "rows": rows, "breakdown": breakdown, "planner_breakdown": planner_breakdown}
        args.json.write_text(json.dumps(payload, indent=2))
    if args.markdown:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text("\n".join(lines) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
