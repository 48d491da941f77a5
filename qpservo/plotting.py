"""Figures of servo runs (matplotlib, headless).

Every ``plot_*`` function returns a `matplotlib.figure.Figure` built directly (no
``pyplot``, so no global state and no display is needed) and, with ``path=...``, also saves it:
the file's suffix picks the format (``.png`` or ``.svg``). Axes are labelled with units. The
figures only display what a `Trace` (or a list of run records) holds; the
only arithmetic done here is scaling for display (joint limits to ``[-1, 1]``, seconds to
milliseconds, unwrapping angles).

`figure_data` and `figure_to_csv` read back the plotted lines of any of these figures,
so a figure can be saved together with exactly the data it shows.

Importing this module imports matplotlib; ``import qpservo`` does not.
"""

from __future__ import annotations

import csv
from collections.abc import Iterable, Mapping, Sequence
from os import PathLike
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, NamedTuple

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from matplotlib.patches import Rectangle
from matplotlib.ticker import LogFormatter

from .errors import RangeError, ShapeError

if TYPE_CHECKING:
    from .analysis import TrackingPrediction
    from .trace import Trace

__all__ = [
    "FIGURE_FORMATS",
    "PlottedPoint",
    "figure_data",
    "figure_to_csv",
    "plot_error",
    "plot_error_vs_dt",
    "plot_image_paths",
    "plot_joint_motion",
    "plot_joints",
    "plot_limits",
    "plot_prediction",
    "plot_solve_times",
    "plot_tool_pose",
    "save_figure",
]

FIGURE_FORMATS = (".png", ".svg")
"""File suffixes `save_figure` (and every ``path=`` argument) accepts."""

#: Resolution of saved PNG files [dots per inch].
_DPI = 100

#: Keys a record of `plot_error_vs_dt` must have.
_RECORD_KEYS = ("sequence", "points", "dt", "controller")

_PathLike = str | PathLike[str]


class PlottedPoint(NamedTuple):
    """One plotted sample of a figure, as returned by `figure_data`.

    Attributes
    ----------
    panel
        Title of the axes (subplot) the line is drawn in.
    xlabel, ylabel
        The axes' labels, with units.
    series
        The line's legend label.
    x, y
        The sample's coordinates, in the axes' units.
    """

    panel: str
    xlabel: str
    ylabel: str
    series: str
    x: float
    y: float


# ----------------------------------------------------------------------------- helpers


def _new_figure(rows: int, cols: int = 1, *, size: tuple[float, float] = (8.0, 5.0)) -> tuple[Figure, list[Axes]]:
    fig = Figure(figsize=size, layout="constrained")
    grid = fig.subplots(rows, cols, squeeze=False)
    return fig, [ax for row in grid for ax in row]


def _save(fig: Figure, path: _PathLike | None) -> Figure:
    if path is not None:
        save_figure(fig, path)
    return fig


def save_figure(fig: Figure, path: _PathLike) -> Path:
    """Save ``fig`` as PNG or SVG, the format given by the suffix of ``path``.

    Parameters
    ----------
    fig
        The figure.
    path
        Destination ending in ``.png`` or ``.svg``; missing parent folders are created.

    Returns
    -------
    Path
        The path written.

    Raises
    ------
    ShapeError
        If the suffix is not one of `FIGURE_FORMATS`.
    """
    out = Path(path)
    suffix = out.suffix.lower()
    if suffix not in FIGURE_FORMATS:
        raise RangeError(f"path: expected a file name ending in one of {FIGURE_FORMATS}, got {str(path)!r}")
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, format=suffix[1:], dpi=_DPI)
    return out


def _run_label(trace: Trace) -> str:
    p = trace.params
    parts = [str(p.get("solver", "")), str(p.get("sequence", "")), f"{p.get('points', '?')} pt"]
    parts.append(f"ΔT = {trace.dt * 1e3:g} ms")
    return ", ".join(part for part in parts if part)


