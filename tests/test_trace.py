"""Trace: summary figures, violation counts, CSV and npz exports."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from qpservo.models import pa10, pa10_camera
from qpservo.sim import simulate
from qpservo.solvers import QP, PseudoInverse
from qpservo.trace import SUMMARY_KEYS, Trace


@pytest.fixture(scope="module")
def trace() -> Trace:
    return simulate(pa10(), pa10_camera(), "medium", 3, solver=PseudoInverse("scale"), dt=0.01, max_steps=60)


def test_summary_matches_arrays(trace: Trace) -> None:
    s = trace.summary()
    assert list(s) == list(SUMMARY_KEYS)
    e = np.nanmax(trace.errors, axis=1)
    ok = ~np.isnan(e)
    assert s["max_error_px"] == pytest.approx(e[ok].max())
    assert s["rms_error_px"] == pytest.approx(np.sqrt(np.mean(e[ok] ** 2)))
    assert s["max_error_after_start_px"] == pytest.approx(e[1:][ok[1:]].max())
    assert s["lost_steps"] == int(trace.lost.sum())
    assert s["solve_time_median_us"] > 0


def test_violation_counts_are_computed_from_the_steps(trace: Trace) -> None:
    # Forge a trace whose step 3 exceeds joint 1's velocity limit and step 4 leaves its position range.
    dq = trace.dq.copy()
    q = trace.q.copy()
    dq[3, 0] = trace.v_max[0] * trace.dt * 1.01
    q[4, 0] = trace.q_max[0] + 1e-6
    forged = Trace(**{**trace.__dict__, "dq": dq, "q": q})
    s = forged.summary()
    assert s["velocity_violations"] == trace.summary()["velocity_violations"] + 1
    assert s["position_violations"] == 1
    # Within the 1e-9 tolerance is not a violation.
    dq[3, 0] = trace.v_max[0] * trace.dt + 5e-10
    q[4, 0] = trace.q_max[0] + 5e-10
    assert Trace(**{**trace.__dict__, "dq": dq, "q": q}).summary()["position_violations"] == 0


def test_npz_round_trip(trace: Trace, tmp_path: Path) -> None:
    path = tmp_path / "run.npz"
    trace.to_npz(path)
    back = Trace.from_npz(path)
    assert back.summary() == trace.summary()
    np.testing.assert_array_equal(back.q, trace.q)
    assert back.params == trace.params
    assert back.status.tolist() == trace.status.tolist()


def test_csv_columns_and_units(trace: Trace, tmp_path: Path) -> None:
    path = tmp_path / "run.csv"
    trace.to_csv(path)
    with path.open() as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    assert len(rows) == trace.steps + 1
    assert "q1 [rad]" in header and "qd7 [rad/s]" in header and "error3 [px]" in header
    assert "tool_roll [rad]" in header and "solve_time [us]" in header
    assert all(len(r) == len(header) for r in rows)
    col = header.index("step_error [px]")
    assert float(rows[5][col]) == pytest.approx(float(trace.step_error[4]))


def test_qp_trace_has_no_saturation_status() -> None:
    tr = simulate(pa10(), pa10_camera(), "medium", 3, solver=QP("daqp"), dt=0.01, max_steps=60)
    assert set(tr.status.tolist()) <= {"optimal", "projected"}
    assert (tr.active_bounds > 0).any()
