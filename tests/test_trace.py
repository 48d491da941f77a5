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


def test_lost_steps_count_at_their_true_error_in_the_with_lost_figures() -> None:
    """fast, 1 point, 10 ms under acceleration limits: qp-daqp-acc loses the marker off the image. The
    lost steps' true errors are the marker's projection from where the camera was, recomputed here
    from the sequence and the kinematics; the figures with them are never below the seen ones."""
    from qpservo.limits import AccelerationLimit, PositionLimit, VelocityLimit
    from qpservo.sequences import load_sequence, marker_points

    robot, camera = pa10(), pa10_camera()
    limits = (VelocityLimit(), PositionLimit(braking=True), AccelerationLimit())
    run = simulate(robot, camera, "fast", 1, solver=QP("daqp"), dt=0.01, limits=limits)
    assert run.lost_errors is not None
    lost = np.flatnonzero(run.lost)
    assert lost.size >= 5  # the case: the marker leaves the image
    poses = load_sequence("fast")
    points = marker_points(1)
    for k in lost:
        q = run.q[k - 1] if k else run.q0
        T_cam = robot.camera_pose(q)
        p_world = poses[k][:3, :3] @ points.T + poses[k][:3, 3:4]
        pc = T_cam[:3, :3].T @ (p_world - T_cam[:3, 3:4])
        uv = np.array([camera.fx * pc[0] / pc[2] + camera.cx, camera.fy * pc[1] / pc[2] + camera.cy]).T
        assert not camera.in_image(uv).all()
        np.testing.assert_allclose(run.lost_errors[k], np.linalg.norm(run.target - uv, axis=1), rtol=1e-9)
    assert np.isnan(run.lost_errors[~run.lost]).all()
    s = run.summary()
    whole = run.step_error.copy()
    whole[run.lost] = run.lost_errors[run.lost].max(axis=1)
    assert s["max_error_after_start_with_lost_px"] == pytest.approx(whole[1:].max())
    assert s["rms_error_after_start_with_lost_px"] == pytest.approx(np.sqrt(np.mean(whole[1:] ** 2)))
    assert s["rms_error_after_start_with_lost_px"] > s["rms_error_after_start_px"]  # losing it was worse


def test_the_with_lost_figures_are_the_seen_ones_without_lost_steps_and_nan_when_unknown(trace: Trace) -> None:
    s = trace.summary()
    assert not trace.lost.any()
    assert s["max_error_after_start_with_lost_px"] == s["max_error_after_start_px"]
    assert s["rms_error_after_start_with_lost_px"] == s["rms_error_after_start_px"]
    # A lost step whose true error nobody knows (a real camera): the figures cannot be given.
    errors = trace.errors.copy()
    errors[5] = np.nan
    lost = trace.lost.copy()
    lost[5] = True
    blind = Trace(**{**trace.__dict__, "errors": errors, "lost": lost, "lost_errors": None})
    assert np.isnan(blind.summary()["rms_error_after_start_with_lost_px"])
    known = np.full(trace.errors.shape, np.nan)
    known[5] = 1e3
    told = Trace(**{**trace.__dict__, "errors": errors, "lost": lost, "lost_errors": known})
    assert told.summary()["max_error_after_start_with_lost_px"] == 1e3


def test_lost_errors_of_another_shape_are_refused_and_partial_steps_do_not_sum(trace: Trace) -> None:
    from qpservo.errors import ShapeError

    with pytest.raises(ShapeError, match="lost_errors"):
        Trace(**{**trace.__dict__, "lost_errors": np.zeros((trace.steps - 1, trace.errors.shape[1]))})
    # A step that saw only some points has no 2016 figure (its sum would leave the others out).
    errors = trace.errors.copy()
    worst = int(np.argmax(errors.sum(axis=1)))
    errors[worst, 0] = np.nan
    partial = Trace(**{**trace.__dict__, "errors": errors})
    whole = ~np.isnan(errors).any(axis=1)
    assert partial.summary()["max_summed_error_px"] == pytest.approx(errors[whole].sum(axis=1).max())
    assert partial.summary()["max_summed_error_px"] <= trace.summary()["max_summed_error_px"]


def test_from_npz_names_a_file_that_is_not_a_trace(trace: Trace, tmp_path: Path) -> None:
    from qpservo.errors import MissingFileError, ShapeError

    with pytest.raises(MissingFileError, match="no trace file"):
        Trace.from_npz(tmp_path / "none.npz")
    good = tmp_path / "good.npz"
    trace.to_npz(good)
    data = good.read_bytes()
    for name, content in (("truncated", data[: len(data) // 2]), ("empty", b""), ("text", b"not a trace\n")):
        bad = tmp_path / f"{name}.npz"
        bad.write_bytes(content)
        with pytest.raises(ShapeError, match=r"not a trace written by Trace\.to_npz"):
            Trace.from_npz(bad)
    with np.load(good) as z:
        arrays = {k: z[k] for k in z.files}
    short = dict(arrays, q=arrays["q"][:3])
    np.savez(tmp_path / "short.npz", **short)
    with pytest.raises(ShapeError, match=r"q: expected one row a step"):
        Trace.from_npz(tmp_path / "short.npz")
    missing = {k: v for k, v in arrays.items() if k != "lost"}
    np.savez(tmp_path / "missing.npz", **missing)
    with pytest.raises(ShapeError, match="missing"):
        Trace.from_npz(tmp_path / "missing.npz")