def _title(fig: Figure, title: str | None, default: str) -> None:
    """The figure's title: the axes title of a one-panel figure, else a title over the panels."""
    text = default if title is None else title
    if len(fig.axes) == 1:
        fig.axes[0].set_title(text)
    else:
        fig.suptitle(text)


def _plain_log_ticks(ax: Axes) -> None:
    """Log axes labelled with plain numbers (5, 10, 100), minor ticks only on short ranges."""
    for axis in (ax.xaxis, ax.yaxis):
        if axis.get_scale() == "log":
            axis.set_major_formatter(LogFormatter(labelOnlyBase=False, minor_thresholds=(1.0, 0.4)))
            axis.set_minor_formatter(LogFormatter(labelOnlyBase=False, minor_thresholds=(1.0, 0.4)))


def _mark_lost(ax: Axes, trace: Trace) -> None:
    """Shade the steps on which the marker was lost (the robot held still)."""
    if not trace.lost.any():
        return
    t = trace.t
    half = 0.5 * trace.dt
    first = True
    for k in np.flatnonzero(trace.lost):
        ax.axvspan(t[k] - half, t[k] + half, color="0.85", zorder=0, label="marker lost" if first else "_lost")
        first = False


# ----------------------------------------------------------------------------- run figures


def plot_image_paths(
    trace_or_traces: Trace | Sequence[Trace],
    *,
    width: float | None = None,
    height: float | None = None,
    labels: Sequence[str] | None = None,
    title: str | None = None,
    path: _PathLike | None = None,
) -> Figure:
    """The tracked points' paths in the image plane: the standard IBVS figure.

    Each point's measured pixels over the run as a line (a gap where it was lost, the last pixel
    seen marked with an ×), its target as a cross, and the image border as a rectangle.

    Parameters
    ----------
    trace_or_traces
        One run, or several to overlay (same points).
    width, height
        The image size [px], to draw its border; None draws none (a normalised camera).
    labels
        One label per run (default: each run's solver).
    title
        Figure title.
    path
        Save here too (``.png`` or ``.svg``).

    Returns
    -------
    Figure
        u to the right and v down, as in the image [px].
    """
    traces = [trace_or_traces] if not isinstance(trace_or_traces, Sequence) else list(trace_or_traces)
    if not traces:
        raise ShapeError("trace_or_traces: expected at least one trace")
    names = [str(t.params.get("solver", f"run {i}")) for i, t in enumerate(traces)] if labels is None else list(labels)
    if len(names) != len(traces):
        raise ShapeError(f"labels: expected {len(traces)} labels, one per trace, got {len(names)}")
    fig, (ax,) = _new_figure(1, size=(7.0, 5.5))
    unit = "px" if width is not None else "normalised"
    if width is not None and height is not None:
        ax.add_patch(
            Rectangle((-0.5, -0.5), width, height, fill=False, edgecolor="0.3", linewidth=1.2, label="image border")
        )
    colours = [f"C{i}" for i in range(10)]
    for i, (trace, name) in enumerate(zip(traces, names, strict=True)):
        colour = colours[i % len(colours)]
        for j in range(trace.pixels.shape[1]):
            uv = trace.pixels[:, j, :]
            ax.plot(uv[:, 0], uv[:, 1], color=colour, linewidth=1.0, label=name if j == 0 else "_path")
            seen = np.flatnonzero(np.isfinite(uv[:, 0]))
            if seen.size and seen[-1] < uv.shape[0] - 1:
                ax.plot(*uv[seen[-1]], marker="x", color=colour, markersize=8, label="_lost")
    target = traces[0].target
    ax.plot(target[:, 0], target[:, 1], linestyle="none", marker="+", markersize=14, color="k", label="target")
    ax.set_xlabel(f"u [{unit}]")
    ax.set_ylabel(f"v [{unit}]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.invert_yaxis()
    if any(t.lost.any() for t in traces):
        ax.plot([], [], marker="x", linestyle="none", color="0.3", label="last pixel before a loss")
    ax.legend(loc="best", fontsize="small")
    _title(fig, title, f"Image-plane paths: {_run_label(traces[0])}")
    return _save(fig, path)


def plot_joint_motion(
    trace_or_traces: Trace | Sequence[Trace],
    joint: int,
    *,
    labels: Sequence[str] | None = None,
    title: str | None = None,
    path: _PathLike | None = None,
) -> Figure:
    """One joint's position, velocity and acceleration over time, against their limits.

    The acceleration is the trace's ``(v_k − v_{k−1}) / dt`` (v = 0 before the first step).

    Parameters
    ----------
    trace_or_traces
        One run, or several to overlay (same robot).
    joint
        Index of the joint (0-based).
    labels
        One label per run (default: each run's solver).
    title
        Figure title.
    path
        Save here too.

    Returns
    -------
    Figure
        Three panels: q [rad], v [rad/s], a [rad/s²], the limits dashed; steps without a
        measurement shaded.
    """
    traces = [trace_or_traces] if not isinstance(trace_or_traces, Sequence) else list(trace_or_traces)
    if not traces:
        raise ShapeError("trace_or_traces: expected at least one trace")
    n = traces[0].dq.shape[1]
    if not 0 <= int(joint) < n:
        raise RangeError(f"joint: expected an index in [0, {n}), got {joint}")
    names = [str(t.params.get("solver", f"run {i}")) for i, t in enumerate(traces)] if labels is None else list(labels)
    if len(names) != len(traces):
        raise ShapeError(f"labels: expected {len(traces)} labels, one per trace, got {len(names)}")
    fig, axes = _new_figure(3, size=(8.0, 7.0))
    first = traces[0]
    limits = (
        (first.q_min[joint], first.q_max[joint], f"q{joint + 1} [rad]"),
        (-first.v_max[joint], first.v_max[joint], f"v{joint + 1} [rad/s]"),
        (
            -(first.a_max[joint] if first.a_max is not None else np.inf),
            first.a_max[joint] if first.a_max is not None else np.inf,
            f"a{joint + 1} [rad/s²]",
        ),
    )
    spans = [[np.inf, -np.inf] for _ in axes]
    for i, (trace, name) in enumerate(zip(traces, names, strict=True)):
        series = (trace.q[:, joint], trace.joint_velocity[:, joint], trace.acceleration[:, joint])
        for ax, y, span in zip(axes, series, spans, strict=True):
            ax.plot(trace.t, y, color=f"C{i}", linewidth=1.0, label=name)
            span[0], span[1] = min(span[0], float(np.nanmin(y))), max(span[1], float(np.nanmax(y)))
    for ax, (lo, hi, label), (dmin, dmax) in zip(axes, limits, spans, strict=True):
        # Show the data, and each limit that lies near it (a far limit would squash the data).
        reach = 0.5 * max(dmax - dmin, 1e-9)
        shown = [v for v in (lo, hi) if np.isfinite(v) and dmin - reach <= v <= dmax + reach]
        for value in shown:
            ax.axhline(
                value, color="0.3", linestyle="--", linewidth=0.9, label="limit" if value == shown[-1] else "_limit"
            )
        top, bottom = max([dmax, *shown]), min([dmin, *shown])
        pad = 0.05 * max(top - bottom, 1e-9)
        ax.set_ylim(bottom - pad, top + pad)
        ax.set_ylabel(label)
        _mark_lost(ax, first)
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("t [s]")
    axes[0].legend(loc="best", fontsize="small")
    _title(fig, title, f"Joint {joint + 1} against its limits: {_run_label(first)}")
    return _save(fig, path)


def plot_joints(trace: Trace, *, title: str | None = None, path: _PathLike | None = None) -> Figure:
    """Joint configuration over time, one line a joint.

    Parameters
    ----------
    trace
        The run.
    title
        Figure title; default names the solver, sequence, point set and ΔT.
    path
        Save the figure there (``.png`` or ``.svg``).

    Returns
    -------
    Figure
        One axes: ``q_i`` [rad] against t [s].
    """
    fig, (ax,) = _new_figure(1)
    for i in range(trace.q.shape[1]):
        ax.plot(trace.t, trace.q[:, i], label=f"q{i + 1}")
    _mark_lost(ax, trace)
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("joint position q [rad]")
    ax.grid(True, alpha=0.3)
    ax.legend(loc="center left", bbox_to_anchor=(1.0, 0.5))
    _title(fig, title, f"Joint configurations ({_run_label(trace)})")
    return _save(fig, path)


def plot_tool_pose(trace: Trace, *, title: str | None = None, path: _PathLike | None = None) -> Figure:
    """Tool position and RobWork roll, pitch, yaw over time.

    The angles are unwrapped (`numpy.unwrap`) so a roll near ±π, which RobWork's RPY
    reports as jumps between −π and π, is drawn as the continuous angle it is. Unwrapping cannot
    remove the other discontinuity of RPY angles: where the pitch passes ±π/2 (gimbal lock) the
    representation switches to ``(roll ± π, ±π − pitch, yaw ± π)``, so roll and yaw jump by π and
    the pitch turns back, although the tool turns smoothly.

    Parameters
    ----------
    trace
        The run.
    title
        Figure title; default names the solver, sequence, point set and ΔT.
    path
        Save the figure there (``.png`` or ``.svg``).

    Returns
    -------
    Figure
        Two axes: x, y, z [m] and roll, pitch, yaw [rad] (unwrapped) against t [s].
    """
    fig, (ax_p, ax_r) = _new_figure(2, size=(8.0, 6.0))
    pose = trace.tool_pose
    for i, name in enumerate(("x", "y", "z")):
        ax_p.plot(trace.t, pose[:, i], label=name)
    angles = np.unwrap(pose[:, 3:], axis=0)
    for i, name in enumerate(("roll", "pitch", "yaw")):
        ax_r.plot(trace.t, angles[:, i], label=name)
    ax_p.set_title("Tool position (world frame)")
    ax_p.set_ylabel("position [m]")
    ax_r.set_title("Tool orientation (RobWork RPY, unwrapped)")
    ax_r.set_ylabel("angle [rad]")
    for ax in (ax_p, ax_r):
        _mark_lost(ax, trace)
        ax.set_xlabel("time t [s]")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="center left", bbox_to_anchor=(1.0, 0.5))
    _title(fig, title, f"Tool pose ({_run_label(trace)})")
    return _save(fig, path)


