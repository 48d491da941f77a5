"""Compare the 2016 baseline with qpservo's QP controller on the same marker sequences across ΔT.

    python -m benchmarks.compare                 # the full comparison (3 sequences × 1, 3 points × 36 ΔT)
    python -m benchmarks.compare --quick --json out.json
    python -m benchmarks.compare --out results/  # CSV, Markdown summary and figures

Every run is ``qpservo.sim.simulate`` of the built-in PA10 with one controller; runs differ only in the
controller. Each record holds the run's parameters and ``Trace.summary()``.
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import math
import os
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NoReturn

import numpy as np

from benchmarks.common import (
    ACCELERATION_BASELINE,
    BASELINE,
    all_controller_names,
    controller_names,
    csv_list,
    environment,
    get_controller,
    positive_seconds,
    robot_models,
)
from qpservo.sequences import SEQUENCE_NAMES
from qpservo.trace import SUMMARY_KEYS

#: The report's ΔT grids [s]: 1000..50 ms by 50 ms, then 20..5 ms by 1 ms.
DT_GRID = tuple(round(0.05 * k, 3) for k in range(20, 0, -1)) + tuple(round(0.001 * k, 3) for k in range(20, 4, -1))
#: ΔT columns of the Markdown summary [s].
SUMMARY_DT = (1.0, 0.05, 0.02, 0.01, 0.005)

QUICK = {
    "sequences": ("fast", "medium"),
    "points": (1, 3),
    "dt": (1.0, 0.05, 0.01, 0.005),
}
#: The controllers of a --quick run, per --limits family.
QUICK_CONTROLLERS = {
    "velocity": ("pinv-scale", "pinv-clip", "qp-daqp"),
    "acceleration": ("pinv-scale-acc", "qp-daqp-acc", "qp-daqp-acc-fov"),
}

#: The arms of ``--robot`` and their sequences.
ROBOTS = {"pa10": SEQUENCE_NAMES, "panda": ("panda",)}

#: Keys of a record: the run's parameters, then `Trace.summary()`'s.
RECORD_KEYS = ("robot", "sequence", "points", "dt", "controller", "tau", "depth", *SUMMARY_KEYS)


@dataclass(frozen=True)
class Cell:
    """One run of the sweep."""

    sequence: str
    points: int
    dt: float
    controller: str
    tau: float | str
    depth: float | str
    robot: str = "pa10"


def run_cell(cell: Cell) -> dict[str, Any]:
    """Run one cell and return its record (plus ``solve_times_us``, the per-step solve times)."""
    from qpservo.sim import simulate

    # Fallbacks are counted in the records; keep their log lines off the progress bar.
    logging.getLogger("qpservo").setLevel(logging.ERROR)
    robot, camera = robot_models(cell.robot)
    controller = get_controller(cell.controller)
    sequence: Any = cell.sequence
    marker_start: Any = None
    if cell.robot == "panda":
        from qpservo.models import PANDA_MARKER_START, panda_marker_poses

        sequence, marker_start = panda_marker_poses(), PANDA_MARKER_START
    trace = simulate(
        robot,
        camera,
        sequence,
        cell.points,
        marker_start=marker_start,
        solver=controller.solver(),
        dt=cell.dt,
        tau=cell.tau,
        **controller.servo_options(cell.depth),
    )
    record: dict[str, Any] = {
        "robot": cell.robot,
        "sequence": cell.sequence,
        "points": cell.points,
        "dt": cell.dt,
        "controller": cell.controller,
        "tau": cell.tau,
        "depth": cell.depth,
    }
    record.update(trace.summary())
    record["solve_times_us"] = (trace.solve_time[trace.solved] * 1e6).round(3).tolist()
    return record


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> NoReturn:
        """One line on stderr, exit 2."""
        self.exit(2, f"{self.prog}: error: {message}\n")


def _number_or(word: str, *, what: str, allow_zero: bool) -> Callable[[str], float | str]:
    """A flag value: ``word`` itself, or a finite number > 0 (>= 0 with ``allow_zero``)."""
    bound = ">= 0" if allow_zero else "> 0"

    def parse(text: str) -> float | str:
        if text == word:
            return text
        try:
            value = float(text)
        except ValueError:
            value = math.nan
        if not math.isfinite(value) or value < 0.0 or (value == 0.0 and not allow_zero):
            raise argparse.ArgumentTypeError(f'expected {what} {bound} or "{word}", got {text!r}')
        return value

    return parse


_tau = _number_or("measured", what="seconds", allow_zero=True)
_depth = _number_or("true", what="metres", allow_zero=False)


def _workers(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected at least 1 worker, got {value}")
    return value


def _controller_help() -> str:
    lines = []
    for name in all_controller_names():
        c = get_controller(name)
        lines.append(f"{name} ({c.family}): {c.help}")
    return "; ".join(lines)


def build_parser() -> argparse.ArgumentParser:
    """The command line."""
    known = all_controller_names()
    p = _Parser(
        prog="python -m benchmarks.compare",
        description="Run the 2016 baseline and qpservo's QP controllers on the same marker sequences across ΔT, "
        "and compare pixel errors, limit violations and solve times.",
        epilog=f"Controllers on this machine: {_controller_help()}. The baseline is {BASELINE} "
        f"(the 2016 least-norm step, scaled as a whole to the velocity limits; pinv-clip clips each joint, "
        f"as the 2016 code did); with acceleration limits, "
        f"{ACCELERATION_BASELINE}.",
    )
    p.add_argument(
        "--robot",
        choices=tuple(ROBOTS),
        default="pa10",
        help="the arm: the 2016 PA10 on the course's sequences (default), or the Franka Panda on its figure-eight "
        "(sequence 'panda'; --sequences is then ignored)",
    )
    p.add_argument(
        "--sequences",
        type=csv_list(str, SEQUENCE_NAMES),
        default=SEQUENCE_NAMES,
        help="comma list of marker sequences (default: slow,medium,fast)",
    )
    p.add_argument(
        "--points",
        type=csv_list(int, (1, 3, 4)),
        default=(1, 3),
        help="comma list of point sets: 1, 3, 4 (default 1,3)",
    )
    p.add_argument(
        "--dt",
        type=csv_list(positive_seconds),
        default=DT_GRID,
        help="comma list of control periods in seconds (default: the report's grids, 1.0..0.05 by 0.05 "
        "and 0.020..0.005 by 0.001)",
    )
    p.add_argument(
        "--controllers",
        type=csv_list(str, known),
        default=None,
        help="comma list of controllers (default: those of the --limits family; see the list below)",
    )
    p.add_argument(
        "--limits",
        choices=("velocity", "acceleration"),
        default="velocity",
        help="the default controller set: the 2016 velocity and position limits (default), or the workcell's "
        "acceleration limits with braking before the position limits",
    )
    p.add_argument(
        "--tau",
        type=_tau,
        default=0.0,
        help='compute time τ: seconds (modelled, deterministic; default 0) or "measured" (each step\'s wall time)',
    )
    p.add_argument(
        "--depth",
        type=_depth,
        default=0.5,
        help='depth in the interaction matrix: metres (default 0.5, as in the report) or "true" (per-point depth)',
    )
    p.add_argument("--quick", action="store_true", help="a small subset that finishes in seconds (overrides the lists)")
    p.add_argument(
        "--workers", type=_workers, default=os.cpu_count() or 1, help="worker processes (default: all cores)"
    )
    p.add_argument(
        "--scheduler", default=None, help="run the cells on a Dask cluster at this address (needs the dist extra)"
    )
    p.add_argument("--out", type=Path, default=None, help="write records.csv, summary.md and figures to this folder")
    p.add_argument(
        "--json", type=Path, default=None, help="write the records as a JSON list here (and NAME.meta.json beside it)"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def make_cells(args: argparse.Namespace) -> list[Cell]:
    """The sweep's cells in a fixed order."""
    if args.quick:
        seqs, pts, dts = QUICK["sequences"], QUICK["points"], QUICK["dt"]
        default = QUICK_CONTROLLERS[args.limits]
    else:
        seqs, pts, dts = args.sequences, args.points, args.dt
        default = tuple(controller_names(args.limits))
    ctrls = args.controllers if args.controllers is not None else default
    if args.robot != "pa10":
        seqs = ROBOTS[args.robot]
    return [
        Cell(s, int(n), float(d), c, args.tau, args.depth, args.robot)
        for s in seqs
        for n in pts
        for d in dts
        for c in ctrls
    ]


