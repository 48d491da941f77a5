"""docs/reliability.md and its figures, from the campaign's results (`benchmarks.fuzz`)."""

from __future__ import annotations

import math
import re
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["summary_figures", "write_report"]

_QP = "qp-"


def _n(x: Any) -> str:
    """A count with thousands separators."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "–"
    return f"{int(x):,}"


def _g(x: Any, digits: int = 3) -> str:
    """A number to ``digits`` significant figures (– for none)."""
    if x is None or isinstance(x, str):
        return "–" if x in (None, "nan") else str(x)
    x = float(x)
    if math.isnan(x):
        return "–"
    if math.isinf(x):
        return "∞"
    if x == 0.0:
        return "0"
    if abs(x) >= 1e5 or abs(x) < 1e-3:
        mant, exp = f"{x:.{digits - 1}e}".split("e")
        return f"{mant}e{int(exp)}"
    return f"{x:.{digits}g}"


_NUMERIC = re.compile(r"^[–∞0-9.,+\-e ()/>]*$")


def _table(headers: list[str], rows: list[list[Any]]) -> list[str]:
    """A Markdown table; columns whose cells are all numbers are right-aligned."""
    right = [i > 0 and all(_NUMERIC.match(str(r[i])) for r in rows if i < len(r)) for i in range(len(headers))]
    out = ["| " + " | ".join(headers) + " |", "|" + "|".join("---:" if r else "---" for r in right) + "|"]
    out += ["| " + " | ".join(str(c).replace("|", "\\|") for c in r) + " |" for r in rows]
    return [*out, ""]


def _solvers(results: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Per solver, the property fuzz and the sequences added together (the counts; times from the fuzz)."""
    merged: dict[str, dict[str, Any]] = {}
    for part in ("fuzz", "sequences"):
        for name, s in results[part]["solvers"].items():
            if not s["steps"]:
                continue
            m = merged.setdefault(name, {"name": name, "kind": s["kind"], "statuses": Counter(), "causes": Counter()})
            for key in (
                "steps",
                "nonfinite",
                "out_of_box",
                "out_of_box_1e9",
                "row_violations",
                "exceptions",
                "hangs",
                "field_mismatch",
                "compared",
                "suboptimal",
                "fallback_on_feasible",
                "infeasible_not_fallback",
                "projected_compared",
            ):
                m[key] = m.get(key, 0) + int(s[key])
            m["statuses"].update(s["statuses"])
            m["causes"].update(s["causes"])
            for key, pick in (
                ("worst_excess", max),
                ("worst_gap", max),
                ("worst_ratio", max),
                ("best_ratio", min),
                ("best_gap", min),
                ("projected_worst_gap", max),
            ):
                v = s[key]
                v = math.nan if isinstance(v, str) else v
                if not math.isnan(v):
                    m[key] = pick(m[key], v) if key in m and not math.isnan(m[key]) else v
                else:
                    m.setdefault(key, math.nan)
            m.setdefault("examples", []).extend(s["examples"])
            m.setdefault("worst", []).extend(s["worst"])
            if part == "fuzz":
                for key in (
                    "time_median_us",
                    "time_p99_us",
                    "time_max_ms",
                    "deadline_time_p99_us",
                    "deadline_time_max_ms",
                    "deadline_steps",
                    "deadline_misses",
                    "overruns",
                    "time_histogram",
                    "gap_histogram",
                ):
                    m[key] = s[key]
    return merged


def summary_figures(results: dict[str, Any]) -> dict[str, Any]:
    """The headline figures of the campaign (the "Must show" list of issue 13)."""
    solvers = _solvers(results)
    qp = {k: v for k, v in solvers.items() if k.startswith(_QP)}
    base = {k: v for k, v in solvers.items() if not k.startswith(_QP)}
    causes: Counter[str] = Counter()
    for v in qp.values():
        causes.update(v["causes"])
    worst_ratio = max(qp.values(), key=lambda v: -math.inf if math.isnan(v["worst_ratio"]) else v["worst_ratio"])
    worst_gap = max(qp.values(), key=lambda v: -math.inf if math.isnan(v["worst_gap"]) else v["worst_gap"])
    grid = results["grid"]["cells"]
    crashes = sum(1 for c in grid.values() for f in c.values() for s in f.values() if s.get("crash"))
    crashes += sum(1 for v in results["fault_loops"].values() if v.get("crash"))
    crashes += sum(1 for v in results["vision_blind"].values() if v.get("crash"))
    long_bad = sum(r["nonfinite"] + r["out_of_box"] + r["exceptions"] for r in results["long"])
    internal: Counter[str] = Counter()
    for part in ("fuzz", "sequences"):
        internal.update(results[part]["log"]["errors"])
    internal.update(results["log"]["errors"])
    vt = results["vision"]["totals"]
    return {
        "steps": results["fuzz"]["steps"] + results["sequences"]["steps"],
        "problems": results["fuzz"]["units"],
        "periods": results["sequences"]["units"],
        "qp_out_of_box": sum(v["out_of_box"] for v in qp.values()),
        "qp_out_of_box_1e9": sum(v["out_of_box_1e9"] for v in qp.values()),
        "baseline_out_of_box": sum(v["out_of_box"] for v in base.values()),
        "row_violations": sum(v["row_violations"] for v in qp.values()),
        "nonfinite": sum(v["nonfinite"] for v in solvers.values()),
        "exceptions": sum(v["exceptions"] for v in solvers.values()),
        "hangs": sum(v["hangs"] for v in solvers.values()),
        "campaign_errors": len(results["fuzz"]["campaign_errors"]) + len(results["sequences"]["campaign_errors"]),
        "internal_errors": sum(internal.values()),
        "internal": dict(internal),
        "worst_ratio": (worst_ratio["worst_ratio"], worst_ratio["name"]),
        "worst_gap": (worst_gap["worst_gap"], worst_gap["name"]),
        "suboptimal": sum(v["suboptimal"] for v in qp.values()),
        "compared": sum(v["compared"] for v in qp.values()),
        "fallbacks": sum(causes.values()),
        "causes": causes,
        "crashes": crashes,
        "long_bad": long_bad,
        "wrong_full": int(vt["full"].get("wrong", 0)),
        "wrong_tracker": int(vt["tracker"].get("wrong", 0)),
        "vision_frames": results["vision"]["frames"],
        "inputs": results["inputs"]["counts"],
        "inputs_total": results["inputs"]["total"],
    }


