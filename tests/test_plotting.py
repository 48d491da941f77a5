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


def test_plot_joint_motion_draws_the_velocity_limits(traces: dict[str, Trace], tmp_path: Path) -> None:
    tr = traces["baseline"]
    joint = 3  # joint 4 stays well below its velocity limit here: ±v_max is far from the data
    v_max = tr.v_max[joint]
    assert np.abs(tr.joint_velocity[:, joint]).max() < 0.3 * v_max
    fig = plotting.plot_joint_motion(tr, joint, path=tmp_path / "motion.png")
    assert_png(tmp_path / "motion.png")
    ax = fig.axes[1]
    assert ax.get_ylabel() == "v4 [rad/s]"
    dashed = [line for line in ax.get_lines() if line.get_linestyle() == "--"]
    assert sorted(float(line.get_ydata()[0]) for line in dashed) == pytest.approx([-v_max, v_max])
    assert [str(line.get_label()) for line in dashed].count("limit") == 1
    low, high = ax.get_ylim()
    assert low < -v_max and high > v_max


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
        "assert 'cv2' not in sys.modules, 'cv2'\n"
        "assert qpservo.plotting.animate_run.__module__ == 'qpservo.animation'\n"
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


# ----------------------------------------------------------------------------- issue 14: figures that tell their story


@pytest.fixture(scope="module")
def lost_runs() -> dict[str, Trace]:
    """The whole medium sequence, 3 points, ΔT = 10 ms: the baseline loses the marker on steps 160-166."""
    robot, camera = pa10(), pa10_camera()
    return {
        "baseline": simulate(robot, camera, "medium", 3, solver=PseudoInverse("scale"), dt=0.01),
        "qp": simulate(robot, camera, "medium", 3, solver=QP("daqp"), dt=0.01),
    }


def _tick_texts(fig: Figure) -> list[str]:
    fig.canvas.draw()
    out: list[str] = []
    for ax in fig.axes:
        for axis in (ax.xaxis, ax.yaxis):
            out += [t.get_text() for t in axis.get_majorticklabels() + axis.get_minorticklabels() if t.get_text()]
    return out


def test_lost_steps_are_spans_never_zeros(lost_runs: dict[str, Trace], tmp_path: Path) -> None:
    base = lost_runs["baseline"]
    lost = np.flatnonzero(base.lost)
    assert lost.size == 7 and np.all(np.diff(lost) == 1)
    assert plotting.lost_spans(base) == [
        pytest.approx((base.t[lost[0]] - 0.005, base.t[lost[-1]] + 0.005)),
    ]
    assert plotting.lost_spans(lost_runs["qp"]) == []
    fig = plotting.plot_error(list(lost_runs.values()), labels=["baseline", "QP"], path=tmp_path / "e.png")
    assert_png(tmp_path / "e.png")
    data = plotting.figure_data(fig)
    assert {p.series for p in data} == {"baseline", "QP"}  # no marker series for the lost steps
    lost_t = set(base.t[base.lost].tolist())
    at_lost = [p.y for p in data if p.series == "baseline" and p.x in lost_t]
    assert len(at_lost) == 7 and all(np.isnan(at_lost))  # a gap, not a zero
    assert not any(p.y == 0.0 and p.x in lost_t for p in data)
    (ax,) = fig.axes
    spans = [patch for patch in ax.patches if not str(patch.get_label()).startswith("_")]
    assert len(spans) == 1 and "marker lost (7 steps" in str(spans[0].get_label())
    x0, x1 = spans[0].get_x(), spans[0].get_x() + spans[0].get_width()
    assert x0 == pytest.approx(base.t[160] - 0.005) and x1 == pytest.approx(base.t[166] + 0.005)
    assert ax.get_ylim()[0] == 0.0
    assert "ΔT = 10 ms" in ax.get_title() and "τ = 0 ms" in ax.get_title()
    # The single-run figures shade the same span once, in grey.
    for plot in (plotting.plot_joints, plotting.plot_limits, plotting.plot_tool_pose):
        f = plot(base)
        labels = [str(p.get_label()) for a in f.axes for p in a.patches]
        assert labels.count("marker lost (7 steps, robot held still)") == len(f.axes)


def _sweep(values: dict[str, float], lost: set[str] = frozenset()) -> list[dict[str, object]]:
    out: list[dict[str, object]] = []
    for ctrl, base in values.items():
        for pts in (1, 3):
            for dt in (0.005, 0.01, 0.1, 1.0):
                err = base + pts + (40.0 / (dt * 1e3) if ctrl.startswith("pinv") else 0.0)
                out.append(
                    {
                        "sequence": "medium",
                        "points": pts,
                        "dt": dt,
                        "controller": ctrl,
                        "max_error_px": err,
                        "lost_steps": 3 if (ctrl in lost and dt == 0.005) else 0,
                    }
                )
    return out


