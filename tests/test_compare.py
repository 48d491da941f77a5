"""The benchmark CLI on --quick: exit codes, JSON keys and types, baseline vs QP."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from benchmarks.compare import QUICK, QUICK_CONTROLLERS, main

KEYS = {
    "sequence": str,
    "points": int,
    "dt": float,
    "controller": str,
    "steps": int,
    "max_error_px": float,
    "rms_error_px": float,
    "max_error_after_start_px": float,
    "velocity_violations": int,
    "position_violations": int,
    "lost_steps": int,
    "solve_time_median_us": float,
    "solve_time_p99_us": float,
    "fallbacks": int,
}


@pytest.fixture(scope="module")
def quick(tmp_path_factory: pytest.TempPathFactory) -> tuple[list[dict[str, object]], Path]:
    out = tmp_path_factory.mktemp("quick")
    assert main(["--quick", "--quiet", "--workers", "1", "--json", str(out / "r.json"), "--out", str(out / "o")]) == 0
    return json.loads((out / "r.json").read_text()), out


def test_json_records(quick: tuple[list[dict[str, object]], Path]) -> None:
    records, out = quick
    n = len(QUICK["sequences"]) * len(QUICK["points"]) * len(QUICK["dt"]) * len(QUICK_CONTROLLERS["velocity"])
    assert len(records) == n
    for r in records:
        for key, kind in KEYS.items():
            assert isinstance(r[key], kind), (key, r[key])
        assert r["tau"] == 0.0
    meta = json.loads((out / "r.meta.json").read_text())
    assert {"qpservo", "commit", "python", "packages", "machine"} <= set(meta)


def test_outputs(quick: tuple[list[dict[str, object]], Path]) -> None:
    _, out = quick
    for name in ("records.csv", "summary.md", "meta.json", "max_error_vs_dt.png", "solve_times.png"):
        assert (out / "o" / name).stat().st_size > 0
    assert "| pinv-scale |" in (out / "o" / "summary.md").read_text()


def test_baseline_and_qp_differ_only_where_bounds_bind(quick: tuple[list[dict[str, object]], Path]) -> None:
    records, _ = quick

    def get(seq: str, pts: int, dt: float, ctrl: str) -> dict[str, object]:
        return next(
            r for r in records if (r["sequence"], r["points"], r["dt"], r["controller"]) == (seq, pts, dt, ctrl)
        )

    for seq in QUICK["sequences"]:
        for pts in QUICK["points"]:
            loose_b, loose_q = get(seq, pts, 1.0, "pinv-scale"), get(seq, pts, 1.0, "qp-daqp")
            assert loose_q["max_error_px"] == pytest.approx(loose_b["max_error_px"], abs=1e-3)
    tight_b, tight_q = get("medium", 3, 0.005, "pinv-scale"), get("medium", 3, 0.005, "qp-daqp")
    assert tight_q["max_error_after_start_px"] < 0.5 * tight_b["max_error_after_start_px"]  # type: ignore[operator]
    assert all(r["velocity_violations"] == 0 and r["position_violations"] == 0 for r in records)


@pytest.mark.parametrize(
    "flag",
    [["--dt", "0.01,-1"], ["--sequences", "slow,warp"], ["--tau", "soon"], ["--depth", "-2"], ["--workers", "0"]],
)
def test_bad_flag_is_one_line_and_exit_2(flag: list[str]) -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "benchmarks.compare", *flag], capture_output=True, text=True, check=False
    )
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1
    assert "error" in proc.stderr


def test_help_explains_every_flag() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "benchmarks.compare", "--help"], capture_output=True, text=True, check=True
    )
    for flag in (
        "--sequences",
        "--points",
        "--dt",
        "--controllers",
        "--tau",
        "--depth",
        "--quick",
        "--workers",
        "--out",
        "--json",
        "--quiet",
        "--scheduler",
    ):
        assert flag in proc.stdout


def test_cells_run_on_a_dask_cluster() -> None:
    distributed = pytest.importorskip("dask.distributed")
    from benchmarks.compare import Cell, run_cell, run_cells

    cells = [Cell("fast", 1, 0.05, "pinv-scale", 0.0, 0.5), Cell("fast", 3, 0.01, "qp-daqp", 0.0, 0.5)]
    with distributed.LocalCluster(
        n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None
    ) as cluster:
        records = run_cells(cells, workers=1, scheduler=cluster.scheduler_address, quiet=True)
    assert [r["controller"] for r in records] == ["pinv-scale", "qp-daqp"]
    local = run_cell(cells[1])
    assert records[1]["max_error_px"] == local["max_error_px"]


def test_tau_longer_than_a_period_is_a_flag_error() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "benchmarks.compare", "--dt", "0.005,0.05", "--tau", "0.01"],
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 2
    assert len(proc.stderr.strip().splitlines()) == 1
    assert "--tau" in proc.stderr