# -- figures ---------------------------------------------------------------------------------------


def _figures(results: dict[str, Any], figures: Path, examples: dict[str, Any]) -> dict[str, str]:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    from benchmarks.fuzz_solvers import TIME_BINS

    out: dict[str, str] = {}
    solvers = _solvers(results)
    qp = [k for k in solvers if k.startswith(_QP)]

    fig, ax = plt.subplots(figsize=(7.0, 3.6), dpi=100)
    centres = 10.0 ** (0.5 * (TIME_BINS[1:] + TIME_BINS[:-1]))
    for name in qp:
        h = np.asarray(solvers[name].get("time_histogram") or [], dtype=float)
        if not h.size or h.sum() == 0:
            continue
        ccdf = 1.0 - np.cumsum(h) / h.sum()
        keep = ccdf > 0
        ax.loglog(centres[keep] * 1e3, ccdf[keep], label=name[3:], lw=1.3)
    ax.axvline(5.0, color="k", ls="--", lw=0.8)
    ax.text(5.2, 0.5, "5 ms", fontsize=8)
    ax.set_xlabel("solve time [ms] (no deadline)")
    ax.set_ylabel("fraction of solves slower")
    ax.set_title("Solve times of the fuzzed problems, per backend")
    ax.legend(fontsize=7, ncol=2)
    ax.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    fig.savefig(figures / "solve_times.png")
    plt.close(fig)
    out["solve_times"] = "solve_times.png"

    fig, ax = plt.subplots(figsize=(7.0, 3.4), dpi=100)
    decades = ["<=-16", *[str(d) for d in range(-15, 13)]]
    x = np.arange(len(decades))
    for name in qp:
        h = solvers[name].get("gap_histogram") or {}
        total = sum(h.values())
        if not total:
            continue
        y = np.array([h.get(d, 0) for d in decades], dtype=float) / total
        ax.semilogy(x, np.where(y > 0, y, np.nan), marker="o", ms=3, lw=1.0, label=name[3:])
    ax.set_xticks(x[::2], ["≤-16", *[str(d) for d in range(-15, 13)]][::2], fontsize=7)
    ax.axvline(decades.index("-6"), color="k", ls="--", lw=0.8)
    ax.set_xlabel("log₁₀ of the relative objective gap to the reference")
    ax.set_ylabel("fraction of compared steps")
    ax.set_title("Optimality of verified QP steps (property fuzz)")
    ax.legend(fontsize=7, ncol=2)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(figures / "optimality.png")
    plt.close(fig)
    out["optimality"] = "optimality.png"

    fig, ax = plt.subplots(figsize=(7.0, 3.2), dpi=100)
    for r in results["long"]:
        mem = np.asarray(r["memory"], dtype=float)
        if mem.size:
            ax.plot(mem[:, 0], mem[:, 1] / 1024.0, lw=1.2, label=r["controller"])
    ax.set_xlabel("step")
    ax.set_ylabel("traced memory [KiB]")
    ax.set_title("Long runs: memory allocated by Python (tracemalloc)")
    ax.legend(fontsize=7, ncol=2)
    ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(figures / "memory.png")
    plt.close(fig)
    out["memory"] = "memory.png"

    grid = results["grid"]["cells"]
    ctrl = list(grid)
    faults = list(next(iter(grid.values()))) if grid else []
    M = np.full((len(ctrl), len(faults)), np.nan)
    for i, c in enumerate(ctrl):
        for j, f in enumerate(faults):
            vals = [s.get("max_error_after_start_px", math.nan) for s in grid[c][f].values() if not s.get("crash")]
            vals = [v for v in vals if isinstance(v, (int, float)) and math.isfinite(v)]
            M[i, j] = max(vals) if vals else np.nan
    if M.size:
        fig, ax = plt.subplots(figsize=(8.0, 3.4), dpi=100)
        im = ax.imshow(M, aspect="auto", cmap="viridis")
        ax.set_xticks(range(len(faults)), faults, rotation=40, ha="right", fontsize=7)
        ax.set_yticks(range(len(ctrl)), ctrl, fontsize=7)
        for i in range(M.shape[0]):
            for j in range(M.shape[1]):
                if np.isfinite(M[i, j]):
                    ax.text(j, i, f"{M[i, j]:.0f}", ha="center", va="center", fontsize=6, color="w")
        fig.colorbar(im, ax=ax, label="max error after step 0 [px]")
        ax.set_title("Loop-fault grid: the worst error over the sequences")
        fig.tight_layout()
        fig.savefig(figures / "loop_faults.png")
        plt.close(fig)
        out["loop_faults"] = "loop_faults.png"

    fam: dict[str, Counter[str]] = {}
    for c in results["vision"]["cells"]:
        fam.setdefault(c["family"], Counter()).update(c["full"])
    if fam:
        fig, ax = plt.subplots(figsize=(7.0, 3.6), dpi=100)
        names = list(fam)
        left = np.zeros(len(names))
        for what, colour in (
            ("correct", "tab:green"),
            ("not found", "tab:grey"),
            ("other marker", "tab:blue"),
            ("wrong", "tab:red"),
            ("raised", "k"),
        ):
            w = np.array([fam[n].get(what, 0) / max(sum(fam[n].values()), 1) for n in names])
            ax.barh(range(len(names)), w, left=left, color=colour, label=what)
            left += w
        ax.set_yticks(range(len(names)), names, fontsize=7)
        ax.invert_yaxis()
        ax.set_xlabel("fraction of frames (full-frame detector)")
        ax.set_title("Damaged frames: correct, refused (MarkerNotFound), silently wrong")
        ax.legend(fontsize=7, loc="lower right")
        fig.tight_layout()
        fig.savefig(figures / "vision.png")
        plt.close(fig)
        out["vision"] = "vision.png"

    if examples:
        items = list(examples.items())[:16]
        cols = 4
        rows = math.ceil(len(items) / cols)
        fig, axes = plt.subplots(rows, cols, figsize=(7.0, 1.9 * rows), dpi=64)
        for ax in np.atleast_1d(axes).ravel():
            ax.axis("off")
        for ax, (_, (img, label)) in zip(np.atleast_1d(axes).ravel(), items, strict=False):
            ax.imshow(np.asarray(img)[:, :, ::-1])
            ax.set_title(label, fontsize=6)
        fig.tight_layout()
        fig.savefig(figures / "vision_examples.png")
        plt.close(fig)
        out["vision_examples"] = "vision_examples.png"
    return out