def plot_limits(trace: Trace, *, title: str | None = None, path: _PathLike | None = None) -> Figure:
    """Joint positions and velocities scaled to their limits, so ±1 is the limit.

    Positions are scaled as ``(2q − (q_min + q_max)) / (q_max − q_min)`` and velocities as
    ``dq / (ΔT − τ) / v_max`` (``trace.joint_velocity / trace.v_max``), joint by joint, against the
    limits the run was checked with.

    Parameters
    ----------
    trace
        The run.
    title
        Figure title; default names the solver, sequence, point set and ΔT.
    path
        Save the figure there (``.png`` or ``.svg``).

    Returns
    -------
    Figure
        Two axes (position, velocity), dimensionless [-1 … 1] against t [s].
    """
    fig, (ax_q, ax_v) = _new_figure(2, size=(8.0, 6.0))
    span = trace.q_max - trace.q_min
    with np.errstate(divide="ignore", invalid="ignore"):
        q_scaled = (2.0 * trace.q - (trace.q_min + trace.q_max)) / span
        v_scaled = trace.joint_velocity / trace.v_max
    for i in range(trace.q.shape[1]):
        ax_q.plot(trace.t, q_scaled[:, i], label=f"q{i + 1}")
        ax_v.plot(trace.t, v_scaled[:, i], label=f"q{i + 1}")
    ax_q.set_title("Joint positions: (2q − (q_min + q_max)) / (q_max − q_min)")
    ax_q.set_ylabel("scaled position [-]")
    ax_v.set_title("Joint velocities: dq / (ΔT − τ) / v_max")
    ax_v.set_ylabel("scaled velocity [-]")
    for ax in (ax_q, ax_v):
        for bound in (-1.0, 1.0):
            ax.axhline(bound, color="k", linestyle="--", linewidth=0.8, label="_limit")
        _mark_lost(ax, trace)
        ax.set_xlabel("time t [s]")
        ax.set_ylim(-1.15, 1.15)
        ax.grid(True, alpha=0.3)
        ax.legend(loc="center left", bbox_to_anchor=(1.0, 0.5))
    _title(fig, title, f"Joint limits ({_run_label(trace)})")
    return _save(fig, path)


