"""How long a horizon the predictive step needs: the benefit of N = 1 … 20 planned periods.

    python -m benchmarks.horizon [--horizons 1,2,3,5,7,10,15,20] [--markdown docs/results/horizon.md]
    python -m benchmarks.horizon --lookaheads 0.1,0.15,0.2,0.3,0.4 [--markdown docs/results/horizon_lookahead.md]

On the 12 runs of issue 11 (medium and fast, 1 and 3 points, ΔT = 50, 20 and 10 ms, the workcell's
acceleration limits), each horizon's ``mpc-daqp-acc`` (`qpservo.solvers.Predictive` with a
constant-velocity Kalman estimate of the target's motion) is compared with the one-step
``qp-daqp-acc``: the geometric mean over the runs of the ratio of their RMS errors after step 0.
The benefit of a horizon is ``1 − ratio``; the default horizon is the smallest ``N`` whose benefit
reaches 90 % of ``N = 20``'s. With ``--lookaheads``, the same figures for the default
``horizon="auto"`` (`Predictive(lookahead=T)`: at least `DEFAULT_HORIZON` periods spanning at least
``T`` seconds) against the fixed ``N = DEFAULT_HORIZON``. Deterministic (modelled τ = 0): the numbers
do not depend on the machine.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from benchmarks.common import acceleration_limits, environment, pa10_models
from qpservo import ConstantVelocityKalman, simulate
from qpservo.solvers import QP, Predictive
from qpservo.solvers.predictive import DEFAULT_DECAY, DEFAULT_HORIZON, DEFAULT_LOOKAHEAD

#: The runs of issue 11's "acceleration limits on" comparison.
RUNS: tuple[tuple[str, int, float], ...] = tuple(
    (s, n, dt) for s in ("medium", "fast") for n in (1, 3) for dt in (0.05, 0.02, 0.01)
)
HORIZONS = (1, 2, 3, 4, 5, 7, 10, 15, 20)
#: The share of N = 20's benefit the default horizon must reach.
SHARE = 0.9


class HorizonRow(NamedTuple):
    """One horizon's figures over the runs.

    Attributes
    ----------
    horizon
        N, planned periods.
    rms_ratio
        Geometric mean over the runs of RMS(mpc) / RMS(qp-daqp-acc), after step 0.
    max_ratio
        The same for the largest error after step 0.
    worst_rms_ratio
        The largest of the per-run RMS ratios.
    lost
        Lost steps summed over the runs.
    solve_median_us
        Median solve time over every step of every run [µs] (machine-dependent, for scale only).
    """

    horizon: int
    rms_ratio: float
    max_ratio: float
    worst_rms_ratio: float
    lost: int
    solve_median_us: float


def geometric_mean(values: Sequence[float]) -> float:
    """The geometric mean of positive ratios."""
    return float(math.exp(np.mean(np.log(values))))


def measure(horizons: Sequence[int], *, moves: int | str | None = None) -> tuple[list[HorizonRow], int]:
    """The figures of each horizon, and the lost steps of the one-step baseline.

    Parameters
    ----------
    horizons
        The horizons to try, each >= 1.
    moves
        `Predictive`'s ``moves`` for every horizon.

    Returns
    -------
    rows, baseline_lost
        One `HorizonRow` per horizon; lost steps of ``qp-daqp-acc`` summed over the runs.
    """
    base = baseline_summaries()
    rows = [
        HorizonRow(N, *_figures(lambda N=N: Predictive(N, moves=moves), base))  # type: ignore[arg-type, misc]
        for N in horizons
    ]
    return rows, sum(int(b["lost_steps"]) for b in base)


def baseline_summaries() -> list[dict[str, Any]]:
    """``qp-daqp-acc``'s summary of each of `RUNS`."""
    robot, camera = pa10_models()
    limits = acceleration_limits()
    return [simulate(robot, camera, s, n, solver=QP("daqp"), dt=dt, limits=limits).summary() for s, n, dt in RUNS]


def _figures(
    planner: Callable[[], Predictive], base: Sequence[dict[str, Any]]
) -> tuple[float, float, float, int, float]:
    """RMS ratio (geo. mean), max ratio (geo. mean), worst RMS ratio, lost steps and solve median [µs]
    of a planner (a fresh one per run) against the baseline's summaries."""
    robot, camera = pa10_models()
    limits = acceleration_limits()
    rms, worst, lost, solves = [], [], 0, []
    for (s, n, dt), b in zip(RUNS, base, strict=True):
        trace = simulate(
            robot, camera, s, n, solver=planner(), dt=dt, limits=limits, feedforward=ConstantVelocityKalman()
        )
        m = trace.summary()
        rms.append(m["rms_error_after_start_px"] / b["rms_error_after_start_px"])
        worst.append(m["max_error_after_start_px"] / b["max_error_after_start_px"])
        lost += int(m["lost_steps"])
        solves.append(trace.solve_time)
    return geometric_mean(rms), geometric_mean(worst), max(rms), lost, float(np.median(np.concatenate(solves)) * 1e6)