# -- the page --------------------------------------------------------------------------------------


def _status_counts(s: dict[str, Any]) -> list[Any]:
    st = s["statuses"]
    return [_n(st.get(k, 0)) for k in ("optimal", "polished", "projected", "fallback", "deadline", "hung")]


def _markdown(results: dict[str, Any], figs: dict[str, str], rel: str) -> str:
    S = summary_figures(results)
    env = results["environment"]
    solvers = _solvers(results)
    qp = {k: v for k, v in solvers.items() if k.startswith(_QP)}
    L: list[str] = []
    add = L.append
    add("# Reliability")
    add("")
    add(
        "What a reliability engineer checks before putting qpservo on a real arm (issue 13): random hard "
        "problems for every solver, broken QP backends, a loop fed bad measurements, long runs, damaged "
        "camera frames and bad arguments. Every number on this page comes from one run of"
    )
    add("")
    add("```bash")
    add(results["command"])
    add("```")
    add("")
    load = results.get("load_start")
    end = results.get("load_end")
    load_text = f"load average {load[0]:.1f} at the start" if load else "load unknown"
    if load and end:
        load_text += f", {end[0]:.1f} at the end"
    add(
        f"(qpservo {env['qpservo']}, commit `{env['commit']}`, {results['started']}; {env['machine']['cpus']} CPUs, "
        f"{load_text}, OpenBLAS threads {results['openblas_threads']}; seed {results['seed']}; "
        f"{results['elapsed_s'] / 60:.1f} minutes of wall time, "
        f"{sum(results['cpu_s'].values()) / 60:.1f} of CPU). `python -m benchmarks.fuzz --steps 20000` runs the same "
        "campaign smaller; every figure is also in "
        f"[`{rel}/results.json`]({rel}/results.json)."
    )
    add("")
    add("## Summary")
    add("")
    fw, fws = S["worst_ratio"]
    gw, gws = S["worst_gap"]
    top = ", ".join(f"{c} {_n(k)}" for c, k in S["causes"].most_common(6))
    rows = [
        [
            "fuzzed solver steps",
            f"{_n(S['steps'])} ({_n(S['problems'])} random problems, {_n(S['periods'])} sequence periods)",
        ],
        [
            "QP steps outside their box",
            f"{_n(S['qp_out_of_box'])} (by more than 1e-9 rad: {_n(S['qp_out_of_box_1e9'])})",
        ],
        ["baseline steps outside the box they saturate to", _n(S["baseline_out_of_box"])],
        ["hard rows broken (verified QP steps, feasible problems)", _n(S["row_violations"])],
        ["non-finite steps", _n(S["nonfinite"])],
        ["exceptions escaping `solve`", _n(S["exceptions"])],
        [f"solves still running after {results_hang(results)} s (stopped)", _n(S["hangs"])],
        ["internal errors caught by the QP's last resort (fallback `unexpected ...`)", _n(S["internal_errors"])],
        ["worst objective ratio (QP / reference)", f"{_g(fw, 6)} ({fws})"],
        [
            "worst objective gap (relative to ½‖dU‖²)",
            f"{_g(gw)} ({gws}); {_n(S['suboptimal'])} of {_n(S['compared'])} above 1e-6",
        ],
        ["fallback and deadline steps (QP)", f"{_n(S['fallbacks'])}: {top}"],
        ["crashes: loop-fault grid, faulty backends in the loop, vision loop", _n(S["crashes"])],
        ["long runs: non-finite, out-of-box steps or exceptions", _n(S["long_bad"])],
        [
            "silently wrong detections (damaged frames)",
            f"{_n(S['wrong_full'])} full frame, {_n(S['wrong_tracker'])} tracker, of {_n(S['vision_frames'])} frames",
        ],
        [
            "bad inputs with a typed error naming the argument",
            f"{_n(S['inputs'].get('typed, named', 0))} of {_n(S['inputs_total'])}",
        ],
    ]
    L += _table(["", ""], rows)
    add(
        "Deadline misses at ΔT = 5 ms: `simulate` on the course's sequences one after another (3 points, noise "
        "0.5 px), τ = 1 ms modelled, each solve's deadline ΔT − τ = 4 ms:"
    )
    add("")
    L += _timing_table(results["timing"])
    add(
        'The same with `tau="measured"` (each step\'s own time; the deadline what is left of the period). An '
        "*overrun* is a step whose time reached ΔT: no command, the robot holds still."
    )
    add("")
    L += _timing_table(results["timing_measured"])
    add(
        "A velocity violation with τ measured is a step that took longer than the time its bounds were built "
        "for (`simulate` budgets the rest of a step from the last 20 steps); on a loaded machine a pre-empted "
        "step does that."
    )
    add("")
    _findings(L, results, S)
    _property(L, results, solvers, qp, figs, rel)
    _sequences(L, results)
    _deadline(L, results, qp, figs, rel)
    _faults(L, results)
    _grid(L, results, figs, rel)
    _long(L, results, figs, rel)
    _vision(L, results, figs, rel)
    _inputs(L, results)
    return "\n".join(L).rstrip() + "\n"