def test_error_vs_dt_dedupes_coinciding_backends() -> None:
    recs = _sweep({"pinv-scale": 20.0, "qp-daqp": 20.0, "qp-proxqp": 20.0, "qp-osqp": 20.0}, lost={"pinv-scale"})
    for r in recs:  # OSQP: the same within its tolerance
        if r["controller"] == "qp-osqp":
            r["max_error_px"] = float(r["max_error_px"]) + 1e-4  # type: ignore[arg-type]
    assert plotting.coinciding_controllers(recs) == [["pinv-scale"], ["qp-daqp", "qp-proxqp", "qp-osqp"]]
    assert plotting.coinciding_controllers(recs, tol=1e-6) == [["pinv-scale"], ["qp-daqp", "qp-proxqp"], ["qp-osqp"]]
    fig = plotting.plot_error_vs_dt(recs)
    assert_units(fig)
    series = {p.series for p in plotting.figure_data(fig)}
    assert series == {
        "pinv-scale, 1 pt",
        "pinv-scale, 3 pt",
        "pinv-scale, 1 pt: marker lost",
        "pinv-scale, 3 pt: marker lost",
        "qp-daqp = qp-proxqp = qp-osqp, 1 pt",
        "qp-daqp = qp-proxqp = qp-osqp, 3 pt",
    }
    (legend,) = fig.legends
    texts = [t.get_text() for t in legend.get_texts()]
    assert texts == [
        "pinv-scale",
        "qp-daqp = qp-proxqp = qp-osqp (coincide)",
        "1 point",
        "3 points",
        "marker lost in that run",
    ]
    # Lost runs are crosses at their own value, not at zero.
    lost = [p for p in plotting.figure_data(fig) if p.series.endswith("marker lost")]
    assert [p.x for p in lost] == [5.0, 5.0] and min(p.y for p in lost) > 20.0
    # A controller that differs on one run is its own group.
    recs[-1]["max_error_px"] = 99.0
    assert len(plotting.coinciding_controllers(recs)) == 3


def test_error_vs_dt_small_range_is_linear_and_plain(traces: dict[str, Trace]) -> None:
    # The slow sequence's maximum over all steps is its start jump: 51.889-51.890 px on every run.
    recs = [
        {"sequence": "slow", "points": p, "dt": dt, "controller": c, "max_error_px": 51.8893 + 3e-4 * (p == 3)}
        for c in ("pinv-scale", "qp-daqp")
        for p in (1, 3)
        for dt in (0.005, 0.05, 1.0)
    ]
    recs += [{**r, "sequence": "fast", "max_error_px": 60.0 if r["dt"] > 0.01 else 400.0} for r in recs]
    fig = plotting.plot_error_vs_dt(recs)
    slow, fast = fig.axes
    assert slow.get_yscale() == "linear" and slow.get_ylim()[0] == 0.0
    assert fast.get_yscale() == "log"
    texts = _tick_texts(fig)
    assert texts and not any("e" in t for t in texts), texts
    assert len(set(_tick_texts_of(slow))) == len(_tick_texts_of(slow))  # no repeated tick labels
    assert plotting.plot_error_vs_dt(recs, logy=True).axes[0].get_yscale() == "log"
    assert plotting.plot_error_vs_dt(recs, logy=False).axes[1].get_yscale() == "linear"
    with pytest.raises(RangeError):
        plotting.plot_error_vs_dt(recs, logy="sometimes")  # type: ignore[arg-type]


def _tick_texts_of(ax: object) -> list[str]:
    return [t.get_text() for t in ax.yaxis.get_majorticklabels() if t.get_text()]  # type: ignore[attr-defined]


def test_log_ticks_share_one_plain_format() -> None:
    times = {"a": np.geomspace(5.0, 2e5, 400).tolist(), "b": np.geomspace(0.05, 30.0, 50).tolist()}
    fig = plotting.plot_solve_times(times)
    texts = _tick_texts(fig)
    assert not any("e" in t or "^" in t for t in texts), texts
    parsed = [float(t.replace("\u2009", "").replace("−", "-")) for t in texts]
    assert 10_000 in parsed and 100_000 in parsed and 0.1 in parsed
    assert "10\u2009000" in texts
    assert "[µs]" in fig.axes[0].get_title()