class LookaheadRow(NamedTuple):
    """One lookahead's figures over the runs (``lookahead`` None: the fixed ``N = DEFAULT_HORIZON``).

    Attributes
    ----------
    lookahead
        T [s], or None.
    horizons
        The horizon at ΔT = 50, 20 and 10 ms [periods].
    rms_ratio, max_ratio, worst_rms_ratio, lost, solve_median_us
        As in `HorizonRow`.
    """

    lookahead: float | None
    horizons: tuple[int, ...]
    rms_ratio: float
    max_ratio: float
    worst_rms_ratio: float
    lost: int
    solve_median_us: float


def measure_lookaheads(lookaheads: Sequence[float]) -> tuple[list[LookaheadRow], int]:
    """The figures of ``horizon="auto"`` for each lookahead, after the fixed ``N = DEFAULT_HORIZON``.

    Parameters
    ----------
    lookaheads
        The lookaheads to try [s], each > 0.

    Returns
    -------
    rows, baseline_lost
        One `LookaheadRow` per lookahead (the fixed horizon first); lost steps of ``qp-daqp-acc``.
    """
    base = baseline_summaries()
    dts = sorted({dt for _, _, dt in RUNS}, reverse=True)
    rows = [LookaheadRow(None, (DEFAULT_HORIZON,) * len(dts), *_figures(lambda: Predictive(DEFAULT_HORIZON), base))]
    for T in lookaheads:
        probe = Predictive(lookahead=T)
        horizons = tuple(probe.horizon_at(dt) for dt in dts)
        rows.append(LookaheadRow(T, horizons, *_figures(lambda T=T: Predictive(lookahead=T), base)))  # type: ignore[misc]
    return rows, sum(int(b["lost_steps"]) for b in base)


