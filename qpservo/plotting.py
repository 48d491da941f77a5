"""Figures of servo runs (matplotlib, headless).

Every ``plot_*`` function returns a `matplotlib.figure.Figure` built directly (no
``pyplot``, so no global state and no display is needed) and, with ``path=...``, also saves it:
the file's suffix picks the format (``.png`` or ``.svg``). Axes and titles carry units. The
figures only display what a `Trace` (or a list of run records) holds; the
only arithmetic done here is scaling for display (joint limits to ``[-1, 1]``, seconds to
milliseconds, unwrapping angles) and finding what to mark (`lost_spans`: steps without a
measurement, shaded, never drawn as a zero error; `rpy_branch_switches`: the gimbal-lock jumps of
RPY angles; `coinciding_controllers`: sweeps that coincide, drawn once).

`figure_data` and `figure_to_csv` read back the plotted lines of any of these figures,
so a figure can be saved together with exactly the data it shows. `plot_detection` draws a marker
detection on its image; `animate_run` (from `qpservo.animation`) animates runs as GIF or MP4.

Importing this module imports matplotlib; ``import qpservo`` does not.
"""

from __future__ import annotations

import csv
import re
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
from numpy.typing import ArrayLike

from .animation import animate_run
from .errors import RangeError, ShapeError

if TYPE_CHECKING:
    from .analysis import TrackingPrediction
    from .trace import Trace

__all__ = [
    "FIGURE_FORMATS",
    "PlottedPoint",
    "animate_run",
    "coinciding_controllers",
    "figure_data",
    "figure_to_csv",
    "lost_spans",
    "plot_detection",
    "plot_error",
    "plot_error_vs_dt",
    "plot_image_paths",
    "plot_joint_motion",
    "plot_joints",
    "plot_limits",
    "plot_prediction",
    "plot_solve_times",
    "plot_tool_pose",
    "rpy_branch_switches",
    "save_figure",
]

FIGURE_FORMATS = (".png", ".svg")
"""File suffixes `save_figure` (and every ``path=`` argument) accepts."""

#: Resolution of saved PNG files [dots per inch].
_DPI = 100

#: Legend text of the gimbal-lock marks of `plot_tool_pose`.
_GIMBAL_LOCK_LABEL = "gimbal lock:\nRPY switches branch"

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
    if "tau" in p:
        parts.append(f"τ = {_tau_text(p['tau'])}")
    return ", ".join(part for part in parts if part)


def _wrap_title(text: str, width: int) -> str:
    """``text`` on lines of at most about ``width`` characters, broken only after ", " or ": "
    (so a quantity and its unit, "ΔT = 10 ms", stay on one line)."""
    if len(text) <= width or "\n" in text:
        return text
    pieces = re.split(r"(?<=[,:]) ", text)
    lines = [pieces[0]]
    for piece in pieces[1:]:
        if len(lines[-1]) + 1 + len(piece) <= width:
            lines[-1] += " " + piece
        else:
            lines.append(piece)
    return "\n".join(lines)


def _title(fig: Figure, title: str | None, default: str) -> None:
    """The figure's title: the axes title of a one-panel figure, else a title over the panels.

    A title longer than the figure is wide is wrapped after a comma or a colon.
    """
    text = _wrap_title(default if title is None else title, int(fig.get_figwidth() * 10))
    if len(fig.axes) == 1:
        fig.axes[0].set_title(text)
    else:
        fig.suptitle(text)


def _plain_number(x: float, span: float) -> str:
    """``x`` as a plain decimal (5, 0.02, 1000, 10 000), with enough decimals to tell apart ticks ``span`` apart."""
    if x == 0.0:
        return "0"
    decimals = 0
    if 0.0 < span < 10.0:
        decimals = max(decimals, 1 - int(np.floor(np.log10(span))))
    if abs(x) < 1.0:
        decimals = max(decimals, 1 - int(np.floor(np.log10(abs(x)))))
    text = f"{x:.{min(decimals, 12)}f}"
    if "." in text:
        text = text.rstrip("0").rstrip(".")
    whole, dot, frac = text.partition(".")
    if abs(x) >= 10_000:  # digits grouped by a thin space: 10 000, 100 000
        sign = "−" if whole.startswith("-") else ""
        digits = whole.lstrip("-")
        groups = [digits[max(0, i - 3) : i] for i in range(len(digits), 0, -3)][::-1]
        whole = sign + "\u2009".join(groups)
    return whole + dot + frac