def plot_error(
    trace_or_traces: Trace | Sequence[Trace],
    labels: Sequence[str] | None = None,
    *,
    logy: bool = False,
    title: str | None = None,
    path: _PathLike | None = None,
) -> Figure:
    """Pixel error ``e_k`` (``trace.step_error``: the largest point error) over time, runs overlaid.

    Steps where the marker was lost have no error and leave a gap in their line; they are
    marked with crosses on the time axis. Runs cycle through four line styles, so identical runs
    stay distinguishable.

    Parameters
    ----------
    trace_or_traces
        One run or several.
    labels
        One legend label per run; default names each run's solver, sequence, points and ΔT.
    logy
        Logarithmic error axis.
    title
        Figure title.
    path
        Save the figure there (``.png`` or ``.svg``).

    Returns
    -------
    Figure
        One axes: e_k [px] against t [s].

    Raises
    ------
    ShapeError
        If the number of labels differs from the number of runs, or no run is given.
    """
    traces = [trace_or_traces] if not isinstance(trace_or_traces, Sequence) else list(trace_or_traces)
    if not traces:
        raise ShapeError("trace_or_traces: expected at least one trace")
    names = [_run_label(tr) for tr in traces] if labels is None else list(labels)
    if len(names) != len(traces):
        raise ShapeError(f"labels: expected {len(traces)} labels, one per trace, got {len(names)}")
    fig, (ax,) = _new_figure(1)
    styles = ["-", "--", ":", "-."]  # overlapping runs stay visible
    for i, (tr, name) in enumerate(zip(traces, names, strict=True)):
        (line,) = ax.plot(tr.t, tr.step_error, label=name, linestyle=styles[i % len(styles)])
        if tr.lost.any():
            ax.plot(
                tr.t[tr.lost],
                np.zeros(int(tr.lost.sum())),
                linestyle="none",
                marker="x",
                color=line.get_color(),
                label=f"{name}: marker lost",
            )
    if logy:
        ax.set_yscale("symlog", linthresh=1.0)
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("pixel error e_k [px]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small")
    _title(fig, title, "Pixel error over time")
    return _save(fig, path)


