"""benchmarks.offline_limit: the offline limit is feasible, below every controller, and agrees with scipy."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from benchmarks import offline_limit as ol
from benchmarks.common import pa10_models
from qpservo.errors import MissingFileError, RangeError, ShapeError


@pytest.fixture(scope="module")
def models():  # type: ignore[no-untyped-def]
    return pa10_models()


@pytest.fixture(scope="module")
def small(models) -> ol.RunReport:  # type: ignore[no-untyped-def]
    """Fast, 3 points, 20 ms, the first 15 steps: the acceleration limits bind from the start."""
    robot, camera = models
    problem = ol.offline_problem(robot, camera, "fast", 3, dt=0.02, limits="acceleration", max_steps=15)
    return ol.run_limit(problem, controllers=ol.DEFAULT_CONTROLLERS["acceleration"])


def test_limit_is_below_every_controller(small: ol.RunReport) -> None:
    limit_max, limit_rms = small.limit_px("max"), small.limit_px("rms")
    assert limit_max > 1.0  # a problem where the limits bind: the plan cannot track exactly
    for row in small.controllers:
        assert row["max_error_after_start_px"] >= limit_max, row["controller"]
        assert row["rms_error_after_start_px"] >= limit_rms, row["controller"]
    assert small.beaten() == []
    # Each metric's path is the better one on its own metric.
    assert small.limits["max"].max_error_px <= small.limits["rms"].max_error_px + 1e-9
    assert small.limits["rms"].rms_error_px <= small.limits["max"].rms_error_px + 1e-9


def test_limit_paths_are_feasible_when_replayed(small: ol.RunReport) -> None:
    for result in small.limits.values():
        assert result.converged
        assert result.violations == 0 and result.summary["lost_steps"] == 0
        assert result.violation <= 1e-9  # the exact limits, checked on the plan itself
        assert result.clipped == 0.0  # the servo's own bounds (braking too) never changed a planned step
        np.testing.assert_allclose(result.trace.dq, result.dq, atol=1e-12)
        # The replay's errors are the plan's exact errors.
        np.testing.assert_allclose(result.trace.errors, ol.path_errors(small.problem, result.dq), atol=1e-9)
        assert list(result.history) == sorted(result.history, reverse=True)


def test_linearisation_matches_finite_differences(models) -> None:  # type: ignore[no-untyped-def]
    robot, camera = models
    problem = ol.offline_problem(robot, camera, "medium", 3, dt=0.05, max_steps=3)
    rng = np.random.default_rng(1)
    dq = ol.project_feasible(problem, rng.uniform(-1e-3, 1e-3, (problem.steps, problem.n)))
    Q = ol._configurations(problem, dq)
    res, jac = ol._linearise(problem, Q)
    h = 1e-7
    for i in range(problem.n):
        Qp = Q.copy()
        Qp[1:, i] += h
        res_p, _ = ol._linearise(problem, Qp)
        np.testing.assert_allclose(-(res_p - res) / h, jac[..., i], rtol=1e-4, atol=1e-2)


@pytest.mark.parametrize("metric", ["max", "rms"])
def test_scp_agrees_with_scipy_on_a_tiny_problem(models, metric: ol.Metric) -> None:  # type: ignore[no-untyped-def]
    robot, camera = models
    problem = ol.offline_problem(robot, camera, "fast", 1, dt=0.05, max_steps=6)
    scp = ol.solve_offline(problem, metric=metric, tolerance=1e-5).bound_px
    ref = ol.scipy_check(problem, metric=metric)
    assert scp > 1.0
    assert scp == pytest.approx(ref, rel=1e-2)


def test_proxqp_backend_agrees(models) -> None:  # type: ignore[no-untyped-def]
    robot, camera = models
    problem = ol.offline_problem(robot, camera, "fast", 1, dt=0.05, max_steps=6)
    osqp = ol.solve_offline(problem, solver="osqp").bound_px
    proxqp = ol.solve_offline(problem, solver="proxqp").bound_px
    assert proxqp == pytest.approx(osqp, rel=1e-2)


def test_velocity_family(models) -> None:  # type: ignore[no-untyped-def]
    robot, camera = models
    problem = ol.offline_problem(robot, camera, "fast", 1, dt=0.01, limits="velocity", max_steps=10)
    report = ol.run_limit(problem, controllers=("pinv-scale", "qp-daqp"))
    assert report.beaten() == []
    assert all(r.violations == 0 and r.clipped == 0.0 for r in report.limits.values())


def test_bad_input_names_the_argument(models) -> None:  # type: ignore[no-untyped-def]
    robot, camera = models
    with pytest.raises(MissingFileError, match="sequence"):
        ol.offline_problem(robot, camera, "bogus", 1, dt=0.01)
    for dt in (0.0, -0.01, float("nan"), "x"):
        with pytest.raises(RangeError, match="dt"):
            ol.offline_problem(robot, camera, "fast", 1, dt=dt)  # type: ignore[arg-type]
    with pytest.raises(RangeError, match="limits"):
        ol.offline_problem(robot, camera, "fast", 1, dt=0.01, limits="torque")  # type: ignore[arg-type]
    with pytest.raises(RangeError, match="max_steps"):
        ol.offline_problem(robot, camera, "fast", 1, dt=0.01, max_steps=0)
    problem = ol.offline_problem(robot, camera, "fast", 1, dt=0.05, max_steps=3)
    with pytest.raises(RangeError, match="metric"):
        ol.solve_offline(problem, metric="mean")  # type: ignore[arg-type]
    with pytest.raises(RangeError, match="solver"):
        ol.solve_offline(problem, solver="cvxopt")  # type: ignore[arg-type]
    with pytest.raises(RangeError, match="radius"):
        ol.solve_offline(problem, radius=0.0)
    with pytest.raises(ShapeError, match="dq"):
        ol.path_errors(problem, np.zeros((2, problem.n)))
    with pytest.raises(RangeError, match="controllers"):
        ol.compare_controllers(problem, ["qp-daqp"])  # velocity family, acceleration limit


@pytest.mark.parametrize(
    "flags",
    [
        ["--dt", "0"],
        ["--dt", "-0.01"],
        ["--sequence", "bogus"],
        ["--metric", "mean"],
        ["--points", "2"],
        ["--max-steps", "0"],
        ["--controllers", "qp-daqp"],
        ["--controllers", "nope"],
    ],
)
def test_cli_rejects_bad_flags(flags: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        ol.main(flags)
    assert info.value.code == 2
    assert flags[0] in capsys.readouterr().err


def test_cli_smoke(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["--sequence", "fast", "--points", "1", "--dt", "0.05", "--max-steps", "6", "--out", str(tmp_path)]
    assert ol.main([*argv, "--controllers", "qp-daqp-acc,mpc-daqp-acc", "--check", "--metric", "max"]) == 0
    out = capsys.readouterr().out
    assert "offline limit (max)" in out
    assert "| qp-daqp-acc |" in out and "No controller beats the limit." in out and "check (max" in out
    with np.load(tmp_path / "fast_1pt_50ms_acceleration_max.npz") as data:
        assert data["dq"].shape == (6, 7) and data["q"].shape == (6, 7) and data["errors"].shape == (6, 1)
    assert (tmp_path / "fast_1pt_50ms_acceleration.json").stat().st_size > 0


def test_sweep_writes_narrow_tables(tmp_path: Path) -> None:
    md = tmp_path / "limit.md"
    argv = ["--sweep", "--max-steps", "3", "--controllers", "qp-daqp-acc", "--out", str(tmp_path), "--quiet"]
    assert ol.main([*argv, "--markdown", str(md)]) == 0
    text = md.read_text()
    tables = [line for line in text.splitlines() if line.startswith("|---")]
    assert len(tables) == 4 and all(line.count("|") - 1 <= 7 for line in tables)
    assert text.count("| fast, 3 pt, 10 ms |") == 4  # one row a table