class _PlainLogFormatter(LogFormatter):
    """Log-axis labels in one format, plain numbers: 5, 10, 100, 1000, 10 000 (never 1e4 or 5.189e1)."""

    def _num_to_string(self, x: float, vmin: float, vmax: float) -> str:
        return _plain_number(float(x), float(vmax - vmin))


def _plain_log_ticks(ax: Axes) -> None:
    """Log axes labelled with plain numbers (5, 10, 100, 10 000), minor ticks only on short ranges."""
    for axis in (ax.xaxis, ax.yaxis):
        if axis.get_scale() == "log":
            axis.set_major_formatter(_PlainLogFormatter(labelOnlyBase=False, minor_thresholds=(1.0, 0.4)))
            axis.set_minor_formatter(_PlainLogFormatter(labelOnlyBase=False, minor_thresholds=(1.0, 0.4)))


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """``(first, last)`` step indices of each run of consecutive True entries of ``mask``."""
    flags = np.asarray(mask, dtype=bool).ravel()
    if not flags.any():
        return []
    edges = np.diff(np.concatenate(([0], flags.astype(np.int8), [0])))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1) - 1
    return list(zip(starts.tolist(), stops.tolist(), strict=True))


def lost_spans(trace: Trace) -> list[tuple[float, float]]:
    """The time spans on which a run had no measurement (``trace.lost``), consecutive steps merged.

    Parameters
    ----------
    trace
        The run.

    Returns
    -------
    list of (float, float)
        ``(start, end)`` [s] of each span: from half a period before its first lost step to half a
        period after its last, so a span covers its steps' samples.
    """
    half = 0.5 * trace.dt
    return [(float(trace.t[a] - half), float(trace.t[b] + half)) for a, b in _runs(trace.lost)]


def _mark_lost(ax: Axes, trace: Trace, *, color: str = "0.8", label: str | None = None, alpha: float = 1.0) -> None:
    """Shade the spans on which the marker was lost (the robot held still); one legend entry."""
    spans = lost_spans(trace)
    if not spans:
        return
    n = int(np.count_nonzero(trace.lost))
    text = f"marker lost ({n} steps, robot held still)" if label is None else label
    for i, (start, end) in enumerate(spans):
        ax.axvspan(start, end, color=color, alpha=alpha, zorder=0, linewidth=0, label=text if i == 0 else "_lost")


