"""Smoke run of the reliability campaign (`python -m benchmarks.fuzz`), and its checks on known answers."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from benchmarks import fuzz
from benchmarks.fuzz_faults import FAULTS, FaultyBackend
from benchmarks.fuzz_loop import FaultyMeasurement, leaving_sequence, recovery_times
from benchmarks.fuzz_problems import Problem, random_problem, reference, regularization_rho, stated_objective
from benchmarks.fuzz_solvers import SolverStats, fallback_cause, observe, problem_of
from qpservo import QP, Bounds, StepStatus
from qpservo.solvers import Step


def test_the_campaign_writes_its_page_figures_and_results(tmp_path: Path) -> None:
    assert fuzz.main(["--steps", "300", "--out", str(tmp_path), "--quiet"]) == 0
    page = (tmp_path / "reliability.md").read_text(encoding="utf-8")
    assert page.startswith("# Reliability")
    assert f"python -m benchmarks.fuzz --steps 300 --out {tmp_path}" in page
    for heading in ("## Summary", "## Property fuzz", "## Fault injection", "## The loop under faults"):
        assert heading in page
    figures = tmp_path / "figures" / "reliability"
    results = json.loads((figures / "results.json").read_text(encoding="utf-8"))
    assert results["fuzz"]["steps"] + results["sequences"]["steps"] >= 300
    for name in ("solve_times.png", "optimality.png", "memory.png", "loop_faults.png", "vision.png"):
        assert (figures / name).stat().st_size < 150_000, name
        assert f"figures/reliability/{name}" in page
    # The promises the campaign checks hold on this seed's problems.
    for part in ("fuzz", "sequences"):
        for s in results[part]["solvers"].values():
            assert s["nonfinite"] == 0 and s["out_of_box"] == 0 and s["exceptions"] == 0, s["name"]
    assert all(not c.get("crash") for f in results["grid"]["cells"].values() for c in f.values() for c in c.values())
    assert results["inputs"]["total"] > 300


def test_plan_scales_every_section() -> None:
    small, default = fuzz.plan(300), fuzz.plan(fuzz.DEFAULT_STEPS)
    assert small.fuzz_steps + small.sequence_steps >= 300
    assert default.fuzz_steps + default.sequence_steps >= 1_000_000
    assert default.long_steps >= 100_000 and default.grid_sequences == ("slow", "medium", "fast")
    assert small.grid_max_steps is not None and default.grid_max_steps is None


@pytest.mark.parametrize("flags", [["--steps", "0"], ["--steps", "abc"], ["--jobs", "0"]])
def test_bad_flags_are_refused(flags: list[str]) -> None:
    with pytest.raises(SystemExit) as info:
        fuzz.main(flags)
    assert info.value.code == 2


def test_problems_are_rebuilt_from_seed_and_id() -> None:
    a, da = problem_of(3, 17)
    b, db = problem_of(3, 17)
    np.testing.assert_array_equal(a.Z, b.Z)
    np.testing.assert_array_equal(a.bounds.lb, b.bounds.lb)
    assert da == db


def test_the_reference_is_the_optimum_of_the_stated_problem() -> None:
    rng = np.random.default_rng(5)
    for _ in range(30):
        p = random_problem(rng, rows=0.0, terms=0.0)
        if "col-scale" in p.tags or "huge-box" in p.tags:
            continue
        rho = regularization_rho(p.Z, 1e-13)
        ref = reference(p, rho)
        assert ref.dq is not None and p.bounds.contains(ref.dq, tol=0.0)
        step = QP("daqp").solve(p.Z, p.dU, p.bounds)
        f = stated_objective(p, rho, step.dq)
        assert f >= ref.objective - 1e-9 * max(ref.objective, 1.0) or step.status is StepStatus.FALLBACK


def _problem() -> Problem:
    Z = np.random.default_rng(0).normal(size=(6, 7)) * 1e3
    return Problem(Z, np.full(6, 50.0), Bounds(np.full(7, -1e-2), np.full(7, 1e-2)))


def test_the_checks_count_a_non_finite_an_outside_and_a_raising_step() -> None:
    p = _problem()
    rho = regularization_rho(p.Z, 1e-13)
    ref = reference(p, rho)
    good = QP("daqp").solve(p.Z, p.dU, p.bounds)
    stats = SolverStats("qp-test", "qp")
    nan = good._replace(dq=np.full(7, math.nan))
    outside = good._replace(dq=good.dq + 1.0)

    def boom() -> Step:
        raise RuntimeError("escaped")

    for call in (lambda: nan, lambda: outside, boom, lambda: good):
        obs, _ = observe("qp-test", 0, p, rho, ref, None, call)
        stats.add(obs)
    assert (stats.nonfinite, stats.out_of_box_1e9, stats.exceptions, stats.steps) == (1, 1, 1, 4)
    assert stats.suboptimal == 1 and min(stats.gaps) <= 1e-9  # the outside step is also far from the optimum


def test_fallback_causes_are_grouped() -> None:
    assert fallback_cause("deadline", "daqp missed the deadline of 5 ms") == "missed the deadline"
    assert fallback_cause("fallback", "unexpected IndexError: index 7") == "internal error (IndexError)"
    assert fallback_cause("fallback", "x raised RuntimeError: boom") == "backend raised RuntimeError"
    assert fallback_cause("fallback", "proxqp failed: PROXQP_PRIMAL_INFEASIBLE") == "backend failed: primal infeasible"


@pytest.mark.parametrize("fault", sorted(FAULTS))
def test_every_fault_ends_in_a_safe_step(fault: str) -> None:
    p = _problem()
    backend = FaultyBackend("daqp", fault)
    solver = QP(backend, warm_active_set=False)
    backend.armed = True
    step = solver.solve(p.Z, 20.0 * p.dU, p.bounds, deadline=0.005 if fault == "slow" else None)
    assert np.isfinite(step.dq).all() and p.bounds.contains(step.dq, tol=0.0)
    backend.armed = False
    assert solver.solve(p.Z, p.dU, p.bounds).status in (StepStatus.OPTIMAL, StepStatus.POLISHED)


def test_faulty_measurement_keeps_the_truth(camera) -> None:  # type: ignore[no-untyped-def]
    from qpservo import MARKER_START, marker_points, pa10

    robot = pa10()
    source = FaultyMeasurement(camera, noise=2.0, outliers=1.0, seed=1)
    args = (robot.camera_pose(robot.home), np.asarray(MARKER_START), marker_points(3))
    assert source.measure(*args).truth is None  # the first frame (simulate's target) is not damaged
    m = source.measure(*args)
    assert m.pixels is not None and m.truth is not None
    assert np.hypot(*(m.pixels - m.truth).T).max() >= 50.0


def test_recovery_is_counted_from_the_end_of_a_loss() -> None:
    from qpservo import pa10, pa10_camera, simulate

    robot, camera = pa10(), pa10_camera()
    trace = simulate(
        robot, camera, leaving_sequence(80), 3, solver=QP("daqp"), dt=0.01, marker_start=leaving_sequence(1)[0]
    )
    rec, at_end = recovery_times(trace, None)
    assert trace.lost.any() and rec and not at_end


def test_every_bad_input_of_the_catalogue_gets_a_typed_error_naming_it() -> None:
    """Issue 13, defect 9 (22 of 234 cases outside the error tree in 0.1.0: `Camera(width="abc")`,
    `simulate(max_steps=nan)`, `load_sequence(123)`, a `None` robot, a complex q, ...)."""
    from benchmarks.fuzz_inputs import run_catalogue

    result = run_catalogue()
    bad = [c for c in result["cases"] if c["outcome"] != "typed, named"]
    assert not bad, bad[:5]
    assert result["issue_counts"] == {"typed, named": sum(c["issue"] for c in result["cases"])}
    assert result["issue_counts"]["typed, named"] >= 25


def test_one_nan_frame_is_a_lost_step_not_an_abort() -> None:
    """Issue 13, defect 8: in 0.1.0 one all-NaN frame from a measurement source raised NonFiniteError
    out of `simulate`; it must count as a lost step, and the loop go on."""
    import dataclasses

    from qpservo import pa10, pa10_camera, simulate
    from qpservo.measurement import Measurement, ProjectedPoints

    class NanOnce(ProjectedPoints):
        calls = 0

        def measure(self, *args: object, **kwargs: object) -> Measurement:
            m = super().measure(*args, **kwargs)  # type: ignore[arg-type]
            NanOnce.calls += 1
            if NanOnce.calls == 5 and m.pixels is not None:
                return dataclasses.replace(m, pixels=np.full_like(m.pixels, np.nan))
            return m

    camera = pa10_camera()
    trace = simulate(pa10(), camera, "medium", 3, solver=QP("daqp"), dt=0.01, measurement=NanOnce(camera), max_steps=20)
    assert len(trace.lost) == 20 and int(trace.lost.sum()) == 1
    assert np.isfinite(trace.dq).all() and set(trace.status.tolist()) <= {"optimal", "lost"}