def plot_prediction(
    trace: Trace,
    prediction: TrackingPrediction,
    *,
    point: int = 0,
    title: str | None = None,
    path: _PathLike | None = None,
) -> Figure:
    """Simulated error against the loop analysis' prediction.

    With a two-column prediction (``e`` of shape ``(K, 2)``: the ``u`` and ``v`` error of one
    point, ``target − pixel``, from `qpservo.analysis.predicted_tracking_error`) each
    coordinate gets its own axes and is compared with ``trace.target − trace.pixels`` of
    ``point``; a one-column prediction is compared with ``trace.step_error`` (so pass a
    prediction of the error's magnitude then). The quasi-static ``e_ss = w/λ`` is drawn dotted.

    Parameters
    ----------
    trace
        The simulated run.
    prediction
        `qpservo.analysis.TrackingPrediction` (``t``, ``e``, ``e_ss``) with one row a step.
    point
        Which tracked point the two-column prediction is for.
    title
        Figure title.
    path
        Save the figure there (``.png`` or ``.svg``).

    Returns
    -------
    Figure
        One or two axes: error [px] against t [s].

    Raises
    ------
    ShapeError
        If the prediction has another number of steps than the trace, or more than two columns,
        or ``point`` is out of range.
    """
    e_pred = np.asarray(prediction.e, dtype=float)
    e_ss = np.asarray(prediction.e_ss, dtype=float)
    if e_pred.shape[0] != trace.steps:
        raise ShapeError(f"prediction: expected {trace.steps} steps like the trace, got {e_pred.shape[0]}")
    if e_pred.ndim == 1:
        sims = [trace.step_error]
        preds, ss = [e_pred], [e_ss]
        names = ["pixel error e_k [px]"]
    elif e_pred.ndim == 2 and e_pred.shape[1] == 2:
        if not 0 <= point < trace.pixels.shape[1]:
            raise ShapeError(f"point: expected an index in [0, {trace.pixels.shape[1]}), got {point}")
        err = trace.target[point] - trace.pixels[:, point, :]
        sims = [err[:, 0], err[:, 1]]
        preds, ss = [e_pred[:, 0], e_pred[:, 1]], [e_ss[:, 0], e_ss[:, 1]]
        names = ["u error (u* − u) [px]", "v error (v* − v) [px]"]
    else:
        raise ShapeError(f"prediction.e: expected shape ({trace.steps},) or ({trace.steps}, 2), got {e_pred.shape}")
    fig, axes = _new_figure(len(sims), size=(8.0, 3.0 * len(sims) + 0.5))
    t_pred = np.asarray(prediction.t, dtype=float)
    for ax, sim, pred, steady, name in zip(axes, sims, preds, ss, names, strict=True):
        ax.plot(trace.t, sim, label="simulated", linewidth=2.0, alpha=0.6)
        ax.plot(t_pred, pred, label="predicted (linear loop)", linestyle="--")
        ax.plot(t_pred, steady, label="e_ss = w/λ", linestyle=":", color="k", linewidth=0.8)
        ax.set_title(name.split(" [")[0])
        ax.set_xlabel("time t [s]")
        ax.set_ylabel(name)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize="small")
    _title(fig, title, f"Simulated vs predicted error ({_run_label(trace)}, λ = {trace.params.get('gain', '?')})")
    return _save(fig, path)


