"""Smoke runs of the other benchmark commands (the comparison has its own tests)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from benchmarks import horizon, step_timing, vision, vision_loop


def test_step_timing_writes_its_table(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "timing.md"
    assert step_timing.main(["--repeat", "1", "--controllers", "pinv-scale,qp-daqp", "--markdown", str(out)]) == 0
    text = out.read_text()
    assert "| pinv-scale |" in text and "| qp-daqp |" in text and "ratio to pinv-scale" in text
    assert "| pinv-scale |" in capsys.readouterr().out


def test_step_timing_breakdown_rows_and_frozen_gc(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "timing.json"
    flags = ["--repeat", "1", "--controllers", "qp-daqp-acc,mpc-daqp-acc", "--breakdown", "--rows", "2"]
    assert step_timing.main([*flags, "--gc", "freeze", "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "| mpc-daqp-acc |" in printed and "freeze" in printed
    assert "Predictive servos, median of each part" in printed
    data = json.loads(out.read_text())
    assert set(data["breakdown"]) == {"pinv-scale", "qp-daqp-acc"}
    parts = data["planner_breakdown"]["mpc-daqp-acc"]
    assert set(parts) == {"build", "backend", "rest"} and all(v > 0.0 for v in parts.values())


def test_step_timing_planner_breakdown_leaves_the_planner_as_it_was() -> None:
    problems = step_timing.record_problems("medium", 3, 0.01)
    servo = step_timing.make_servo("mpc-daqp-acc", problems, 0)
    parts = step_timing.planner_parts(servo, problems, dt=0.01)
    build, backend, rest = parts(0)
    assert build > 0.0 and backend > 0.0 and rest > 0.0
    step_timing.restore_planner(servo)
    assert "build_period" not in vars(servo.solver) and "solve" not in vars(servo.solver.backend)
    assert servo.step(problems["q"][1], problems["pixels"][1], dt=0.01, v_prev=problems["v"][1]).step.iterations > 0


def test_step_timing_rejects_bad_flags() -> None:
    for flags in (["--dt", "-1"], ["--points", "2"], ["--repeat", "0"]):
        with pytest.raises(SystemExit) as info:
            step_timing.main(flags)
        assert info.value.code == 2


def test_horizon_benchmark_measures_the_lookahead_against_the_fixed_horizon(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "lookahead.md"
    assert horizon.main(["--lookaheads", "0.2", "--markdown", str(out)]) == 0
    text = out.read_text()
    assert text == capsys.readouterr().out
    rows = [line for line in text.splitlines() if line.startswith("| fixed") or line.startswith("| auto")]
    assert rows[0].startswith("| fixed N = 10 | 10 / 10 / 10 |")
    assert rows[1].startswith("| auto, T = 0.2 s **(default)** | 10 / 10 / 20 |")
    fixed, auto = (float(row.split("|")[4]) for row in rows)  # the worst run's RMS ratio
    assert auto <= 1.1 < fixed
    for flags in (["--lookaheads", "0"], ["--lookaheads", "x"], ["--lookaheads", "inf"]):
        with pytest.raises(SystemExit) as info:
            horizon.main(flags)
        assert info.value.code == 2


def test_vision_benchmark_quick(tmp_path: Path) -> None:
    result = vision.main(["--quick", "--json", str(tmp_path / "v.json")])
    assert (tmp_path / "v.json").stat().st_size > 0
    assert result


def test_vision_loop_quick(tmp_path: Path) -> None:
    assert vision_loop.main(["--quick", "--out", str(tmp_path)]) == 0
    table = (tmp_path / "table.md").read_text()
    assert table.count("| qp-daqp |") == 24  # two tables: tracking, then limits and timing
    assert (tmp_path / "error_fast_35ms_tau-25ms.png").stat().st_size > 0


def test_posture_benchmark_compares_the_same_runs_with_and_without_the_term(capsys: pytest.CaptureFixture[str]) -> None:
    from benchmarks import posture
    from benchmarks.common import get_controller, pa10_models
    from qpservo import simulate

    run = posture.PostureRun("qp-daqp", "slow", 1, 0.05, 1e-9, 10.0, "arm")
    record = posture.posture_run(run)
    robot, camera = pa10_models()
    plain = simulate(robot, camera, "slow", 1, solver=get_controller("qp-daqp").solver(), dt=0.05).summary()
    # The baseline is the plain run; a velocity-family run is not judged on acceleration limits.
    assert record["plain"] == {k: plain[k] for k in posture.KEYS if k != "acceleration_violations"}
    assert record["moved"] > 1e-4  # the posture did move the arm: the comparison is not vacuous
    assert posture.counted([record], threshold=1e9) == []
    (line,) = posture.counted([record], threshold=0.0)  # every run counts at 0 px
    assert line.startswith("- qp-daqp, slow, 1 pt, 50 ms: largest error") and f"{record['moved']:.3f} rad" in line
    rows = posture.summarize([record], threshold=1e9)
    assert rows[0]["runs"] == 1 and rows[0]["over"] == 0 and rows[0]["violations_changed"] == 0
    assert posture.main(["--sequences", "slow", "--points", "1", "--dt", "0.5,1.0"]) == 0
    assert "| qp-daqp | 2 |" in capsys.readouterr().out
    # The acceleration family runs with its own limits; its acceleration violations are compared too.
    assert posture.main(["--controllers", "qp-daqp-acc", "--sequences", "slow", "--points", "1", "--dt", "0.5"]) == 0
    assert "| qp-daqp-acc | 1 |" in capsys.readouterr().out
    assert "acceleration_violations" in posture.KEYS


def test_posture_benchmark_rejects_bad_flags() -> None:
    from benchmarks import posture

    bad = (["--rate", "0"], ["--space", "camera"], ["--weight", "0"], ["--controllers", "pink"], ["--dt", "-0.1"])
    for flags in (*bad, ["--points", "2"]):
        with pytest.raises(SystemExit) as info:
            posture.main(flags)
        assert info.value.code == 2


def test_prediction_benchmark_runs_the_benchmark_planner_and_orders_the_predictions() -> None:
    from benchmarks import prediction
    from benchmarks.common import acceleration_limits, pa10_models
    from qpservo import ConstantVelocityKalman, simulate
    from qpservo.solvers import Predictive

    robot, camera = pa10_models()
    # Its "kalman" row is mpc-daqp-acc as simulate() runs it: the clock and the explicit target change nothing.
    plain = simulate(
        robot,
        camera,
        "fast",
        3,
        solver=Predictive(),
        dt=0.05,
        limits=acceleration_limits(),
        feedforward=ConstantVelocityKalman(),
    ).summary()
    timing = ("solve_time_median_us", "solve_time_p99_us")  # the machine's, not the run's
    got = prediction.run("kalman", "fast", 3, 0.05)
    assert {k: v for k, v in got.items() if k not in timing} == {k: v for k, v in plain.items() if k not in timing}
    rms = {e: prediction.run(e, "fast", 3, 0.05)["rms_error_after_start_px"] for e in prediction.ESTIMATES}
    # Knowing the future beats any estimate, and any estimate beats assuming the target still.
    assert rms["preview"] < 0.5 * rms["kalman"] and rms["kalman"] < 0.8 * rms["still"]
    assert rms["true-velocity"] < rms["still"]
    with pytest.raises(ValueError, match="estimate"):
        prediction.run("psychic", "fast", 3, 0.05)


def test_prediction_marker_clock_counts_the_path_and_refuses_a_pose_off_it() -> None:
    import numpy as np

    from benchmarks import prediction
    from benchmarks.common import pa10_models
    from qpservo import load_sequence, marker_points

    robot, camera = pa10_models()
    poses = load_sequence("fast")
    clock = prediction.MarkerClock(camera, poses)
    T, pts = robot.camera_pose(robot.home), marker_points(3)
    clock.measure(T, poses[0], pts)
    assert clock.step == 0
    moved = np.flatnonzero(np.abs(poses - poses[1]).max(axis=(1, 2)) > 0)[0]
    with pytest.raises(RuntimeError, match="pose 1"):
        clock.measure(T, poses[moved], pts)  # a pose that is not the path's next
    clock.reset()
    assert clock.step == -1
    # The oracle refuses a step whose measured pixels are not the path's pose at the clock's count.
    from qpservo.limits import make_context

    oracle = prediction.Oracle(robot, camera, clock, pts, preview=True)
    clock.measure(T, poses[0], pts)
    seen = camera.project(prediction.marker_points_in_camera(T, poses[0], pts))[0]
    context = make_context(robot, robot.home, dt=0.05, pixels=seen, camera=camera, target=seen)
    assert oracle.target_travel(context).shape[1] == 6
    with pytest.raises(RuntimeError, match="does not give the pixels"):
        oracle.target_travel(make_context(robot, robot.home, dt=0.05, pixels=seen + 1.0, camera=camera, target=seen))


@settings(max_examples=40, deadline=None)
@given(
    sequence=st.sampled_from(["slow", "medium", "fast"]),
    points=st.sampled_from([1, 3]),
    step=st.integers(0, 10_000),
    decay=st.floats(1e-6, 1.0),
    preview=st.booleans(),
)
def test_the_oracle_travel_is_finite_and_starts_from_the_measured_pixels(
    sequence: str, points: int, step: int, decay: float, preview: bool
) -> None:
    from benchmarks import prediction
    from benchmarks.common import pa10_models
    from qpservo import load_sequence, marker_points
    from qpservo.limits import make_context

    robot, camera = pa10_models()
    poses, pts = load_sequence(sequence), marker_points(points)
    clock = prediction.MarkerClock(camera, poses)
    k = step % poses.shape[0]
    T = robot.camera_pose(robot.home)
    for i in range(k + 1):
        clock.measure(T, poses[i], pts)
    oracle = prediction.Oracle(robot, camera, clock, pts, preview=preview, decay=decay)
    seen = camera.project(prediction.marker_points_in_camera(T, poses[k], pts))[0]
    travel = oracle.target_travel(make_context(robot, robot.home, dt=0.05, pixels=seen, camera=camera, target=seen))
    assert travel.shape[1] == 2 * points and np.isfinite(travel).all()
    if k == 0 and not preview:
        assert not travel.any()  # no period seen yet: no velocity
    if preview and k == poses.shape[0] - 1:
        assert not travel.any()  # the path's end: held at its last pose


def test_the_prediction_benchmark_refuses_bad_settings() -> None:
    from benchmarks import prediction
    from qpservo.errors import RangeError

    with pytest.raises(RangeError, match="decay"):
        prediction.run("kalman", "fast", 1, 0.05, decay=0.0)
    with pytest.raises(ValueError, match="estimate"):
        prediction.run("", "fast", 1, 0.05)


def test_prediction_benchmark_refuses_a_yardstick_that_fell_back(monkeypatch: pytest.MonkeyPatch) -> None:
    from benchmarks import prediction

    def broken(self: object, context: object) -> None:
        raise RuntimeError("out of step")

    # The servo guards the Oracle (a subclass) and falls back: the run must not pass as a yardstick.
    monkeypatch.setattr(prediction.Oracle, "target_travel", broken)
    with pytest.raises(RuntimeError, match="preview on fast, 1 pt, 50 ms: 50 fallbacks"):
        prediction.run("preview", "fast", 1, 0.05)


def test_prediction_benchmark_writes_its_table_and_rejects_bad_flags(tmp_path: Path) -> None:
    from benchmarks import prediction

    out = tmp_path / "prediction.md"
    assert prediction.main(["--estimates", "preview", "--per-run", "--markdown", str(out)]) == 0
    text = out.read_text()
    assert "`preview` *(yardstick)*" in text and "| fast, 3 pt, 10 ms |" in text
    for flags in (["--estimates", "psychic"], ["--estimates", ""], ["--decay", "0"], ["--decay", "1.5"]):
        with pytest.raises(SystemExit) as info:
            prediction.main(flags)
        assert info.value.code == 2


@pytest.mark.parametrize(("points", "dt_ms"), [(1, 1000), (3, 1000), (1, 5), (3, 10), (3, 20)])
def test_the_2016_conventions_reproduce_the_published_2016_figures(points: int, dt_ms: int) -> None:
    """The 2016 code's step (pinv-2016), its points on MarkerTexture and its summed error against the
    2016 group's published table (fast: the sequence its short-period tables hold): within 3 %, the
    rest being its integer pixels and f = 823."""
    from benchmarks import seed_report
    from qpservo.sequences import marker_points

    trace = seed_report.run("fast", marker_points(points, frame="texture"), dt_ms, "pinv-2016")
    published = seed_report.REPORT_2016[("fast", points, dt_ms)]
    assert trace.summary()["max_summed_error_px"] == pytest.approx(published, rel=0.03)
