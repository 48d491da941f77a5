"""What a posture term costs in tracking: the default sweep with and without `qpservo.terms.Posture`.

Each run of the comparison's default sweep (3 sequences × 1 and 3 points × 36 control periods, τ = 0,
depth 0.5 m) is simulated twice per controller: with the controller's own terms, and with a
`Posture` added. The table gives, per controller, how much the largest and the RMS pixel error after
step 0 change (median, 90th percentile, largest, and in how many runs by ``--threshold`` or more), and
in how many runs the lost steps or the violations of the controller's own limits change (velocity and
position; acceleration too for the acceleration family).

Example::

    python -m benchmarks.posture                          # qp-daqp, Posture() (the arm's self-motion), 216 runs
    python -m benchmarks.posture --space task --rate 0.3  # in the null space of Z, a slower pull
    python -m benchmarks.posture --controllers qp-daqp-acc --sequences medium,fast --dt 0.05,0.02,0.01
                                                          # the 12 acceleration runs, their limits
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass
from typing import Any

import numpy as np

from qpservo.sequences import SEQUENCE_NAMES
from qpservo.terms import POSTURE_SPACES

from .common import controller_names, csv_list, get_controller, pa10_models, positive_seconds
from .compare import DT_GRID

__all__ = ["PostureRun", "build_parser", "counted", "main", "posture_run", "summarize"]

#: What each run records, with and without the posture: the summary keys compared.
KEYS = (
    "max_error_after_start_px",
    "rms_error_after_start_px",
    "lost_steps",
    "velocity_violations",
    "position_violations",
    "acceleration_violations",
)
#: The violation counts among `KEYS`; the acceleration one only counts for the acceleration family.
VIOLATIONS = KEYS[3:]


@dataclass(frozen=True)
class PostureRun:
    """One run of the sweep: a controller, a sequence, a number of points, a control period [s],
    and the posture's weight, rate [1/s] and space."""

    controller: str
    sequence: str
    points: int
    dt: float
    weight: float
    rate: float
    space: str


def posture_run(run: PostureRun) -> dict[str, Any]:
    """Simulate ``run`` without and with the posture.

    Parameters
    ----------
    run
        The run.

    Returns
    -------
    record : dict
        The run's fields, ``"plain"`` and ``"posture"`` (each the `KEYS` of `Trace.summary`, but
        ``acceleration_violations`` only for the acceleration family), and
        ``"moved"``: how far the posture moved the last configuration [rad] (the largest joint change).
    """
    from qpservo.sim import simulate
    from qpservo.terms import Posture

    logging.getLogger("qpservo").setLevel(logging.ERROR)
    robot, camera = pa10_models()
    controller = get_controller(run.controller)
    out: dict[str, Any] = {
        "controller": run.controller,
        "sequence": run.sequence,
        "points": run.points,
        "dt": run.dt,
    }
    last = {}
    for label, extra in (("plain", ()), ("posture", (Posture(run.weight, rate=run.rate, space=run.space),))):
        options = controller.servo_options(0.5)
        options["terms"] = tuple(options.get("terms", ())) + extra
        trace = simulate(robot, camera, run.sequence, run.points, solver=controller.solver(), dt=run.dt, **options)
        summary = trace.summary()
        # The violations of the limits the controller enforces: a velocity-family run's acceleration
        # count is of limits it was never given.
        keys = KEYS if controller.family == "acceleration" else tuple(k for k in KEYS if k != "acceleration_violations")
        out[label] = {k: summary[k] for k in keys}
        last[label] = trace.q[-1]
    out["moved"] = float(np.abs(last["posture"] - last["plain"]).max())
    return out


def summarize(records: Sequence[dict[str, Any]], *, threshold: float = 0.1) -> list[dict[str, Any]]:
    """Per controller: the changes of the errors after step 0, and the runs whose counts changed.

    Parameters
    ----------
    records
        `posture_run` records.
    threshold
        A change of either error by this much or more [px] counts the run.

    Returns
    -------
    rows : list of dict
        One per controller: ``runs``, ``median`` / ``p90`` / ``largest`` change of the largest error
        after step 0 [px], ``largest_at`` (the run), ``median_rms`` (of the RMS error) [px],
        ``over`` (runs changed by ``threshold`` or more), ``lost_changed``, ``violations_changed``.
    """
    rows = []
    for name in dict.fromkeys(r["controller"] for r in records):
        rs = [r for r in records if r["controller"] == name]
        dmax = np.array([abs(r["posture"][KEYS[0]] - r["plain"][KEYS[0]]) for r in rs])
        drms = np.array([abs(r["posture"][KEYS[1]] - r["plain"][KEYS[1]]) for r in rs])
        worst = rs[int(np.argmax(dmax))]
        rows.append(
            {
                "controller": name,
                "runs": len(rs),
                "median": float(np.median(dmax)),
                "p90": float(np.percentile(dmax, 90)),
                "largest": float(dmax.max()),
                "largest_at": f"{worst['sequence']}, {worst['points']} pt, {worst['dt'] * 1e3:g} ms",
                "median_rms": float(np.median(drms)),
                "over": int(((dmax >= threshold) | (drms >= threshold)).sum()),
                "lost_changed": sum(r["posture"]["lost_steps"] != r["plain"]["lost_steps"] for r in rs),
                "violations_changed": sum(r["posture"].get(k) != r["plain"].get(k) for r in rs for k in VIOLATIONS),
            }
        )
    return rows