# ----------------------------------------------------------------------------- sweep figure


def plot_error_vs_dt(
    records: Iterable[Mapping[str, Any]],
    *,
    key: str = "max_error_px",
    sequences: Sequence[str] | None = None,
    logx: bool = True,
    logy: bool = True,
    title: str | None = None,
    path: _PathLike | None = None,
) -> Figure:
    """Maximum pixel error against the control period ΔT, one subplot a sequence.

    Each ``(controller, points)`` pair is one line (colour: controller, line style: point set).
    Runs in which the marker was lost (``lost_steps > 0`` in the record) are marked with a cross:
    their maximum covers only the steps on which the marker was seen.

    Parameters
    ----------
    records
        One mapping a run: the keys of `Trace.summary` (at least ``key``) plus
        ``sequence`` (str), ``points`` (int), ``dt`` [s] and ``controller`` (str).
    key
        The record value to plot [px], e.g. ``"max_error_px"`` or ``"max_error_after_start_px"``.
    sequences
        Sequences to show, in order; default the sequences in the records, in order of appearance.
    logx, logy
        Logarithmic ΔT and error axes.
    title
        Figure title.
    path
        Save the figure there (``.png`` or ``.svg``).

    Returns
    -------
    Figure
        One axes a sequence: error [px] against ΔT [ms].

    Raises
    ------
    ShapeError
        If there are no records or a record lacks a needed key.
    """
    rows = list(records)
    if not rows:
        raise ShapeError("records: expected at least one run record")
    for i, row in enumerate(rows):
        missing = [k for k in (*_RECORD_KEYS, key) if k not in row]
        if missing:
            raise ShapeError(f"records[{i}]: missing keys {missing}")
    seqs = list(dict.fromkeys(str(r["sequence"]) for r in rows)) if sequences is None else list(sequences)
    controllers = list(dict.fromkeys(str(r["controller"]) for r in rows))
    point_sets = sorted({int(r["points"]) for r in rows})
    colours = {c: f"C{i}" for i, c in enumerate(controllers)}
    styles = ["-", "--", ":", "-."]
    fig, axes = _new_figure(1, len(seqs), size=(4.2 * len(seqs) + 1.0, 4.2))
    for ax, seq in zip(axes, seqs, strict=True):
        for ctrl in controllers:
            for j, pts in enumerate(point_sets):
                sel = [
                    r
                    for r in rows
                    if str(r["sequence"]) == seq and str(r["controller"]) == ctrl and int(r["points"]) == pts
                ]
                if not sel:
                    continue
                sel.sort(key=lambda r: float(r["dt"]))
                dt_ms = np.array([float(r["dt"]) * 1e3 for r in sel])
                err = np.array([float(r[key]) for r in sel])
                name = f"{ctrl}, {pts} pt"
                ax.plot(dt_ms, err, color=colours[ctrl], linestyle=styles[j % len(styles)], marker=".", label=name)
                lost = np.array([int(r.get("lost_steps", 0)) > 0 for r in sel])
                if lost.any():
                    ax.plot(
                        dt_ms[lost],
                        err[lost],
                        linestyle="none",
                        marker="x",
                        markersize=7,
                        color=colours[ctrl],
                        label=f"{name}: marker lost",
                    )
        if logx:
            ax.set_xscale("log")
        if logy:
            ax.set_yscale("log")
        _plain_log_ticks(ax)
        ax.set_title(f"{seq} sequence")
        ax.set_xlabel("control period ΔT [ms]")
        ax.set_ylabel(f"{key.removesuffix('_px').replace('_', ' ')} [px]")
        ax.grid(True, which="both", alpha=0.3)
    handles: dict[str, Any] = {}
    for ax in axes:
        for handle, label in zip(*ax.get_legend_handles_labels(), strict=True):
            handles.setdefault(label, handle)
    fig.legend(list(handles.values()), list(handles), fontsize="small", loc="outside right center")
    fig.suptitle("Maximum pixel error against the control period" if title is None else title)
    return _save(fig, path)