def lookahead_markdown(rows: Sequence[LookaheadRow], baseline_lost: int, meta: dict[str, Any]) -> str:
    """The table of lookaheads as markdown."""
    lines = [
        "# The predictive step's lookahead",
        "",
        f"qpservo {meta['qpservo']}, commit {meta['commit']}; `python -m benchmarks.horizon --lookaheads`; "
        f"{meta['runs']} runs per row, all rows in {meta['wall_time_s']:.0f} s. Runs: medium and fast, 1 and 3 points, "
        "ΔT = 50, 20, 10 ms, acceleration limits; `mpc-daqp-acc` (moves auto, decay "
        f'{meta["decay"]}) against `qp-daqp-acc` ({baseline_lost} lost steps in all). `horizon="auto"` plans '
        f"at least {DEFAULT_HORIZON} periods spanning at least the lookahead T.",
        "",
        "| horizon | N at 50 / 20 / 10 ms | RMS ratio (geo. mean) | worst run's RMS ratio | "
        "max-error ratio (geo. mean) | lost steps |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        if r.lookahead is None:
            label = f"fixed N = {DEFAULT_HORIZON}"
        else:
            label = f"auto, T = {r.lookahead:g} s" + (" **(default)**" if r.lookahead == DEFAULT_LOOKAHEAD else "")
        lines.append(
            f"| {label} | {' / '.join(map(str, r.horizons))} | {r.rms_ratio:.3f} | {r.worst_rms_ratio:.3f} | "
            f"{r.max_ratio:.3f} | {r.lost} |"
        )
    lines += [
        "",
        "What a longer horizon costs per step: `python -m benchmarks.step_timing --controllers mpc-daqp-acc` "
        "(ΔT = 10 ms, where the default plans 20 periods); the solve times of these runs vary too much "
        "between runs on a shared machine to tell lookaheads apart.",
        "",
    ]
    return "\n".join(lines)


def default_horizon(rows: Sequence[HorizonRow], *, share: float = SHARE) -> int:
    """The smallest horizon whose benefit ``1 − rms_ratio`` reaches ``share`` of the longest's.

    Parameters
    ----------
    rows
        Figures per horizon (the longest horizon is the reference).
    share
        In (0, 1].

    Returns
    -------
    int
        The horizon N.
    """
    longest = max(rows, key=lambda r: r.horizon)
    need = share * (1.0 - longest.rms_ratio)
    return min(r.horizon for r in rows if 1.0 - r.rms_ratio >= need)


def markdown(rows: Sequence[HorizonRow], baseline_lost: int, chosen: int, meta: dict[str, Any]) -> str:
    """The table of horizons as markdown."""
    longest = max(rows, key=lambda r: r.horizon)
    lines = [
        "# The predictive step's horizon",
        "",
        f"qpservo {meta['qpservo']}, commit {meta['commit']}; `python -m benchmarks.horizon`; "
        f"{meta['runs']} runs per horizon in {meta['wall_time_s']:.0f} s. Runs: medium and fast, 1 and 3 points, "
        "ΔT = 50, 20, 10 ms, acceleration limits; `mpc-daqp-acc` (moves "
        f"{meta['moves']}, decay {meta['decay']}) against `qp-daqp-acc` ({baseline_lost} lost steps in all).",
        "",
        "| horizon N | RMS ratio (geo. mean) | benefit / N = "
        f"{longest.horizon}'s | worst run's RMS ratio | max-error ratio (geo. mean) | lost steps | solve median [µs] |",
        "|---:|---:|---:|---:|---:|---:|---:|",
    ]
    ref = 1.0 - longest.rms_ratio
    for r in rows:
        marks = [label for label, n in (("90 %", chosen), ("DEFAULT_HORIZON", DEFAULT_HORIZON)) if r.horizon == n]
        mark = f" **({', '.join(marks)})**" if marks else ""
        lines.append(
            f"| {r.horizon}{mark} | {r.rms_ratio:.3f} | {(1.0 - r.rms_ratio) / ref:.0%} | {r.worst_rms_ratio:.3f} | "
            f"{r.max_ratio:.3f} | {r.lost} | {r.solve_median_us:.0f} |"
        )
    lines += [
        "",
        f"The smallest horizon with {SHARE:.0%} of N = {longest.horizon}'s benefit (marked 90 %): **N = {chosen}**; "
        f"`qpservo.solvers.DEFAULT_HORIZON` = {DEFAULT_HORIZON} (marked), the fewest periods the default "
        '`horizon="auto"` plans (the Tracking page says why, and `--lookaheads` measures the rest). '
        "Solve times were measured on a shared machine "
        "with other jobs running: for scale only; `python -m benchmarks.step_timing` measures them properly.",
        "",
    ]
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the comparison and print (and optionally write) the table."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks.horizon", description=__doc__.split("\n")[0])
    parser.add_argument("--horizons", default=",".join(map(str, HORIZONS)), help="comma list of horizons (>= 1)")
    parser.add_argument(
        "--moves",
        default="none",
        help='free moves per horizon: "none" (one per stage, the full n·N problem: default), "auto" or a number',
    )
    parser.add_argument(
        "--lookaheads",
        default=None,
        help='comma list of lookaheads [s] (> 0) for horizon="auto", against the fixed default horizon '
        "(instead of --horizons)",
    )
    parser.add_argument("--markdown", type=Path, default=None, help="write the table here")
    args = parser.parse_args(argv)
    if args.lookaheads is not None:
        return _lookahead_main(args.lookaheads, args.markdown, parser)
    try:
        horizons = sorted({int(h) for h in args.horizons.split(",")})
    except ValueError:
        parser.error(f"argument --horizons: expected whole numbers >= 1, got {args.horizons!r}")
    if not horizons or horizons[0] < 1:
        parser.error(f"argument --horizons: expected whole numbers >= 1, got {args.horizons!r}")
    moves: int | str | None = None if args.moves == "none" else args.moves
    if moves not in (None, "auto"):
        try:
            moves = int(args.moves)
        except ValueError:
            parser.error(f'argument --moves: expected "none", "auto" or a whole number, got {args.moves!r}')
    t0 = time.perf_counter()
    rows, baseline_lost = measure(horizons, moves=moves)
    chosen = default_horizon(rows)
    meta = {**_meta(t0), "moves": "one per stage" if moves is None else moves}
    _write(markdown(rows, baseline_lost, chosen, meta), args.markdown)
    return 0


def _meta(t0: float) -> dict[str, Any]:
    """The version, commit, runs, wall time since ``t0`` and decay, for a table's header."""
    env = environment()
    return {
        "qpservo": env.get("qpservo", "?"),
        "commit": env.get("commit", "?"),
        "runs": len(RUNS),
        "wall_time_s": time.perf_counter() - t0,
        "decay": DEFAULT_DECAY,
    }


def _write(text: str, path: Path | None) -> None:
    sys.stdout.write(text)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


def _lookahead_main(text: str, path: Path | None, parser: argparse.ArgumentParser) -> int:
    try:
        lookaheads = sorted({float(t) for t in text.split(",")})
    except ValueError:
        parser.error(f"argument --lookaheads: expected times in seconds > 0, got {text!r}")
    if not lookaheads or not all(0.0 < t < math.inf for t in lookaheads):
        parser.error(f"argument --lookaheads: expected times in seconds > 0, got {text!r}")
    t0 = time.perf_counter()
    rows, baseline_lost = measure_lookaheads(lookaheads)
    _write(lookahead_markdown(rows, baseline_lost, _meta(t0)), path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