def _tau_text(tau: Any) -> str:
    """A run's compute time τ with its unit: ``"2 ms"``, or ``"measured"``."""
    if isinstance(tau, str):
        return tau
    try:
        return f"{float(tau) * 1e3:g} ms"
    except (TypeError, ValueError):
        return str(tau)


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

    Each point's measured pixels over the run as a line (its first pixel circled, a gap where it
    was lost, the last pixel seen marked with an ×), its target as a cross, and the image border as
    a rectangle.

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
            if seen.size:
                ax.plot(*uv[seen[0]], marker="o", mfc="none", color=colour, markersize=6, label="_start")
            if seen.size and seen[-1] < uv.shape[0] - 1:
                ax.plot(*uv[seen[-1]], marker="x", color=colour, markersize=8, label="_lost")
    target = traces[0].target
    ax.plot(target[:, 0], target[:, 1], linestyle="none", marker="+", markersize=14, color="k", label="target")
    ax.set_xlabel(f"u [{unit}]")
    ax.set_ylabel(f"v [{unit}]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.invert_yaxis()
    ax.plot([], [], marker="o", mfc="none", linestyle="none", color="0.3", label="start")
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
        Three panels: q [rad], v [rad/s], a [rad/s²], the limits dashed (±v_max always; the
        position and acceleration limits where they lie near the data); steps without a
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
    # (lower, upper, y label, drawn even when far from the data)
    limits = (
        (first.q_min[joint], first.q_max[joint], f"q{joint + 1} [rad]", False),
        (-first.v_max[joint], first.v_max[joint], f"v{joint + 1} [rad/s]", True),
        (
            -(first.a_max[joint] if first.a_max is not None else np.inf),
            first.a_max[joint] if first.a_max is not None else np.inf,
            f"a{joint + 1} [rad/s²]",
            False,
        ),
    )
    spans = [[np.inf, -np.inf] for _ in axes]
    for i, (trace, name) in enumerate(zip(traces, names, strict=True)):
        series = (trace.q[:, joint], trace.joint_velocity[:, joint], trace.acceleration[:, joint])
        for ax, y, span in zip(axes, series, spans, strict=True):
            ax.plot(trace.t, y, color=f"C{i}", linewidth=1.0, label=name)
            span[0], span[1] = min(span[0], float(np.nanmin(y))), max(span[1], float(np.nanmax(y)))
    for ax, (lo, hi, label, always), (dmin, dmax) in zip(axes, limits, spans, strict=True):
        # Show the data, and each limit that lies near it (a far limit would squash the data); the
        # velocity box is the scale the v panel is read against, so ±v_max is always shown.
        reach = 0.5 * max(dmax - dmin, 1e-9)
        shown = [v for v in (lo, hi) if np.isfinite(v) and (always or dmin - reach <= v <= dmax + reach)]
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


def rpy_branch_switches(tool_pose: ArrayLike) -> np.ndarray:
    """Steps at which the RobWork roll-pitch-yaw angles switch branch (the gimbal lock at pitch ±π/2).

    After unwrapping (`numpy.unwrap`) the roll and yaw of a smoothly turning tool change little
    from one step to the next, except where the pitch passes ±π/2: there the representation
    switches to ``(roll ± π, ±π − pitch, yaw ± π)``, and roll or yaw jumps by about π.

    Parameters
    ----------
    tool_pose
        ``(K, 6)`` x, y, z [m], roll, pitch, yaw [rad] per step (`Trace.tool_pose`).

    Returns
    -------
    numpy.ndarray
        ``(J,)`` int: the steps k at which the switch happens, between step k − 1 and step k.
    """
    pose = np.asarray(tool_pose, dtype=float)
    if pose.ndim != 2 or pose.shape[1] != 6:
        raise ShapeError(f"tool_pose: expected shape (K, 6), got {pose.shape}")
    if pose.shape[0] < 2:
        return np.zeros(0, dtype=np.int64)
    angles = np.unwrap(pose[:, 3:], axis=0)
    jump = np.abs(np.diff(angles[:, [0, 2]], axis=0)).max(axis=1) > 0.5 * np.pi
    return (np.flatnonzero(jump) + 1).astype(np.int64)


def plot_tool_pose(trace: Trace, *, title: str | None = None, path: _PathLike | None = None) -> Figure:
    """Tool position and RobWork roll, pitch, yaw over time, the gimbal-lock switches marked.

    The angles are unwrapped (`numpy.unwrap`) so a roll near ±π, which RobWork's RPY
    reports as jumps between −π and π, is drawn as the continuous angle it is. Unwrapping cannot
    remove the other discontinuity of RPY angles: where the pitch passes ±π/2 (gimbal lock) the
    representation switches to ``(roll ± π, ±π − pitch, yaw ± π)``, so roll and yaw jump by π and
    the pitch turns back, although the tool turns smoothly. Those steps (`rpy_branch_switches`)
    are marked with a dotted vertical line and a note.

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
    switches = rpy_branch_switches(pose)
    for k in switches:
        t_switch = 0.5 * (trace.t[k - 1] + trace.t[k])
        # A reference line, not data: its label starts with "_" so figure_data leaves it out.
        ax_r.axvline(t_switch, color="k", linestyle=":", linewidth=1.2, label="_gimbal_lock")
        ax_r.annotate(
            f"pitch = ±π/2\nbetween t = {trace.t[k - 1]:g} s\nand {trace.t[k]:g} s",
            xy=(t_switch, 1.0),
            xycoords=("data", "axes fraction"),
            xytext=(-4, -4),
            textcoords="offset points",
            ha="right",
            va="top",
            fontsize="small",
        )
    ax_p.set_title("Tool position x, y, z [m] (world frame)")
    ax_p.set_ylabel("position [m]")
    ax_r.set_title("Tool orientation roll, pitch, yaw [rad] (RobWork RPY, unwrapped)")
    ax_r.set_ylabel("angle [rad]")
    for ax in (ax_p, ax_r):
        _mark_lost(ax, trace)
        ax.set_xlabel("time t [s]")
        ax.grid(True, alpha=0.3)
        handles, texts = ax.get_legend_handles_labels()
        if ax is ax_r and switches.size:
            handles.append(Line2D([], [], color="k", linestyle=":", linewidth=1.2))
            texts.append(_GIMBAL_LOCK_LABEL)
        ax.legend(handles, texts, loc="center left", bbox_to_anchor=(1.0, 0.5))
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

    Steps where the marker was lost have no error: the run's line has a gap there, and the span is
    shaded in the run's colour (never drawn as a zero error). Runs cycle through four line styles,
    so identical runs stay distinguishable.

    Parameters
    ----------
    trace_or_traces
        One run or several.
    labels
        One legend label per run; default names each run's solver, sequence, points and ΔT.
    logy
        Logarithmic error axis.
    title
        Figure title; default names the period ΔT [ms] and compute time τ [ms] the runs share.
    path
        Save the figure there (``.png`` or ``.svg``).

    Returns
    -------
    Figure
        One axes: e_k [px] against t [s], lost spans shaded.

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
    hatches = ["//", "\\\\", "xx", ".."]
    several_lost = sum(bool(tr.lost.any()) for tr in traces) > 1
    for i, (tr, name) in enumerate(zip(traces, names, strict=True)):
        (line,) = ax.plot(tr.t, tr.step_error, label=name, linestyle=styles[i % len(styles)])
        n_lost = int(np.count_nonzero(tr.lost))
        for j, (start, end) in enumerate(lost_spans(tr)):
            ax.axvspan(
                start,
                end,
                facecolor=line.get_color(),
                alpha=0.2,
                hatch=hatches[i % len(hatches)] if several_lost else None,
                edgecolor=line.get_color(),
                linewidth=0,
                zorder=0,
                label=f"{name}: marker lost ({n_lost} steps, no error measured)" if j == 0 else "_lost",
            )
    if logy:
        ax.set_yscale("symlog", linthresh=1.0)
    else:
        ax.set_ylim(bottom=0.0)
    ax.set_xlabel("time t [s]")
    ax.set_ylabel("pixel error e_k [px]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize="small")
    periods = {tr.dt for tr in traces}
    taus = {_tau_text(tr.params["tau"]) for tr in traces if "tau" in tr.params}
    context = [f"ΔT = {periods.pop() * 1e3:g} ms"] if len(periods) == 1 else []
    if len(taus) == 1:
        context.append(f"τ = {taus.pop()}")
    default = "Pixel error e_k [px] over time" + (f" ({', '.join(context)})" if context else "")
    _title(fig, title, default)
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


#: Axis labels of the record keys `plot_error_vs_dt` is usually given.
_KEY_LABELS = {
    "max_error_px": "max pixel error, all steps [px]",
    "max_error_after_start_px": "max pixel error after step 0 [px]",
    "rms_error_px": "RMS pixel error, all steps [px]",
    "rms_error_after_start_px": "RMS pixel error after step 0 [px]",
}

#: An ``"auto"`` error axis is logarithmic when its largest value exceeds its smallest by this factor.
_AUTO_LOG_RATIO = 3.0


def _key_label(key: str) -> str:
    return _KEY_LABELS.get(key, f"{key.removesuffix('_px').replace('_', ' ')} [px]")


def _coincide(a: Mapping[Any, tuple[float, bool]], b: Mapping[Any, tuple[float, bool]], tol: float) -> bool:
    """Two controllers' sweeps are the same runs with the same values (within ``tol`` [px]) and losses."""
    if a.keys() != b.keys():
        return False
    for k, (ea, la) in a.items():
        eb, lb = b[k]
        if la != lb or np.isnan(ea) != np.isnan(eb) or (not np.isnan(ea) and abs(ea - eb) > tol):
            return False
    return True


def coinciding_controllers(
    records: Iterable[Mapping[str, Any]], *, key: str = "max_error_px", tol: float = 0.05
) -> list[list[str]]:
    """Group the controllers of a sweep whose results coincide on every run.

    Two controllers coincide when they have records for the same ``(sequence, points, dt)`` runs,
    their ``key`` values differ by at most ``tol`` on each, and they lost the marker on the same
    runs (``lost_steps > 0``). QP backends solving the same problem exactly typically coincide.

    Parameters
    ----------
    records
        One mapping a run, with ``sequence``, ``points``, ``dt`` [s], ``controller`` and ``key``.
    key
        The compared value [px].
    tol
        Largest difference still counted as the same [px].

    Returns
    -------
    list of list of str
        The groups, in order of first appearance; a controller that coincides with no other is a
        group of one.
    """
    series: dict[str, dict[tuple[str, int, float], tuple[float, bool]]] = {}
    for r in records:
        run = (str(r["sequence"]), int(r["points"]), round(float(r["dt"]), 12))
        series.setdefault(str(r["controller"]), {})[run] = (float(r[key]), int(r.get("lost_steps", 0)) > 0)
    groups: list[list[str]] = []
    for ctrl, values in series.items():
        for group in groups:
            if _coincide(series[group[0]], values, tol):
                group.append(ctrl)
                break
        else:
            groups.append([ctrl])
    return groups


def plot_error_vs_dt(
    records: Iterable[Mapping[str, Any]],
    *,
    key: str = "max_error_px",
    sequences: Sequence[str] | None = None,
    logx: bool = True,
    logy: bool | Literal["auto"] = "auto",
    coincide_px: float = 0.05,
    title: str | None = None,
    path: _PathLike | None = None,
) -> Figure:
    """Maximum pixel error against the control period ΔT, one subplot a sequence.

    Each ``(controller, points)`` pair is one line (colour: controller, line style: point set).
    Controllers whose results coincide on every run (`coinciding_controllers`, e.g. QP backends
    solving the same problem exactly) are drawn once, named together ``"qp-daqp = qp-osqp"``, so no
    line hides another. Lines are drawn from wide to narrow, so where two controllers agree on a
    panel the later one shows inside the earlier. Runs in which the marker was lost
    (``lost_steps > 0`` in the record) are marked with a cross at their value: their maximum covers
    only the steps on which the marker was seen.

    The legend has one entry a controller (group), one a point set and one for the crosses.

    Parameters
    ----------
    records
        One mapping a run: the keys of `Trace.summary` (at least ``key``) plus
        ``sequence`` (str), ``points`` (int), ``dt`` [s] and ``controller`` (str).
    key
        The record value to plot [px], e.g. ``"max_error_px"`` or ``"max_error_after_start_px"``.
    sequences
        Sequences to show, in order; default the sequences in the records, in order of appearance.
    logx
        Logarithmic ΔT axis.
    logy
        Logarithmic error axis: True, False, or ``"auto"`` (default): per panel, logarithmic when
        its errors span more than a factor of 3, else linear from 0 (a flat line stays flat,
        without an offset or exponent on the ticks).
    coincide_px
        Controllers whose ``key`` values differ by at most this much on every run [px] count as
        coinciding.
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
    if logy not in (True, False, "auto"):
        raise RangeError(f"logy: expected True, False or 'auto', got {logy!r}")
    seqs = list(dict.fromkeys(str(r["sequence"]) for r in rows)) if sequences is None else list(sequences)
    groups = coinciding_controllers(rows, key=key, tol=coincide_px)
    point_sets = sorted({int(r["points"]) for r in rows})
    colours = [f"C{i % 10}" for i in range(len(groups))]
    widths = [1.2 + 1.6 * (len(groups) - 1 - i) / max(len(groups) - 1, 1) for i in range(len(groups))]
    styles: list[Any] = ["-", "--", ":", "-."]
    fig, axes = _new_figure(1, len(seqs), size=(4.2 * len(seqs) + 1.8, 4.2))
    any_lost = False
    for ax, seq in zip(axes, seqs, strict=True):
        panel_values: list[float] = []
        for g, group in enumerate(groups):
            ctrl, name = group[0], " = ".join(group)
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
                panel_values.extend(err[np.isfinite(err)].tolist())
                label = f"{name}, {pts} pt"
                ax.plot(
                    dt_ms,
                    err,
                    color=colours[g],
                    linestyle=styles[j % len(styles)],
                    linewidth=widths[g],
                    alpha=0.85,
                    marker=".",
                    markersize=2.0 + 1.5 * widths[g],
                    label=label,
                )
                lost = np.array([int(r.get("lost_steps", 0)) > 0 for r in sel])
                if lost.any():
                    any_lost = True
                    ax.plot(
                        dt_ms[lost],
                        err[lost],
                        linestyle="none",
                        marker="x",
                        markersize=7,
                        color=colours[g],
                        label=f"{label}: marker lost",
                    )
        if logx:
            ax.set_xscale("log")
        values = np.asarray(panel_values)
        use_log = (
            bool(logy)
            if logy != "auto"
            else bool(values.size and values.min() > 0 and values.max() > _AUTO_LOG_RATIO * values.min())
        )
        if use_log:
            ax.set_yscale("log")
        else:
            ax.ticklabel_format(axis="y", style="plain", useOffset=False)
            top = float(values.max()) if values.size else 1.0
            ax.set_ylim(0.0, 1.08 * top if top > 0 else 1.0)
        _plain_log_ticks(ax)
        ax.set_title(f"{seq} sequence")
        ax.set_xlabel("control period ΔT [ms]")
        ax.set_ylabel(_key_label(key))
        ax.grid(True, which="both", alpha=0.3)
    handles: list[Any] = []
    for g, group in enumerate(groups):
        text = " = ".join(group) + (" (coincide)" if len(group) > 1 else "")
        handles.append(Line2D([], [], color=colours[g], linewidth=widths[g], marker=".", label=text))
    for j, pts in enumerate(point_sets):
        handles.append(
            Line2D([], [], color="0.3", linestyle=styles[j % len(styles)], label=f"{pts} point{'s' if pts > 1 else ''}")
        )
    if any_lost:
        handles.append(
            Line2D([], [], color="0.3", linestyle="none", marker="x", markersize=7, label="marker lost in that run")
        )
    fig.legend(handles=handles, fontsize="small", loc="outside right center")
    default = f"{_key_label(key).split(' [')[0].capitalize()} [px] against the control period ΔT [ms]"
    fig.suptitle(default if title is None else title)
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
    _title(fig, title, "Solve time per step [µs]: share of steps solved within t")
    return _save(fig, path)


# ----------------------------------------------------------------------------- vision figure


def plot_detection(
    image: ArrayLike,
    detection: Any,
    *,
    title: str | None = None,
    path: _PathLike | None = None,
) -> Figure:
    """A camera image with the marker detection drawn on it: the found centres and their order.

    Each centre is a cross numbered in the detector's order (1 = red, then clockwise), joined in
    that order by a thin polygon; where the detection has ellipse ``axes`` and ``angles`` (as
    `qpservo.vision.Detection` has) the fitted ellipses are outlined too.

    Parameters
    ----------
    image
        ``(height, width, 3)`` uint8 BGR image (OpenCV's order, as `cv2.imread` returns) or
        ``(height, width)`` grey image.
    detection
        The detection: anything with ``centres``, ``(N, 2)`` pixels ``(u, v)`` [px]; optional
        ``axes`` ``(N, 2)`` semi-axes [px] and ``angles`` ``(N,)`` [rad], e.g. the result of
        `qpservo.vision.detect_marker1`.
    title
        Figure title; default says how many centres were found.
    path
        Save the figure there (``.png`` or ``.svg``).

    Returns
    -------
    Figure
        One axes: the image, u [px] to the right and v [px] down.

    Raises
    ------
    ShapeError
        If the image is not ``(H, W)`` or ``(H, W, 3)``, or the centres are not ``(N, 2)``.
    """
    from matplotlib.patches import Ellipse

    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] == 3:
        rgb = img[:, :, ::-1]
    elif img.ndim == 2:
        rgb = img
    else:
        raise ShapeError(f"image: expected shape (height, width, 3) BGR or (height, width), got {img.shape}")
    centres = np.asarray(getattr(detection, "centres", detection), dtype=float)
    if centres.ndim != 2 or centres.shape[1] != 2:
        raise ShapeError(f"detection.centres: expected shape (N, 2) [px], got {centres.shape}")
    h, w = rgb.shape[:2]
    fig, (ax,) = _new_figure(1, size=(7.0, 7.0 * h / w + 0.6))
    ax.imshow(rgb, cmap="gray" if rgb.ndim == 2 else None, extent=(-0.5, w - 0.5, h - 0.5, -0.5), interpolation="none")
    axes = getattr(detection, "axes", None)
    angles = getattr(detection, "angles", None)
    if axes is not None and angles is not None:
        semi = np.asarray(axes, dtype=float).reshape(-1, 2)
        angle = np.asarray(angles, dtype=float).ravel()
        for i, ((a, b), phi) in enumerate(zip(semi, angle, strict=False)):
            ax.add_patch(
                Ellipse(
                    tuple(centres[i]),
                    2 * a,
                    2 * b,
                    angle=float(np.degrees(phi)),
                    fill=False,
                    edgecolor="yellow",
                    linewidth=1.2,
                    label="fitted ellipse" if i == 0 else "_ellipse",
                )
            )
    closed = np.vstack([centres, centres[:1]])
    ax.plot(closed[:, 0], closed[:, 1], color="cyan", linewidth=0.9, label="order (1 → 2 → …)")
    ax.plot(
        centres[:, 0], centres[:, 1], linestyle="none", marker="+", markersize=14, mew=2, color="cyan", label="centres"
    )
    # Each number sits just outside its circle, away from the centroid of the centres.
    centroid = centres.mean(axis=0)
    reach = np.asarray(axes, dtype=float).reshape(-1, 2)[:, 0] if axes is not None else np.full(len(centres), 15.0)
    for i, (u, v) in enumerate(centres):
        away = np.array([u, v]) - centroid
        norm = float(np.hypot(*away))
        direction = away / norm if norm > 1e-9 else np.array([0.0, -1.0])
        at = np.array([u, v]) + direction * (float(reach[i % len(reach)]) + 22.0)
        ax.annotate(
            str(i + 1),
            xy=(u, v),
            xytext=(float(at[0]), float(at[1])),
            color="black",
            fontsize="large",
            fontweight="bold",
            bbox={"boxstyle": "circle,pad=0.2", "facecolor": "cyan", "edgecolor": "none", "alpha": 0.9},
            ha="center",
            va="center",
        )
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)
    ax.set_xlabel("u [px]")
    ax.set_ylabel("v [px]")
    ax.legend(loc="lower right", fontsize="small")
    default = f"Detected marker: {centres.shape[0]} centres (u, v) [px], in the detector's order"
    _title(fig, title, default)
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