def plot_solve_times(
    solve_times: Mapping[str, Sequence[float]],
    *,
    logx: bool = True,
    title: str | None = None,
    path: _PathLike | None = None,
) -> Figure:
    """Distribution of per-step solve times, one line a controller (empirical CDF).

    Parameters
    ----------
    solve_times
        Controller name -> solve times of its steps [µs] (for example ``trace.solve_time * 1e6`` of
        the solved steps of its runs). Controllers without times are left out.
    logx
        Logarithmic time axis.
    title
        Figure title.
    path
        Save the figure there (``.png`` or ``.svg``).

    Returns
    -------
    Figure
        One axes: fraction of steps solved within t [-] against the solve time t [µs]; the median
        is where a line crosses 0.5.
    """
    fig, (ax,) = _new_figure(1)
    drawn = 0
    for name, values in solve_times.items():
        times = np.sort(np.asarray(values, dtype=float).ravel())
        times = times[np.isfinite(times)]
        if times.size == 0:
            continue
        fraction = np.arange(1, times.size + 1) / times.size
        ax.step(times, fraction, where="post", label=f"{name} ({times.size} steps)")
        drawn += 1
    if drawn == 0:
        ax.text(0.5, 0.5, "no solved steps", transform=ax.transAxes, ha="center", va="center")
    elif logx:
        ax.set_xscale("log")
        _plain_log_ticks(ax)
    ax.axhline(0.5, color="k", linestyle=":", linewidth=0.8, label="_median")
    ax.set_xlabel("solve time [µs]")
    ax.set_ylabel("fraction of steps solved within [-]")
    ax.set_ylim(0.0, 1.02)
    ax.grid(True, which="both", alpha=0.3)
    if drawn:
        ax.legend(fontsize="small", loc="lower right")
    _title(fig, title, "Solve time per step")
    return _save(fig, path)


# ----------------------------------------------------------------------------- data export