def _timing_table(rows: list[dict[str, Any]]) -> list[str]:
    return _table(
        ["controller", "steps", "deadline misses", "overruns", "solve p99 [µs]", "solve max [ms]", "violations"],
        [
            [
                t["controller"],
                _n(t["steps"]),
                _n(t["deadline_misses"]),
                _n(t["overruns"]),
                _g(t["solve_p99_us"]),
                _g(t["solve_max_ms"]),
                _n(t["violations"]) + (f" (crash: {t['crash']})" if t["crash"] else ""),
            ]
            for t in rows
        ],
    )


def results_hang(results: dict[str, Any]) -> str:
    """The hang threshold, as text."""
    from benchmarks.fuzz_solvers import HANG_AFTER

    return f"{HANG_AFTER:g}"


_DIED = " (its worker crashed or was stopped: a C extension's crash, or a solve that never returned)"


def _findings(L: list[str], results: dict[str, Any], S: dict[str, Any]) -> None:
    add = L.append
    add("## Findings")
    add("")
    seed = results["seed"]
    items: list[str] = []
    for msg, count in sorted(S["internal"].items(), key=lambda kv: -kv[1]):
        items.append(f"**Internal error caught by the fallback** ({_n(count)}×): `{msg}`.")
    for part in ("fuzz", "sequences"):
        for e in results[part]["campaign_errors"][:5]:
            first = e.strip().splitlines()[0] if e.strip() else e
            items.append(
                f"**The campaign itself** ({part}): {first}; that problem's steps are not counted"
                + (_DIED if "worker died" in e else "")
                + "."
            )
        for f in results[part].get("reference_failures", [])[:5]:
            if "hung" in f:
                items.append(f"**A reference solve hung** ({part}): {f}.")
        for h in results[part]["hangs"][:5]:
            fresh = h.get("fresh", {})
            again = f"; a fresh solver: {fresh.get('summary', 'not rerun')}" if fresh else ""
            items.append(
                f"**A solve hung** (> {results_hang(results)} s): `{h['solver']}` on problem {h['problem']} "
                f"({h['role']}){again}."
            )
    solvers = _solvers(results)
    for name, s in solvers.items():
        for e in s.get("examples", []):
            if e["what"] in ("overran its deadline", "hung"):
                continue
            detail = f": {e['detail']}" if e["detail"] else ""
            items.append(f"`{name}`, problem {e['problem']} ({e['role']}): {e['what']}{detail}")
    for t in results.get("timing_measured", []):
        if t["longest_overrun_streak"] >= 50:
            items.append(
                f"**τ measured at ΔT = 5 ms, `{t['controller']}`**: {_n(t['overruns'])} of {_n(t['steps'])} steps "
                f"overran, {_n(t['longest_overrun_streak'])} in a row: after one step that takes too long, the "
                "budget of the next ones never shrinks again (overrun steps add no new timing), so the arm holds "
                "still for the rest of the run."
            )
    for f, v in results["faults"].items():
        if f == "steps":
            continue
        if (
            v["unexpected"]
            or v["raised"]
            or v["nonfinite"]
            or v["out_of_box"]
            or v["not_recovered"]
            or v["wrong_optimum"]
        ):
            items.append(f"Fault `{f}`: " + "; ".join(v["examples"][:3]))
        if v["strict_other"]:
            items.append(f"Fault `{f}` with `strict=True`: {v['strict_other']} instead of `SolverError`.")
    for c in results["vision"]["cells"]:
        for e in c["wrong_examples"][:2]:
            items.append(f"Detector, {c['family']} {c['level']}: {e}.")
    bad = [c for c in results["inputs"]["cases"] if c["outcome"] != "typed, named" or c["warnings"]]
    if bad:
        items.append(
            f"{_n(len(bad))} bad inputs without a typed error naming the argument (or with a warning): "
            "see the last section."
        )
    if not items:
        add("None: every check held.")
    else:
        shown = items[:40]
        L.extend(f"- {it}" for it in shown)
        if len(items) > len(shown):
            add(f"- ... and {_n(len(items) - len(shown))} more in `results.json`.")
    add("")
    checks = [c for part in ("fuzz", "sequences") for c in results[part].get("fresh_checks", [])]
    if checks:
        add(
            "The hung, suboptimal and raising steps again, each with a fresh solver (no warm state), "
            "in a child process:"
        )
        add("")
        L += _table(
            ["problem", "solver", "fresh solver"],
            [
                [
                    _n(c["problem"]) if c["problem"] < 10**9 else f"sequence period {c['problem']}",
                    c["solver"],
                    c["summary"],
                ]
                for c in checks
            ],
        )
    add(
        "A problem of the property fuzz is rebuilt by `benchmarks.fuzz_solvers.problem_of(seed, problem)` "
        f"(seed {seed}), a period of the sequences by `sequence_problem(seed, problem)`; a finding that "
        "depends on the solver's warm state reproduces only after the same history."
    )
    add("")


