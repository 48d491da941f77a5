"""qpservo.plotting: every figure draws from a short run, saves PNG/SVG, and labels its axes with units."""

from __future__ import annotations

import csv
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure

from qpservo import analysis as an
from qpservo import plotting
from qpservo.errors import RangeError, ShapeError
from qpservo.models import pa10, pa10_camera
from qpservo.sim import simulate
from qpservo.solvers import QP, PseudoInverse
from qpservo.trace import Trace

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
UNIT = re.compile(r"\[[^\]]+\]")
STEPS = 30


@pytest.fixture(scope="module")
def traces() -> dict[str, Trace]:
    """30 steps of medium, 3 points, ΔT = 10 ms: the baseline saturates there; the QP too, inside the box."""
    robot, camera = pa10(), pa10_camera()
    kw = {"dt": 0.01, "max_steps": STEPS}
    return {
        "baseline": simulate(robot, camera, "medium", 3, solver=PseudoInverse("scale"), **kw),
        "qp": simulate(robot, camera, "medium", 3, solver=QP("daqp"), **kw),
    }


def records(traces: dict[str, Trace]) -> list[dict[str, object]]:
    out: list[dict[str, object]] = []
    for seq in ("slow", "medium"):
        for pts in (1, 3):
            for name, tr in traces.items():
                for dt in (0.005, 0.01, 0.05, 1.0):
                    rec: dict[str, object] = {"sequence": seq, "points": pts, "dt": dt, "controller": name}
                    rec.update(tr.summary())
                    rec["lost_steps"] = 1 if (name == "baseline" and dt == 0.005) else 0
                    out.append(rec)
    return out


def assert_png(path: Path) -> None:
    assert path.is_file()
    assert path.read_bytes()[:8] == PNG_MAGIC
    assert path.stat().st_size < 200_000


def assert_units(fig: Figure) -> None:
    assert fig.axes
    for ax in fig.axes:
        assert UNIT.search(ax.get_xlabel()), ax.get_xlabel()
        assert UNIT.search(ax.get_ylabel()), ax.get_ylabel()
    assert fig.get_suptitle() or all(ax.get_title() for ax in fig.axes)


def test_plot_joints(traces: dict[str, Trace], tmp_path: Path) -> None:
    fig = plotting.plot_joints(traces["baseline"], path=tmp_path / "joints.png")
    assert isinstance(fig, Figure)
    assert_png(tmp_path / "joints.png")
    assert_units(fig)
    assert "[rad]" in fig.axes[0].get_ylabel() and "[s]" in fig.axes[0].get_xlabel()
    assert len(plotting.figure_data(fig)) == 7 * STEPS


def test_plot_tool_pose_unwraps_roll(traces: dict[str, Trace], tmp_path: Path) -> None:
    tr = traces["qp"]
    roll = tr.tool_pose[:, 3]
    assert np.abs(np.diff(roll)).max() > np.pi  # RobWork reports the roll jumping between −π and π here
    fig = plotting.plot_tool_pose(tr, path=tmp_path / "pose.png")
    assert_png(tmp_path / "pose.png")
    assert_units(fig)
    ylabels = [ax.get_ylabel() for ax in fig.axes]
    assert "[m]" in ylabels[0] and "[rad]" in ylabels[1]
    plotted = [p.y for p in plotting.figure_data(fig) if p.series == "roll"]
    assert len(plotted) == STEPS
    assert np.abs(np.diff(plotted)).max() < 0.1
    assert np.allclose(np.cos(plotted), np.cos(roll)) and np.allclose(np.sin(plotted), np.sin(roll))


def test_plot_limits_scales_to_unit_box(traces: dict[str, Trace], tmp_path: Path) -> None:
    for name, tr in traces.items():
        fig = plotting.plot_limits(tr, path=tmp_path / f"limits_{name}.png")
        assert_png(tmp_path / f"limits_{name}.png")
        assert_units(fig)
        data = plotting.figure_data(fig)
        pos = np.array([p.y for p in data if p.panel == fig.axes[0].get_title()])
        vel = np.array([p.y for p in data if p.panel == fig.axes[1].get_title()])
        assert pos.size == vel.size == 7 * STEPS
        assert np.abs(pos).max() <= 1.0 and np.abs(vel).max() <= 1.0 + 1e-9
        # The runs are at the velocity limit: some joint sits on ±1.
        assert np.abs(vel).max() == pytest.approx(1.0)
        q_home = (2 * tr.q[0] - (tr.q_min + tr.q_max)) / (tr.q_max - tr.q_min)
        assert pos[0] == pytest.approx(q_home[0])


def test_plot_error_overlays_runs(traces: dict[str, Trace], tmp_path: Path) -> None:
    fig = plotting.plot_error(list(traces.values()), labels=["baseline", "QP"], path=tmp_path / "error.png")
    assert_png(tmp_path / "error.png")
    assert_units(fig)
    assert {p.series for p in plotting.figure_data(fig)} >= {"baseline", "QP"}
    single = plotting.plot_error(traces["qp"], logy=True)
    assert len(single.axes[0].get_lines()) == 1
    with pytest.raises(ShapeError):
        plotting.plot_error(list(traces.values()), labels=["only one"])