def test_tool_pose_marks_gimbal_lock(traces: dict[str, Trace]) -> None:
    import dataclasses

    tr = traces["qp"]
    pose = tr.tool_pose.copy()
    # From step 20 on: the other RPY branch (roll + π, −π − pitch, yaw + π) of the same rotation.
    pose[20:, 3] += np.pi
    pose[20:, 4] = -np.pi - pose[20:, 4]
    pose[20:, 5] += np.pi
    pose[:, 3:] = (pose[:, 3:] + np.pi) % (2 * np.pi) - np.pi
    switched = dataclasses.replace(tr, tool_pose=pose)
    assert plotting.rpy_branch_switches(tr.tool_pose).size == 0
    assert plotting.rpy_branch_switches(pose).tolist() == [20]
    with pytest.raises(ShapeError):
        plotting.rpy_branch_switches(pose[:, :3])
    fig = plotting.plot_tool_pose(switched)
    ax_r = fig.axes[1]
    marks = [ln for ln in ax_r.get_lines() if ln.get_label() == "_gimbal_lock"]
    assert len(marks) == 1 and marks[0].get_xdata()[0] == pytest.approx(0.5 * (tr.t[19] + tr.t[20]))
    assert any("gimbal lock" in t.get_text() for t in ax_r.get_legend().get_texts())
    assert any("π/2" in t.get_text() for t in ax_r.texts)
    # The reference line is not data: the CSV keeps its wide layout.
    assert {p.series for p in plotting.figure_data(fig)} == {"x", "y", "z", "roll", "pitch", "yaw"}
    assert "[m]" in fig.axes[0].get_title() and "[rad]" in ax_r.get_title()
    assert not any("gimbal" in t.get_text() for t in plotting.plot_tool_pose(tr).axes[1].get_legend().get_texts())


def test_image_paths_of_a_lost_run(lost_runs: dict[str, Trace], tmp_path: Path) -> None:
    camera = pa10_camera()
    fig = plotting.plot_image_paths(
        list(lost_runs.values()),
        width=camera.width,
        height=camera.height,
        labels=["baseline", "QP"],
        path=tmp_path / "paths.png",
    )
    assert_png(tmp_path / "paths.png")
    assert_units(fig)
    texts = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert {"image border", "baseline", "QP", "target", "start", "last pixel before a loss"} <= set(texts)
    assert "ΔT = 10 ms" in fig.axes[0].get_title()


def test_plot_detection_draws_the_order(tmp_path: Path) -> None:
    cv2 = pytest.importorskip("cv2")
    from qpservo.vision import detect_marker1

    photo = Path(__file__).parent / "data" / "photos" / "marker_color" / "marker_color_01.png"
    image = cv2.imread(str(photo))
    detection = detect_marker1(image)
    fig = plotting.plot_detection(image, detection, path=tmp_path / "detection.png")
    assert (tmp_path / "detection.png").read_bytes()[:8] == PNG_MAGIC
    assert_units(fig)
    (ax,) = fig.axes
    assert [t.get_text() for t in ax.texts] == ["1", "2", "3", "4"]
    data = plotting.figure_data(fig)
    centres = np.array([(p.x, p.y) for p in data if p.series == "centres"])
    assert np.allclose(centres, detection.centres)
    assert len([p for p in ax.patches if p.get_label() != "_ellipse"]) == 1  # one legend entry for 4 ellipses
    grey = plotting.plot_detection(image[:, :, 1], detection.centres)
    assert [t.get_text() for t in grey.axes[0].texts] == ["1", "2", "3", "4"]
    with pytest.raises(ShapeError):
        plotting.plot_detection(image[:, :, :2], detection)
    with pytest.raises(ShapeError):
        plotting.plot_detection(image, np.zeros((4, 3)))


def test_long_titles_wrap_after_a_comma_and_keep_units_whole(traces: dict[str, Trace]) -> None:
    """A title wider than its figure wraps after ", " or ": ", never inside "ΔT = 20 ms"."""
    title = "Image-plane paths [px]: Panda figure-eight, 3 points, ΔT = 20 ms, v_max = 0.5 rad/s, τ = 0 ms"
    fig = plotting.plot_image_paths(list(traces.values()), width=1024, height=768, title=title)
    shown = fig.axes[0].get_title()
    assert "\n" in shown and shown.replace("\n", " ") == title
    assert all(len(line) <= int(fig.get_figwidth() * 10) for line in shown.splitlines())
    assert any("ΔT = 20 ms" in line for line in shown.splitlines())
    short = plotting.plot_error(list(traces.values()), title="Slow, 3 points, ΔT = 10 ms")
    assert short.axes[0].get_title() == "Slow, 3 points, ΔT = 10 ms"