def _property(
    L: list[str], results: dict[str, Any], solvers: dict[str, Any], qp: dict[str, Any], figs: dict[str, str], rel: str
) -> None:
    add = L.append
    fz = results["fuzz"]
    add("## Property fuzz")
    add("")
    add(
        f"{_n(fz['units'])} random problems: 1-4 points on 1-9 joints, image Jacobians rank-deficient, with zero "
        "rows or columns, column scales 1e-6..1e6, errors up to 1e6 px; boxes tiny, excluding 0, one-sided "
        "infinite, `lb = ub`; field-of-view style rows (soft or hard), random hard and soft rows (some "
        "infeasible), diagonal and dense terms. Each problem is solved by every direct backend and baseline, "
        "and by one `qpsolvers:` backend in turn, all kept from problem to problem (warm-started from an "
        "unrelated answer: the hardest case for a warm start); half of them with a 5 ms deadline. The "
        "reference solves the stated problem independently: scipy's BVLS on `[Z; √ρ I]` for a box alone, "
        "quadprog on the QR factor of the stacked least squares otherwise."
    )
    add("")
    tags = Counter(fz["tags"])
    add("Problem features drawn: " + ", ".join(f"{k} {_n(v)}" for k, v in tags.most_common()) + ".")
    add("")
    add("References: " + ", ".join(f"{k} {_n(v)}" for k, v in sorted(fz["references"].items())) + ".")
    add("")
    add("Checks per solver (property fuzz and sequences):")
    add("")
    L += _table(
        [
            "solver",
            "steps",
            "non-finite",
            "outside its box (> 1e-9)",
            "hard rows broken",
            "exceptions / hung",
            "field mismatches",
        ],
        [
            [
                k,
                _n(v["steps"]),
                _n(v["nonfinite"]),
                f"{_n(v['out_of_box'])} ({_n(v['out_of_box_1e9'])})",
                _n(v["row_violations"]) if k.startswith(_QP) else "–",
                f"{_n(v['exceptions'])} / {_n(v['hangs'])}",
                _n(v["field_mismatch"]),
            ]
            for k, v in solvers.items()
        ],
    )
    add(
        "The box is `[lb, ub]` for the QP, the velocity box for `pinv-scale`, `pinv-clip` and `dls`, the velocity "
        "box intersected with the acceleration box for `pinv-scale-acc`, none for `pinv-none`; tolerance 0 "
        "(the count in brackets: by more than 1e-9 rad). *Field mismatches*: `Step.objective` is not the task "
        "error of `Step.dq`, or `Step.fallback` disagrees with the status."
    )
    add("")
    add("Statuses of the QP steps:")
    add("")
    L += _table(
        ["solver", "optimal", "polished", "projected", "fallback", "deadline", "hung"],
        [[k, *_status_counts(v)] for k, v in qp.items()],
    )
    add("Optimality of the verified steps (optimal, polished, relaxed) against the reference:")
    add("")
    L += _table(
        [
            "solver",
            "compared",
            "worst ratio",
            "best ratio",
            "worst gap",
            "gap > 1e-6",
            "fallback on a feasible problem",
        ],
        [
            [
                k,
                _n(v["compared"]),
                _g(v["worst_ratio"], 6),
                _g(v["best_ratio"], 6),
                _g(v["worst_gap"]),
                _n(v["suboptimal"]),
                _n(v["fallback_on_feasible"]),
            ]
            for k, v in qp.items()
        ],
    )
    add(
        "*Ratio*: the QP's stated objective over the reference's, where the reference's is above 1e-9 × ½‖dU‖²; "
        "*gap*: their difference over max(½‖dU‖², |reference|). A ratio below 1 is a reference less exact "
        "than the QP. *Projected* steps (unverified by design) are left out; their worst gap: "
        + ", ".join(f"{k[3:]} {_g(v['projected_worst_gap'])}" for k, v in qp.items() if v["projected_compared"])
        + "."
    )
    add("")
    if "optimality" in figs:
        add(f"![Optimality gaps]({rel}/{figs['optimality']})")
        add("")
    add("Fallback and deadline steps of the QP, by cause:")
    add("")
    causes: dict[str, Counter[str]] = {}
    for k, v in qp.items():
        for c, n in v["causes"].items():
            causes.setdefault(c, Counter())[k[3:]] += n
    L += _table(
        ["cause", "steps", "by backend"],
        [
            [c, _n(sum(b.values())), ", ".join(f"{k} {_n(n)}" for k, n in b.most_common())]
            for c, b in sorted(causes.items(), key=lambda kv: -sum(kv[1].values()))
        ],
    )
    add(
        "A fallback on an infeasible problem (hard rows the box cannot meet) is the documented behaviour; "
        "*fallback on a feasible problem* above counts those where the reference found the optimum."
    )
    add("")