def _progress(iterable: Iterable[dict[str, Any]], total: int, quiet: bool) -> Iterator[dict[str, Any]]:
    if quiet:
        yield from iterable
        return
    from tqdm import tqdm

    yield from tqdm(iterable, total=total, file=sys.stderr, unit="run", desc="compare")


def run_cells(
    cells: list[Cell], *, workers: int, scheduler: str | None = None, quiet: bool = False
) -> list[dict[str, Any]]:
    """Run the cells (in a process pool, or on a Dask cluster) and return records in cell order."""
    if scheduler is not None:
        from dask.distributed import Client, as_completed

        with Client(scheduler) as client:
            futures = client.map(run_cell, cells, pure=False)
            index = {f.key: i for i, f in enumerate(futures)}
            results: list[dict[str, Any] | None] = [None] * len(cells)
            for future in _progress_futures(as_completed(futures), len(cells), quiet):
                results[index[future.key]] = future.result()
            return [r for r in results if r is not None]
    if workers <= 1 or len(cells) <= 1:
        return list(_progress(map(run_cell, cells), len(cells), quiet))
    from concurrent.futures import ProcessPoolExecutor

    chunk = max(1, len(cells) // (workers * 8))
    with ProcessPoolExecutor(max_workers=workers) as pool:
        return list(_progress(pool.map(run_cell, cells, chunksize=chunk), len(cells), quiet))


def _progress_futures(futures: Iterable[Any], total: int, quiet: bool) -> Iterator[Any]:
    if quiet:
        yield from futures
        return
    from tqdm import tqdm

    yield from tqdm(futures, total=total, file=sys.stderr, unit="run", desc="compare")


def public_records(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Records without the per-step arrays, keys in :data:`RECORD_KEYS` order."""
    return [{k: r[k] for k in RECORD_KEYS} for r in records]


def markdown_summary(records: list[dict[str, Any]], *, dts: Sequence[float] = SUMMARY_DT) -> str:
    """The tables a user reads first: per sequence and point set, the error of each controller at the
    summary ΔT, then its limit violations and solve times over the whole ΔT grid (two tables of at
    most 7 columns, so nothing needs a horizontal scroll)."""
    lines: list[str] = []
    seqs = list(dict.fromkeys(r["sequence"] for r in records))
    ctrls = list(dict.fromkeys(r["controller"] for r in records))
    for seq in seqs:
        for npts in sorted({r["points"] for r in records if r["sequence"] == seq}):
            rows = [r for r in records if r["sequence"] == seq and r["points"] == npts]
            have = sorted({r["dt"] for r in rows}, reverse=True)
            cols = [d for d in dts if any(abs(d - h) < 1e-12 for h in have)] or have[:5]
            lines.append(f"### {seq}, {npts} point{'s' if npts > 1 else ''}")
            lines.append("")
            lines.append(
                "Max pixel error after step 0 [px] at each ΔT, and lost steps summed over all "
                f"{len(have)} ΔT (a run that loses the marker shows its error over the steps it saw)."
            )
            lines.append("")
            head = ["controller", *[f"{d * 1000:g} ms" for d in cols], "lost steps"]
            lines.append("| " + " | ".join(head) + " |")
            lines.append("|---|" + "---:|" * (len(head) - 1))
            table2 = []
            for c in ctrls:
                mine = [r for r in rows if r["controller"] == c]
                if not mine:
                    continue
                cells = []
                for d in cols:
                    hit = [r for r in mine if abs(r["dt"] - d) < 1e-12]
                    cells.append(f"{hit[0]['max_error_after_start_px']:.2f}" if hit else "")
                cells.append(str(sum(r["lost_steps"] for r in mine)))
                lines.append("| " + " | ".join([c, *cells]) + " |")
                times = np.concatenate([np.asarray(r.get("solve_times_us", []), dtype=float) for r in mine])
                medians = [r["solve_time_median_us"] for r in mine]
                med = float(np.median(times)) if times.size else float(np.median(medians))
                ratio = max(float(r.get("max_acceleration_ratio", 0.0)) for r in mine)
                table2.append(
                    [
                        c,
                        str(sum(r["velocity_violations"] for r in mine)),
                        str(sum(r["position_violations"] for r in mine)),
                        str(sum(int(r.get("acceleration_violations", 0)) for r in mine)),
                        f"{ratio:.2f}",
                        str(sum(r["fallbacks"] for r in mine)),
                        f"{med:.1f}",
                    ]
                )
            lines.append("")
            lines.append(
                f"Steps breaking a limit, summed over all {len(have)} ΔT; the largest |Δv| / (a_max ΔT); "
                "the solve's median time over every step of every ΔT."
            )
            lines.append("")
            head2 = ["controller", "velocity viol.", "position viol.", "accel. viol.", "max Δv/(a ΔT)"]
            head2 += ["fallbacks", "solve median [µs]"]
            lines.append("| " + " | ".join(head2) + " |")
            lines.append("|---|" + "---:|" * (len(head2) - 1))
            lines += ["| " + " | ".join(row) + " |" for row in table2]
            lines.append("")
    return "\n".join(lines)


def write_outputs(records: list[dict[str, Any]], out: Path, meta: dict[str, Any]) -> None:
    """records.csv, summary.md, meta.json and the figures in ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    pub = public_records(records)
    with (out / "records.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(RECORD_KEYS))
        w.writeheader()
        w.writerows(pub)
    (out / "meta.json").write_text(json.dumps(meta, indent=2))
    header = (
        f"# qpservo benchmark: baseline vs QP\n\nqpservo {meta['qpservo']}, commit {meta['commit']}, "
        f"Python {meta['python']}, {meta['machine']['platform']}, {meta['machine']['cpus']} CPUs; "
        f"τ = {meta['tau']}, depth = {meta['depth']}; {len(pub)} runs in {meta['wall_time_s']:.1f} s.\n\n"
    )
    (out / "summary.md").write_text(header + markdown_summary(records))
    from qpservo.plotting import plot_error_vs_dt, plot_solve_times

    plot_error_vs_dt(pub, key="max_error_after_start_px", path=out / "max_error_vs_dt.png")
    by_controller: dict[str, list[float]] = {}
    for r in records:
        by_controller.setdefault(r["controller"], []).extend(r.get("solve_times_us", []))
    plot_solve_times(by_controller, path=out / "solve_times.png")


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    cells = make_cells(args)
    if isinstance(args.tau, float):
        short = sorted({c.dt for c in cells if c.dt <= args.tau})
        if short:
            parser.error(f"argument --tau: {args.tau} s leaves no time for motion at --dt {short} (need tau < dt)")
    t0 = time.perf_counter()
    records = run_cells(cells, workers=args.workers, scheduler=args.scheduler, quiet=args.quiet)
    wall = time.perf_counter() - t0
    meta = environment() | {
        "tau": args.tau,
        "depth": args.depth,
        "runs": len(records),
        "wall_time_s": wall,
        "workers": args.workers if args.scheduler is None else f"dask:{args.scheduler}",
    }
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(public_records(records), indent=1))
        args.json.with_suffix(".meta.json").write_text(json.dumps(meta, indent=2))
    if args.out is not None:
        write_outputs(records, args.out, meta)
    print(markdown_summary(records))
    print(f"{len(records)} runs in {wall:.1f} s ({args.workers} workers)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
