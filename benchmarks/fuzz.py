"""The reliability campaign of issue 13: fuzz the solvers, inject faults, break the loop and the camera.

    python -m benchmarks.fuzz                      # the full campaign (10⁶ fuzzed steps; long)
    python -m benchmarks.fuzz --steps 20000        # the same campaign, smaller (under 2 minutes)
    python -m benchmarks.fuzz --steps 20000 --out /tmp/fuzz --seed 1

Writes ``OUT/reliability.md`` (the docs page: every figure of the campaign, and the command that
made them) and ``OUT/figures/reliability/`` (the figures and ``results.json``, every number). OUT is
``docs`` by default. The sections, each sized from ``--steps`` (`plan`):

1. property fuzz of every QP backend and baseline on random hard problems (`benchmarks.fuzz_solvers`),
   and correlated warm-started sequences against a fresh solver each period;
2. fault injection into the QP backends, one step at a time and in the loop (`benchmarks.fuzz_faults`);
3. the loop-fault grid, the vision loop going blind, long runs with tracemalloc, and timing at
   ΔT = 5 ms (`benchmarks.fuzz_loop`);
4. damaged camera frames against the detector (`benchmarks.fuzz_vision`);
5. the bad-input catalogue (`benchmarks.fuzz_inputs`).

OpenBLAS is limited to one thread (``OPENBLAS_NUM_THREADS=1``, unless set): the problems are tiny,
and threads only fight over the cores. The fuzzed solves run in a worker process that is replaced
when a solve hangs (more than `benchmarks.fuzz_solvers.HANG_AFTER`); ``--jobs`` runs more workers.
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse
import json
import math
import pickle
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["Plan", "build_parser", "main", "plan", "run_campaign"]

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_STEPS = 1_000_000


@dataclass(frozen=True)
class Plan:
    """How big each section is, from ``--steps``."""

    steps: int
    fuzz_steps: int
    sequence_steps: int
    fault_problems: int
    fault_loop_steps: int | None
    grid_sequences: tuple[str, ...]
    grid_max_steps: int | None
    blind_max_steps: int | None
    long_steps: int
    long_short_steps: int
    timing_steps: int
    vision_frames: int
    detection_frames: int


def plan(steps: int) -> Plan:
    """The size of every section for ``steps`` fuzzed steps (property fuzz and sequences)."""
    fuzz = round(0.9 * steps)
    small = steps < 5000
    return Plan(
        steps=steps,
        fuzz_steps=fuzz,
        sequence_steps=max(steps - fuzz, 80),
        fault_problems=int(min(max(steps // 5000, 2), 20)),
        fault_loop_steps=40 if small else None,
        grid_sequences=("slow", "medium", "fast") if steps >= 200_000 else ("medium", "fast"),
        grid_max_steps=40 if small else None,
        blind_max_steps=24 if small else None,
        long_steps=int(min(max(steps // 10, 500), 100_000)) if steps >= 200_000 else int(max(steps // 20, 500)),
        long_short_steps=int(min(max(steps // 100, 200), 10_000)),
        timing_steps=int(min(max(steps // 20, 300), 50_000)),
        vision_frames=int(min(max(round(3 * steps / 20_000), 1), 60)),
        detection_frames=int(min(max(steps // 500, 10), 100)),
    )


def _log(message: str, t0: float) -> None:
    print(f"[{time.perf_counter() - t0:7.1f} s] {message}", flush=True)


def _load() -> tuple[float, float, float] | None:
    try:
        return os.getloadavg()
    except OSError:  # pragma: no cover - not on Unix
        return None


def run_campaign(p: Plan, *, seed: int, jobs: int = 1, quiet: bool = False) -> dict[str, Any]:
    """Run every section of the campaign.

    Parameters
    ----------
    p
        The sizes (`plan`).
    seed
        Seed of every random draw.
    jobs
        Worker processes of the property fuzz and the sequences.
    quiet
        Print nothing.

    Returns
    -------
    dict
        Every result, JSON-ready (plus ``vision["examples"]``: image crops for the figure).
    """
    import logging

    from benchmarks.common import environment
    from benchmarks.fuzz_faults import run_fault_loops, run_fault_trials
    from benchmarks.fuzz_inputs import run_catalogue
    from benchmarks.fuzz_loop import (
        GRID_CONTROLLERS,
        detection_times,
        run_grid,
        run_long,
        run_timing,
        run_vision_blind,
    )
    from benchmarks.fuzz_solvers import Capture, fresh_checks, qp_backends, run_fuzz
    from benchmarks.fuzz_vision import run_vision

    t0 = time.perf_counter()
    cpu0 = time.process_time()

    def say(message: str) -> None:
        if not quiet:
            _log(message, t0)

    results: dict[str, Any] = {
        "environment": environment(),
        "plan": asdict(p),
        "seed": seed,
        "load_start": _load(),
        "openblas_threads": os.environ.get("OPENBLAS_NUM_THREADS"),
        "started": time.strftime("%Y-%m-%d %H:%M:%S %Z"),
    }
    timings: dict[str, float] = {}
    capture = Capture()
    logging.getLogger("qpservo").setLevel(logging.WARNING)

    def section(name: str) -> float:
        say(name)
        return time.perf_counter()

    t = section(f"property fuzz: {p.fuzz_steps} steps")
    fuzz = run_fuzz(p.fuzz_steps, seed=seed, jobs=jobs, progress=lambda d: say(f"  {d} steps"))
    results["fuzz"] = fuzz.summary()
    timings["property fuzz"] = time.perf_counter() - t

    t = section(f"correlated sequences: {p.sequence_steps} steps")
    seq = run_fuzz(p.sequence_steps, seed=seed, mode="sequences", jobs=jobs, progress=lambda d: say(f"  {d} steps"))
    results["sequences"] = seq.summary()
    timings["sequences"] = time.perf_counter() - t

    t = section("fresh solvers on the findings (do they need the warm state?)")
    for part in ("fuzz", "sequences"):
        items = [(h["problem"], h["solver"]) for h in results[part]["hangs"][:2]]
        worst = [
            (w["gap"], w["problem"], name)
            for name, s in results[part]["solvers"].items()
            if name.startswith("qp-")
            for w in s["worst"]
            if w["gap"] > 1e-6
        ]
        seen: set[int] = set()
        for _, pid, name in sorted(worst, reverse=True):
            if pid not in seen and len(seen) < 3:
                seen.add(pid)
                items.append((pid, name))
        for name, s in results[part]["solvers"].items():
            items += [(e["problem"], name) for e in s["examples"] if e["what"] == "exception"][:1]
        checks = fresh_checks(seed, list(dict.fromkeys(items))[:7], timeout=3.0)
        by = {(c["problem"], c["solver"]): c for c in checks}
        for h in results[part]["hangs"]:
            if (h["problem"], h["solver"]) in by:
                h["fresh"] = by[(h["problem"], h["solver"])]
        results[part]["fresh_checks"] = checks
    timings["fresh checks"] = time.perf_counter() - t

    with capture.active():
        t = section(f"fault injection: {p.fault_problems} problems per fault and backend, and in the loop")
        results["faults"] = run_fault_trials(p.fault_problems, seed=seed)
        results["fault_loops"] = run_fault_loops(seed=seed, max_steps=p.fault_loop_steps)
        timings["fault injection"] = time.perf_counter() - t

        t = section(f"detection times ({p.detection_frames} frames), then the loop-fault grid")
        jitter = detection_times(p.detection_frames, seed=seed)
        results["detection_times_ms"] = {
            "frames": int(jitter.size),
            "median": float(np.median(jitter) * 1e3),
            "p99": float(np.percentile(jitter, 99) * 1e3),
            "max": float(jitter.max() * 1e3),
        }
        results["grid"] = run_grid(
            seed=seed,
            sequences=p.grid_sequences,
            max_steps=p.grid_max_steps,
            jitter=jitter,
            progress=lambda name: say(f"  {name}"),
        )
        results["grid"]["controllers"] = list(GRID_CONTROLLERS)
        results["vision_blind"] = run_vision_blind(max_steps=p.blind_max_steps)
        timings["loop-fault grid"] = time.perf_counter() - t

        t = section(
            f"long runs: {p.long_steps} steps (qp-daqp), {p.long_steps // 3} (ProxQP, OSQP), "
            f"{p.long_short_steps} (others)"
        )
        longs = []
        for name, n in (("qp-daqp", p.long_steps), ("qp-proxqp", p.long_steps // 3), ("qp-osqp", p.long_steps // 3)):
            say(f"  {name}")
            longs.append(run_long(name, n, seed=seed))
        others = [f"qp-{b}" for b in qp_backends() if b.startswith("qpsolvers:")]
        for name in (*others, "pinv-scale", "qp-daqp-acc-fov"):
            say(f"  {name}")
            longs.append(run_long(name, p.long_short_steps, seed=seed))
        results["long"] = longs
        timings["long runs"] = time.perf_counter() - t

        t = section(f"timing at ΔT = 5 ms: {p.timing_steps} steps per controller")
        names = (*[f"qp-{b}" for b in qp_backends()], "pinv-scale", "qp-daqp-acc")
        results["timing"] = [run_timing(name, p.timing_steps, seed=seed) for name in names]
        results["timing_measured"] = [
            run_timing(name, max(p.timing_steps // 4, 300), seed=seed, measured=True) for name in names
        ]
        timings["timing"] = time.perf_counter() - t

        t = section(f"damaged frames: {p.vision_frames} per damage and level (twice that for occlusions)")
        results["vision"] = run_vision(p.vision_frames, seed=seed, progress=lambda s: say(f"  {s}"))
        timings["vision"] = time.perf_counter() - t

        t = section("bad-input catalogue")
        results["inputs"] = run_catalogue()
        timings["bad inputs"] = time.perf_counter() - t
    results["log"] = capture.summary()
    results["timings_s"] = timings
    results["cpu_s"] = {
        "campaign": time.process_time() - cpu0,
        "fuzz workers": results["fuzz"]["cpu_s"] + results["sequences"]["cpu_s"],
    }
    results["elapsed_s"] = time.perf_counter() - t0
    results["load_end"] = _load()
    say(f"done in {results['elapsed_s']:.1f} s")
    return results


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, (np.floating, float)):
        v = float(obj)
        return v if math.isfinite(v) else str(v)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    return obj


def build_parser() -> argparse.ArgumentParser:
    """The command-line flags."""
    from benchmarks.common import whole_number  # here: the campaign imports qpservo only when it runs

    p = argparse.ArgumentParser(
        prog="python -m benchmarks.fuzz",
        description="qpservo's reliability campaign (issue 13): OUT/reliability.md and OUT/figures/reliability/.",
    )
    p.add_argument("--steps", type=whole_number, default=DEFAULT_STEPS, help="fuzzed solver steps (default 10⁶)")
    p.add_argument("--seed", type=int, default=0, help="seed of every random draw (default 0)")
    p.add_argument("--out", type=Path, default=ROOT / "docs", help="where reliability.md goes (default docs/)")
    p.add_argument("--jobs", type=whole_number, default=1, help="worker processes of the fuzz (default 1)")
    p.add_argument("--quiet", action="store_true", help="print nothing but errors")
    p.add_argument(
        "--save", type=Path, default=None, help="also pickle every result (with the image crops) to this file"
    )
    p.add_argument(
        "--report-from",
        type=Path,
        default=None,
        help="write the page and figures from a --save file, without running the campaign",
    )
    return p


def main(argv: Sequence[str] | None = None) -> int:
    """Run the campaign and write the page, its figures and ``results.json``.

    Returns
    -------
    int
        0.
    """
    from benchmarks.fuzz_report import write_report

    args = build_parser().parse_args(argv)
    if args.report_from is not None:
        with args.report_from.open("rb") as f:
            results = pickle.load(f)  # the user's own file, written by --save
    else:
        results = run_campaign(plan(args.steps), seed=args.seed, jobs=args.jobs, quiet=args.quiet)
        results["jobs"] = args.jobs
        if args.save is not None:
            with args.save.open("wb") as f:
                pickle.dump(results, f)
    steps, seed, jobs = results["plan"]["steps"], results["seed"], results.get("jobs", args.jobs)
    command = "python -m benchmarks.fuzz" + "".join(
        f" {flag} {value}"
        for flag, value, default in (
            ("--steps", steps, DEFAULT_STEPS),
            ("--seed", seed, 0),
            ("--jobs", jobs, 1),
        )
        if value != default
    )
    if args.out.resolve() != (ROOT / "docs").resolve():
        command += f" --out {args.out}"
    results["command"] = command
    examples = results["vision"].pop("examples", {})
    figures = args.out / "figures" / "reliability"
    figures.mkdir(parents=True, exist_ok=True)
    write_report(results, args.out, figures, examples)
    text = "{\n" + ",\n".join(f"{json.dumps(k)}: {json.dumps(v)}" for k, v in _jsonable(results).items()) + "\n}\n"
    (figures / "results.json").write_text(text, encoding="utf-8")
    if not args.quiet:
        print(f"wrote {args.out / 'reliability.md'} and {figures}/")
    return 0


if __name__ == "__main__":
    sys.exit(main())