def _sequences(L: list[str], results: dict[str, Any]) -> None:
    add = L.append
    sq = results["sequences"]
    add("## Warm-started sequences against a fresh solver")
    add("")
    add(
        f"{_n(sq['units'])} periods in sequences of 40: `Z`, `dU`, the box and the rows drift each period (joints "
        "meet and leave their bounds; now and then the rows appear or vanish). The warm solver is kept "
        "along the sequence and across sequences; a fresh solver is built for each period."
    )
    add("")
    L += _table(
        [
            "backend",
            "periods",
            "compared",
            "warm worse (> 1e-6)",
            "fresh worse",
            "worst warm gap",
            "status disagreements",
        ],
        [
            [
                v["backend"],
                _n(v["periods"]),
                _n(v["compared"]),
                _n(v["warm_worse"]),
                _n(v["fresh_worse"]),
                _g(v["worst_warm_gap"]),
                ", ".join(f"{k} {_n(n)}" for k, n in v["disagreements"].items()) or "0",
            ]
            for v in sq["sequences"].values()
        ],
    )


def _deadline(L: list[str], results: dict[str, Any], qp: dict[str, Any], figs: dict[str, str], rel: str) -> None:
    add = L.append
    add("## Solve times and deadlines")
    add("")
    add(
        "On the fuzzed problems (wall time of `solve`): without a deadline, and with a 5 ms deadline (half the "
        "problems). *Late* counts steps that returned more than 1 ms after their deadline: the budget did "
        "not bound the solve."
    )
    add("")
    L += _table(
        ["backend", "median [µs]", "p99 [µs]", "max [ms]", "deadline steps", "deadline misses", "late (> +1 ms)"],
        [
            [
                k[3:],
                _g(v["time_median_us"]),
                _g(v["time_p99_us"]),
                _g(v["time_max_ms"]),
                _n(v["deadline_steps"]),
                _n(v["deadline_misses"]),
                _n(v["overruns"]),
            ]
            for k, v in qp.items()
        ],
    )
    late = [(k, v) for k, v in qp.items() if v["overruns"]]
    if late:
        add(
            "Latest return with the 5 ms deadline: "
            + ", ".join(f"{k[3:]} {_g(v['deadline_time_max_ms'])} ms" for k, v in late)
            + f" (hung solves, stopped after {results_hang(results)} s, are not in these times)."
        )
        add("")
    if "solve_times" in figs:
        add(f"![Solve times]({rel}/{figs['solve_times']})")
        add("")


def _faults(L: list[str], results: dict[str, Any]) -> None:
    add = L.append
    add("## Fault injection")
    add("")
    add(
        "A backend of the user's (the `QPBackend` protocol) wrapping daqp, ProxQP or OSQP misbehaves on one "
        "step, between two healthy ones, on realistic problems (a PA10 image Jacobian, the velocity box; a third "
        "with soft field-of-view rows). The faulty step must be finite, in the box and have the expected "
        "status; the next step must be the verified optimum a fresh solver finds (*recovered*); with "
        "`strict=True` the faulty step must raise `SolverError`."
    )
    add("")
    rows = []
    for f, v in results["faults"].items():
        if f == "steps":
            continue
        ok = v["trials"] - v["unexpected"] - v["raised"]
        strict = f"{_n(v['strict_solver_error'])} / {_n(v['strict_trials'])}" if v["strict_trials"] else "–"
        rows.append(
            [
                f"`{f}`: {v['what']}",
                ", ".join(f"{k} {_n(n)}" for k, n in v["statuses"].items()),
                f"{_n(ok)} / {_n(v['trials'])}",
                _n(v["nonfinite"] + v["out_of_box"]),
                f"{_n(v['recovered'])} / {_n(v['recovered'] + v['not_recovered'])}",
                strict,
            ]
        )
    L += _table(
        ["fault", "statuses", "as expected", "non-finite / outside", "recovered next step", "strict: SolverError"], rows
    )
    add(
        "In the loop (`simulate`, medium sequence, 3 points, ΔT = 10 ms, `warm_active_set=False` so every step "
        "calls the backend) with the backend faulty on 10 % of its calls:"
    )
    add("")
    rows = []
    for key, v in results["fault_loops"].items():
        if v.get("crash"):
            rows.append([key, "crash", v["crash"], "", "", ""])
            continue
        rows.append(
            [
                key,
                f"{_n(v['faulty_steps'])} of {_n(v['steps'])}",
                ", ".join(f"{k} {_n(n)}" for k, n in v["faulty_statuses"].items()),
                f"{_n(v['after_fault_fallback'])} of {_n(v['after_fault'])}",
                _n(v["velocity_violations"] + v["position_violations"]),
                _g(v["max_error_after_start_px"]),
            ]
        )
    L += _table(
        ["fault / backend", "faulty steps", "their statuses", "next step fell back", "violations", "max error [px]"],
        rows,
    )