def test_plot_error_vs_dt(traces: dict[str, Trace], tmp_path: Path) -> None:
    recs = records(traces)
    fig = plotting.plot_error_vs_dt(recs, path=tmp_path / "evd.png")
    assert_png(tmp_path / "evd.png")
    assert_units(fig)
    assert len(fig.axes) == 2  # one subplot a sequence
    assert all("[ms]" in ax.get_xlabel() and "[px]" in ax.get_ylabel() for ax in fig.axes)
    series = {p.series for p in plotting.figure_data(fig)}
    assert {"baseline, 1 pt", "baseline, 3 pt", "qp, 1 pt", "qp, 3 pt"} <= series
    assert any("lost" in s for s in series)
    xs = sorted({p.x for p in plotting.figure_data(fig)})
    assert xs == [5.0, 10.0, 50.0, 1000.0]
    fig2 = plotting.plot_error_vs_dt(recs, key="max_error_after_start_px", sequences=["medium"], logy=False)
    assert len(fig2.axes) == 1
    with pytest.raises(ShapeError):
        plotting.plot_error_vs_dt([{"sequence": "slow"}])
    with pytest.raises(ShapeError):
        plotting.plot_error_vs_dt([])


def test_plot_prediction(traces: dict[str, Trace], tmp_path: Path) -> None:
    tr = traces["qp"]
    e = tr.target[0] - tr.pixels[:, 0]
    pred2 = an.predicted_tracking_error(e, 1.0, tr.dt)
    fig = plotting.plot_prediction(tr, pred2, path=tmp_path / "pred.png")
    assert_png(tmp_path / "pred.png")
    assert_units(fig)
    assert len(fig.axes) == 2
    pred1 = an.predicted_tracking_error(tr.step_error, 1.0, tr.dt)
    assert len(plotting.plot_prediction(tr, pred1).axes) == 1
    short = an.predicted_tracking_error(e[:10], 1.0, tr.dt)
    with pytest.raises(ShapeError):
        plotting.plot_prediction(tr, short)
    with pytest.raises(ShapeError):
        plotting.plot_prediction(tr, pred2, point=5)


def test_save_svg_and_reject_other_suffixes(traces: dict[str, Trace], tmp_path: Path) -> None:
    plotting.plot_joints(traces["qp"], path=tmp_path / "sub" / "joints.svg")
    assert (tmp_path / "sub" / "joints.svg").read_text(encoding="utf-8").lstrip().startswith("<?xml")
    with pytest.raises(RangeError, match=r"\.png"):
        plotting.plot_joints(traces["qp"], path=tmp_path / "joints.jpg")


def test_figure_to_csv_layouts(traces: dict[str, Trace], tmp_path: Path) -> None:
    fig = plotting.plot_joints(traces["qp"], title="joints")
    plotting.figure_to_csv(fig, tmp_path / "wide.csv")
    rows = list(csv.reader((tmp_path / "wide.csv").open(encoding="utf-8")))
    assert rows[0] == ["time t [s]", *[f"q{i} [rad]" for i in range(1, 8)]]
    assert len(rows) == STEPS + 1
    assert float(rows[2][1]) == pytest.approx(traces["qp"].q[1, 0], rel=1e-9)
    plotting.figure_to_csv(fig, tmp_path / "long.csv", layout="long")
    long_rows = list(csv.DictReader((tmp_path / "long.csv").open(encoding="utf-8")))
    assert len(long_rows) == 7 * STEPS and long_rows[0]["series"] == "q1"
    overlay = plotting.plot_error_vs_dt(records(traces))
    plotting.figure_to_csv(overlay, tmp_path / "auto.csv")  # lines differ in x: long layout
    assert (tmp_path / "auto.csv").read_text(encoding="utf-8").startswith("panel,")
    with pytest.raises(ShapeError):
        plotting.figure_to_csv(overlay, tmp_path / "bad.csv", layout="wide")


def test_matplotlib_stays_out_of_the_library() -> None:
    code = (
        "import sys, qpservo, qpservo.sim, qpservo.analysis, qpservo.trace, qpservo.models, qpservo.solvers\n"
        "assert not any(m == 'matplotlib' or m.startswith('matplotlib.') for m in sys.modules), 'matplotlib'\n"
        "import qpservo.plotting\n"
        "assert 'matplotlib.pyplot' not in sys.modules, 'pyplot'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_plot_solve_times(traces: dict[str, Trace], tmp_path: Path) -> None:
    times = {name: (tr.solve_time[~tr.lost] * 1e6).tolist() for name, tr in traces.items()}
    times["empty"] = []
    fig = plotting.plot_solve_times(times, path=tmp_path / "solve.png")
    assert_png(tmp_path / "solve.png")
    assert_units(fig)
    data = plotting.figure_data(fig)
    assert {p.series for p in data} == {f"{name} ({STEPS} steps)" for name in traces}
    assert max(p.y for p in data) == pytest.approx(1.0)
    assert plotting.plot_solve_times({"none": []}).axes[0].texts