def figure_data(fig: Figure) -> list[PlottedPoint]:
    """Every sample of every labelled line of ``fig``, in drawing order.

    Reference lines (the ±1 limits) and shading (lost steps) are left out: lines whose label
    starts with ``_`` are matplotlib's unlabelled artists.

    Parameters
    ----------
    fig
        A figure from this module (or any figure with 2-D line plots).

    Returns
    -------
    list of PlottedPoint
        ``(panel, xlabel, ylabel, series, x, y)`` one a sample.
    """
    out: list[PlottedPoint] = []
    for ax in fig.axes:
        panel, xl, yl = ax.get_title(), ax.get_xlabel(), ax.get_ylabel()
        for line in ax.get_lines():
            if not isinstance(line, Line2D):
                continue
            label = str(line.get_label())
            if label.startswith("_"):
                continue
            xs = np.asarray(line.get_xdata(), dtype=float)
            ys = np.asarray(line.get_ydata(), dtype=float)
            out.extend(PlottedPoint(panel, xl, yl, label, float(x), float(y)) for x, y in zip(xs, ys, strict=True))
    return out


def _number(value: float) -> str:
    return "nan" if np.isnan(value) else f"{value:.10g}"


def figure_to_csv(fig: Figure, path: _PathLike, *, layout: Literal["auto", "wide", "long"] = "auto") -> Path:
    """Write the plotted data of ``fig`` (`figure_data`) to a CSV file.

    Two layouts:

    * ``"wide"``: one row an x value, one column a line: ``<xlabel>, <panel>: <series> [<unit>], ...``
      (the panel only when the figure has several).
      Needs every line of the figure to share the same x samples (a run's time axis).
    * ``"long"``: one row a plotted sample, columns ``panel, xlabel, ylabel, series, x, y``.

    ``"auto"`` picks ``"wide"`` when the lines share their x samples, else ``"long"``. NaN samples
    (gaps) are written as ``nan``; numbers with 10 significant digits.

    Parameters
    ----------
    fig
        The figure.
    path
        Destination CSV file; missing parent folders are created.
    layout
        ``"auto"``, ``"wide"`` or ``"long"``.

    Returns
    -------
    Path
        The path written.

    Raises
    ------
    ShapeError
        If ``layout="wide"`` and the lines do not share their x samples, or ``layout`` is unknown.
    """
    if layout not in ("auto", "wide", "long"):
        raise RangeError(f"layout: expected 'auto', 'wide' or 'long', got {layout!r}")
    columns: dict[tuple[str, str, str, str], tuple[list[float], list[float]]] = {}
    for p in figure_data(fig):
        xs, ys = columns.setdefault((p.panel, p.xlabel, p.ylabel, p.series), ([], []))
        xs.append(p.x)
        ys.append(p.y)
    series = [(key, np.asarray(xs, dtype=float), np.asarray(ys, dtype=float)) for key, (xs, ys) in columns.items()]
    shared = bool(series) and all(
        x.shape == series[0][1].shape and np.array_equal(x, series[0][1], equal_nan=True) for _, x, _ in series
    )
    if layout == "wide" and not shared:
        raise ShapeError("layout: 'wide' needs every line of the figure to share its x samples; use 'long'")
    out = Path(path)
    out.parent.mkdir(parents=True, exist_ok=True)
    with out.open("w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        if shared and layout != "long":
            xlabels = list(dict.fromkeys(key[1] for key, _, _ in series))
            header = [" / ".join(xlabels)]
            several_panels = len({key[0] for key, _, _ in series}) > 1
            for (panel, _, ylabel, name), _, _ in series:
                unit = ylabel[ylabel.rfind("[") :] if "[" in ylabel else ""
                prefix = f"{panel}: " if several_panels else ""
                header.append(f"{prefix}{name} {unit}".rstrip())
            writer.writerow(header)
            x0 = series[0][1]
            for i in range(x0.shape[0]):
                writer.writerow([_number(x0[i]), *(_number(y[i]) for _, _, y in series)])
        else:
            writer.writerow(PlottedPoint._fields)
            for (panel, xlabel, ylabel, name), x_values, y_values in series:
                for x, y in zip(x_values, y_values, strict=True):
                    writer.writerow([panel, xlabel, ylabel, name, _number(x), _number(y)])
    return out