def _grid(L: list[str], results: dict[str, Any], figs: dict[str, str], rel: str) -> None:
    add = L.append
    g = results["grid"]
    cells = g["cells"]
    cut = f" (cut to {g['max_steps']} steps)" if g["max_steps"] else ""
    det = results["detection_times_ms"]
    add("## The loop under faults")
    add("")
    add(
        f"`simulate` with 3 points at ΔT = 10 ms (τ = 2 ms modelled; measured with the τ-jitter faults), on the "
        f"{', '.join(g['sequences'])} sequences{cut}, "
        "and on a sequence where the marker leaves the view sideways and comes back. The measurement is the "
        "exact projection, damaged; errors are measured against the true pixels. τ jitter draws each "
        "frame's detection time from the full-frame detector's times on rendered views "
        f"(median {_g(det['median'])} ms, p99 {_g(det['p99'])} ms). "
        "*Recovery*: steps after a loss until the error is back within max(5 px, 2 × the fault-free run's)."
    )
    add("")
    crashes = [
        (c, f, s, v["crash"])
        for c, fs in cells.items()
        for f, ss in fs.items()
        for s, v in ss.items()
        if v.get("crash")
    ]
    add(
        f"Crashes: {_n(len(crashes))}."
        + ("" if not crashes else " " + "; ".join(f"{c} / {f} / {s}: {e}" for c, f, s, e in crashes[:5]))
    )
    add("")
    faults = list(next(iter(cells.values()))) if cells else []
    for family, names in (
        ("velocity limits", [c for c in cells if not c.endswith(("-acc", "-acc-fov"))]),
        ("acceleration limits", [c for c in cells if c.endswith(("-acc", "-acc-fov"))]),
    ):
        if not names:
            continue
        add(
            f"Worst error after step 0 [px] / lost steps / longest recovery [steps], {family} "
            "(worst over the sequences):"
        )
        add("")
        rows = []
        for f in faults:
            row = [f]
            for c in names:
                runs = [v for v in cells[c][f].values() if not v.get("crash")]
                if not runs:
                    row.append("crash")
                    continue
                err = max(
                    (v["max_error_after_start_px"] for v in runs if isinstance(v["max_error_after_start_px"], float)),
                    default=math.nan,
                )
                lost = sum(v["lost_steps"] for v in runs)
                rec = max(v["recovery_max_steps"] for v in runs)
                never = sum(v["never_recovered"] for v in runs) + sum(int(v["lost_at_end"]) for v in runs)
                row.append(f"{_g(err)} / {_n(lost)} / {_g(rec)}" + (f" ({never} not back)" if never else ""))
            rows.append(row)
        L += _table(["fault", *names], rows)
    viol = Counter()
    for fs in cells.values():
        for ss in fs.values():
            for v in ss.values():
                if v.get("crash"):
                    continue
                for k in (
                    "velocity_violations",
                    "position_violations",
                    "acceleration_violations",
                    "fallbacks",
                    "deadline_misses",
                    "overruns",
                    "nonfinite_steps",
                ):
                    viol[k] += v[k]
    # Where the limit violations come from: steps with tau measured that took longer than the time their
    # bounds were built for, and acceleration limits that a velocity-only controller does not know.
    from benchmarks.fuzz_loop import GRID_FAULTS

    modelled = Counter()
    for c, fs in cells.items():
        for f, ss in fs.items():
            if GRID_FAULTS.get(f, {}).get("jitter"):
                continue
            for v in ss.values():
                if v.get("crash"):
                    continue
                modelled["velocity"] += v["velocity_violations"]
                modelled["position"] += v["position_violations"]
                if c.endswith(("-acc", "-acc-fov")):
                    modelled["acceleration"] += v["acceleration_violations"]
    add(
        "Over the grid: "
        + ", ".join(f"{k.replace('_', ' ')} {_n(n)}" for k, n in viol.items())
        + ". Of the violations, with τ modelled (every fault but τ jitter and *all at once*): velocity "
        f"{_n(modelled['velocity'])}, position {_n(modelled['position'])}, acceleration by the controllers that "
        f"have acceleration limits {_n(modelled['acceleration'])}; the others are steps with τ measured that "
        "took longer than the time their bounds were built for (and the hold of an overrun step, which stops the "
        "joints at once), or acceleration limits that a velocity-only controller does not know. "
        "*not back*: losses after which the error did not come back within the run (or the run ended lost)."
    )
    add("")
    if "loop_faults" in figs:
        add(f"![Loop-fault grid]({rel}/{figs['loop_faults']})")
        add("")
    add(
        "The rendered camera and detector in the loop while the marker leaves the view (ΔT = 35 ms, τ measured, "
        "`qp-daqp`, `VisionMeasurement(estimate_depth=...)`): "
    )
    add("")
    rows = []
    for key, v in results["vision_blind"].items():
        if v.get("crash"):
            rows.append([key, "crash: " + v["crash"], "", "", "", ""])
            continue
        rows.append(
            [
                key,
                f"{_n(v['lost_steps'])} of {_n(v['steps'])}",
                _n(v["predicted_steps"]),
                _g(v["blind_joint_travel_rad"]),
                _g(v["predicted_beyond_image_px"]),
                _n(v["velocity_violations"] + v["position_violations"]),
            ]
        )
    L += _table(
        [
            "run",
            "lost steps",
            "on a prediction",
            "joint travel blind [rad]",
            "prediction beyond the image [px]",
            "violations",
        ],
        rows,
    )