def markdown(rows: Sequence[dict[str, Any]], *, threshold: float) -> str:
    """The `summarize` rows as a Markdown table."""
    lines = [
        "| controller | runs | median change [px] | 90th percentile | largest (run) | median RMS change | "
        f"runs ≥ {threshold:g} px | lost steps changed | violations changed |",
        "|---|---:|---:|---:|---|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['controller']} | {r['runs']} | {r['median']:.3f} | {r['p90']:.3f} | "
            f"{r['largest']:.2f} ({r['largest_at']}) | {r['median_rms']:.3f} | {r['over']} | "
            f"{r['lost_changed']} | {r['violations_changed']} |"
        )
    return "\n".join(lines)


def counted(records: Sequence[dict[str, Any]], *, threshold: float = 0.1) -> list[str]:
    """One line per run whose largest or RMS error after step 0 changed by ``threshold`` or more:
    its largest error without the term, the changes, and how far the posture moved the arm.

    Parameters
    ----------
    records
        `posture_run` records.
    threshold
        The change counted [px].

    Returns
    -------
    lines : list of str
    """
    lines = []
    for r in records:
        plain, pulled = r["plain"], r["posture"]
        dmax = abs(pulled[KEYS[0]] - plain[KEYS[0]])
        drms = abs(pulled[KEYS[1]] - plain[KEYS[1]])
        if dmax >= threshold or drms >= threshold:
            largest = plain[KEYS[0]]
            share = f" ({100.0 * dmax / largest:.1f} %)" if largest > 0.0 else ""
            lines.append(
                f"- {r['controller']}, {r['sequence']}, {r['points']} pt, {r['dt'] * 1e3:g} ms: largest error "
                f"{largest:.1f} px, changed by {dmax:.3f} px{share}, RMS by {drms:.3f} px; "
                f"the last configuration moved by {r['moved']:.3f} rad"
            )
    return lines


def _positive(text: str) -> float:
    value = float(text)
    if not value > 0.0:
        raise argparse.ArgumentTypeError(f"expected a number > 0, got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    """The command line."""
    p = argparse.ArgumentParser(
        prog="python -m benchmarks.posture",
        description=__doc__.split("\n\n")[0] if __doc__ else None,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    qp = [n for n in controller_names() if n.startswith(("qp-", "mpc-"))]
    p.add_argument(
        "--controllers",
        type=csv_list(str, qp),
        default=("qp-daqp",),
        help="comma list of QP and predictive controllers (default qp-daqp; the -acc ones run with the "
        "acceleration limits)",
    )
    p.add_argument("--weight", type=_positive, default=1e-9, help="Posture weight, the priority (default 1e-9)")
    p.add_argument("--rate", type=_positive, default=1.0, help="Posture rate [1/s] (default 1)")
    p.add_argument("--space", choices=POSTURE_SPACES, default="arm", help="where the pull acts (default arm)")
    p.add_argument("--sequences", type=csv_list(str, SEQUENCE_NAMES), default=SEQUENCE_NAMES, help="default: all three")
    p.add_argument("--points", type=csv_list(int, (1, 3)), default=(1, 3), help="default 1,3")
    p.add_argument(
        "--dt",
        type=csv_list(positive_seconds),
        default=DT_GRID,
        help="control periods [s] (default: the 36 of the sweep)",
    )
    p.add_argument("--threshold", type=_positive, default=0.1, help="a change counted [px] (default 0.1)")
    p.add_argument("--workers", type=int, default=1, help="worker processes (default 1)")
    return p


def main(argv: list[str] | None = None) -> int:
    """Run the sweep twice per controller and print the table; 0 on success."""
    args = build_parser().parse_args(argv)
    runs = [
        PostureRun(c, s, n, dt, args.weight, args.rate, args.space)
        for c in args.controllers
        for s in args.sequences
        for n in args.points
        for dt in args.dt
    ]
    t0 = time.perf_counter()
    if args.workers > 1:
        with ProcessPoolExecutor(args.workers) as pool:
            records = list(pool.map(posture_run, runs, chunksize=4))
    else:
        records = [posture_run(r) for r in runs]
    print(
        f"Posture(weight={args.weight:g}, rate={args.rate:g} /s, space={args.space!r}) against no term: "
        f"{len(runs)} runs × 2 in {time.perf_counter() - t0:.0f} s. Change of the largest error after step 0:\n"
    )
    print(markdown(summarize(records, threshold=args.threshold), threshold=args.threshold))
    lines = counted(records, threshold=args.threshold)
    if lines:
        print(f"\nThe runs changed by {args.threshold:g} px or more:\n")
        print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