def _long(L: list[str], results: dict[str, Any], figs: dict[str, str], rel: str) -> None:
    add = L.append
    add("## Long runs and memory")
    add("")
    add(
        "An `ImageServo` loop (ΔT = 10 ms, 3 points, pixel noise σ = 1 px, 2 % dropped frames, the marker "
        "wandering for ever) with tracemalloc on after a warm-up of a tenth of the run; *growth* is the traced "
        "memory at the end minus at the warm-up, the slope a least-squares fit over the samples."
    )
    add("")
    L += _table(
        ["controller", "steps", "growth [KiB]", "slope [KiB / 10⁵ steps]", "RSS growth [KiB]", "bad steps", "statuses"],
        [
            [
                r["controller"],
                _n(r["steps"]),
                _g(r["traced_growth_kib"]),
                _g(
                    r["slope_bytes_per_1e5_steps"] / 1024.0
                    if isinstance(r["slope_bytes_per_1e5_steps"], float)
                    else math.nan
                ),
                _g(r["rss_growth_kib"]),
                _n(r["nonfinite"] + r["out_of_box"] + r["exceptions"]),
                ", ".join(f"{k} {_n(v)}" for k, v in r["statuses"].items()),
            ]
            for r in results["long"]
        ],
    )
    add(
        "*Bad steps*: non-finite, outside the box, or an exception from the servo. The solver's working-set "
        "cache (`qpservo.solvers.active_set`, at most 4,097 working sets) fills during a run, so traced memory "
        "rises early and then stays flat."
    )
    add("")
    if "memory" in figs:
        add(f"![Memory over the long runs]({rel}/{figs['memory']})")
        add("")


def _vision(L: list[str], results: dict[str, Any], figs: dict[str, str], rel: str) -> None:
    add = L.append
    v = results["vision"]
    add("## Damaged camera frames")
    add("")
    add(
        f"{_n(v['frames'])} rendered frames at random poses (0.3-1.0 m, tilts up to 40°), damaged, given to "
        "`detect_marker1` (full frame) and to a `MarkerTracker` that saw the undamaged frame first. *Correct*: "
        f"every centre within {v['correct_px']} px of the true ellipse centre; *not found*: `MarkerNotFound`; "
        "*wrong*: anything else (silently wrong); *other*: the second marker's centres. Occluders cover the "
        "given fraction of one circle's area (two thirds bites from its edge, one third spots inside it)."
    )
    add("")
    rows = []
    for c in v["cells"]:
        full, trk = c["full"], c["tracker"]
        rows.append(
            [
                f"{c['family']}, {c['level']}",
                _n(c["frames"]),
                f"{_n(full.get('correct', 0))} / {_n(full.get('not found', 0))}",
                _n(full.get("wrong", 0) + full.get("raised", 0))
                + (f" (other {_n(full['other marker'])})" if full.get("other marker") else ""),
                f"{_n(trk.get('correct', 0))} / {_n(trk.get('not found', 0))}",
                _n(trk.get("wrong", 0) + trk.get("raised", 0))
                + (f" (other {_n(trk['other marker'])})" if trk.get("other marker") else ""),
                _g(c["worst_wrong_px"]) if c["worst_wrong_px"] else "–",
            ]
        )
    L += _table(
        [
            "damage",
            "frames",
            "full: correct / not found",
            "full: wrong",
            "tracker: correct / not found",
            "tracker: wrong",
            "worst wrong [px]",
        ],
        rows,
    )
    add(
        f"Totals (without the clean frames): full frame {dict(v['totals']['full'])}; "
        f"tracker {dict(v['totals']['tracker'])}."
    )
    add("")
    for key, title in (("vision", "Damaged frames by family"), ("vision_examples", "One damaged frame of each family")):
        if key in figs:
            add(f"![{title}]({rel}/{figs[key]})")
            add("")


def _inputs(L: list[str], results: dict[str, Any]) -> None:
    add = L.append
    inp = results["inputs"]
    add("## Bad inputs")
    add("")
    add(
        f"{_n(inp['total'])} calls, each with one bad argument, over every public entry point (cameras, bounds, "
        "solvers and their rows and terms, limits, the servo, `simulate`, sequences, the vision functions). "
        "Each must raise a `QpservoError` whose message names the argument. Outcomes: "
        + ", ".join(f"{k} {_n(n)}" for k, n in sorted(inp["counts"].items(), key=lambda kv: -kv[1]))
        + "; of the items issue 13 listed: "
        + ", ".join(f"{k} {_n(n)}" for k, n in sorted(inp["issue_counts"].items(), key=lambda kv: -kv[1]))
        + "."
    )
    add("")
    bad = [c for c in inp["cases"] if c["outcome"] != "typed, named" or c["warnings"]]
    if bad:
        add("The calls that do not (or that warn on the way):")
        add("")
        L += _table(
            ["call", "outcome", "error", "message or warning"],
            [
                [
                    f"`{c['entry']}({c['argument']}={c['value']})`" + (" (issue)" if c["issue"] else ""),
                    c["outcome"] + (", warned" if c["warnings"] else ""),
                    c["error"] or "–",
                    (c["warnings"][0] if c["warnings"] and c["outcome"] == "typed, named" else c["message"][:90])
                    or "–",
                ]
                for c in bad
            ],
        )


def write_report(results: dict[str, Any], out: Path, figures: Path, examples: dict[str, Any]) -> None:
    """Write ``out/reliability.md`` and its figures in ``figures``.

    Parameters
    ----------
    results
        `benchmarks.fuzz.run_campaign`'s results (with ``command``).
    out
        Where the page goes.
    figures
        Where the figures go (under ``out``, or anywhere: the page links relative to ``out`` when it can).
    examples
        Damaged frame crops for the example figure (family → (image, label)).
    """
    figs = _figures(results, figures, examples)
    try:
        rel = figures.resolve().relative_to(out.resolve()).as_posix()
    except ValueError:
        rel = figures.resolve().as_posix()
    (out / "reliability.md").write_text(_markdown(results, figs, rel), encoding="utf-8")
