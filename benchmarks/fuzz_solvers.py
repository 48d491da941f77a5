"""The property fuzz of the step solvers: random problems, correlated warm-started sequences, checks.

Every QP backend and every baseline solves the same random problems (`fuzz_problems.random_problem`);
each call is one *fuzzed step*. For each step the campaign checks that

- ``solve`` returned (an exception escaping it is counted, the problem kept for a reproduction);
- ``dq`` is finite and inside the box the solver promises (``[lb, ub]`` for the QP; the velocity box,
  or the velocity box intersected with the acceleration box, for the baselines; none for
  ``pinv-none``), exactly (tolerance 0) and within 1e-9 rad;
- the hard rows hold (non-fallback QP steps on feasible problems, 1e-7 relative);
- ``Step``'s fields agree with the step (``objective``, ``fallback``);
- the QP's stated objective is optimal against the independent reference (`fuzz_problems.reference`):
  ratio ``f(dq) / f(dq_ref)`` and gap ``(f(dq) − f(dq_ref)) / max(½‖dU‖², |f(dq_ref)|)``.

Half the problems are solved with a 5 ms deadline (the budget of a ΔT = 5 ms period), half without,
so both the deadline misses and the raw solve times (p99, max) are measured.

Correlated sequences: a problem drifts period to period (`fuzz_problems.perturb`); a warm solver
(kept along the sequence and across sequences) and a fresh solver (built for each period) solve each
period, and their objectives are compared.

The solves run in worker processes (from a fork server), which report every step back: a solve that has not
returned after `HANG_AFTER` seconds is *hung*; the worker is stopped, the hang counted (solver and
problem), and a fresh worker continues with the next problem. Problem ``i`` of seed ``s`` is drawn from
``default_rng([s, i])``, so any problem can be rebuilt (`problem_of`) for a reproduction.
"""

from __future__ import annotations

import logging
import math
import multiprocessing as mp
import os
import time
import traceback
import warnings
from collections import Counter
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from qpservo import Bounds
from qpservo.bounds import intersect
from qpservo.solvers import QP, DampedLeastSquares, PseudoInverse, Step, StepStatus, available_backends

from .fuzz_problems import (
    Problem,
    Reference,
    hard_row_violation,
    perturb,
    random_problem,
    reference,
    regularization_rho,
    stated_objective,
)

__all__ = [
    "DEADLINE",
    "HANG_AFTER",
    "REFERENCE_HANG_AFTER",
    "Capture",
    "FuzzResult",
    "Observation",
    "SolverStats",
    "fallback_cause",
    "problem_of",
    "problem_repro",
    "qp_backends",
    "run_fuzz",
    "sequence_problem",
    "solver_names",
]

#: The deadline of half the fuzzed solves [s]: a ΔT = 5 ms period.
DEADLINE = 0.005
#: A step that returns later than its deadline by more than this [s] did not return within its period.
OVERRUN_SLACK = 1e-3
#: A solve still running after this long [s] (200 periods of 5 ms) is stopped and counted as hung.
HANG_AFTER = 1.0
#: A reference solve (scipy BVLS, quadprog) still running after this long [s] is stopped: quadprog can
#: cycle on degenerate rows. The problem is skipped and counted under ``references``.
REFERENCE_HANG_AFTER = 30.0
#: Relative objective gap above which a QP step counts as suboptimal.
GAP_TOL = 1e-6
#: Statuses of a QP step that claims the verified optimum.
VERIFIED = ("optimal", "polished", "relaxed")
#: Periods of one correlated sequence.
SEQUENCE_LENGTH = 40
#: Problem ids of the sequences start here (period ``j`` of sequence ``k``: ``SEQUENCE_BASE + k·L + j``).
SEQUENCE_BASE = 10**9


def qp_backends() -> list[str]:
    """The QP backends installed here: the direct ones, then every ``qpsolvers:NAME``."""
    names = available_backends()
    direct = [b for b in ("daqp", "proxqp", "osqp") if b in names]
    return direct + [b for b in names if b.startswith("qpsolvers:")]


BASELINES = ("pinv-scale", "pinv-clip", "pinv-none", "pinv-scale-acc", "dls")


def solver_names() -> list[str]:
    """Every solver the property fuzz runs: ``qp-BACKEND`` for each backend, then the baselines."""
    return [f"qp-{b}" for b in qp_backends()] + list(BASELINES)


def make_solver(name: str) -> Any:
    """A fresh solver for a name of `solver_names`."""
    if name.startswith("qp-"):
        return QP(name[3:])
    return {
        "pinv-scale": lambda: PseudoInverse("scale"),
        "pinv-clip": lambda: PseudoInverse("clip"),
        "pinv-none": lambda: PseudoInverse("none"),
        "pinv-scale-acc": lambda: PseudoInverse("scale", acceleration=True),
        "dls": lambda: DampedLeastSquares(10.0),
    }[name]()


def kind_of(name: str) -> str:
    """``"qp"``, ``"baseline"`` (velocity box), ``"baseline-acc"`` or ``"unbounded"`` (pinv-none)."""
    if name.startswith("qp-"):
        return "qp"
    return {"pinv-none": "unbounded", "pinv-scale-acc": "baseline-acc"}.get(name, "baseline")


def fallback_cause(status: str, message: str) -> str:
    """A short, grouped reason for a fallback or deadline step (from ``Step.message``)."""
    if status == "deadline":
        return "missed the deadline"
    if "unexpected " in message:
        what = message.split("unexpected ", 1)[1].split(":", 1)[0]
        return f"internal error ({what})"
    if " raised " in message:
        what = message.split(" raised ", 1)[1].split(":", 1)[0]
        return f"backend raised {what}"
    if "non-finite or misshapen" in message:
        return "non-finite or misshapen answer"
    if "failed" in message:
        status_text = message.split("failed", 1)[1].strip(" :()")
        status_text = status_text.split(";", 1)[0].replace("PROXQP_", "").replace("_", " ").lower().strip()
        return f"backend failed: {status_text}" if status_text else "backend failed"
    return message[:60] or "(no message)"


# -- problems by id --------------------------------------------------------------------------------


def _realistic_jacobian(rng: np.random.Generator) -> np.ndarray | None:
    """A PA10 image Jacobian of 4 points at a random configuration and random pixels and depths."""
    from benchmarks.common import pa10_models
    from qpservo.camera import point_interaction

    robot, camera = pa10_models()
    q = robot.q_min + (robot.q_max - robot.q_min) * rng.uniform(0.2, 0.8, size=robot.nq)
    J = robot.camera_jacobian(q)
    uv = np.column_stack((rng.uniform(0, camera.width, 4), rng.uniform(0, camera.height, 4)))
    z = rng.uniform(0.2, 2.0, 4)
    return np.asarray(point_interaction(camera.fx, camera.fy, camera.cx, camera.cy, uv, z) @ J)


def problem_of(seed: int, pid: int) -> tuple[Problem, float | None]:
    """Problem ``pid`` of the property fuzz with ``seed``, and its deadline (None or `DEADLINE`)."""
    rng = np.random.default_rng([seed, pid])
    realistic = _realistic_jacobian(rng) if rng.random() < 0.3 else None
    p = random_problem(rng, realistic=realistic)
    return p, (DEADLINE if rng.random() < 0.5 else None)


def sequence_problem(seed: int, pid: int) -> Problem:
    """Period ``pid`` (from `SEQUENCE_BASE`) of the correlated sequences with ``seed``."""
    k, j = divmod(pid - SEQUENCE_BASE, SEQUENCE_LENGTH)
    rng = np.random.default_rng([seed, 7919, k])
    p = random_problem(rng)
    for _ in range(j):
        p = perturb(rng, p)
    return p


# -- one step's observation ------------------------------------------------------------------------


@dataclass
class Observation:
    """What the checks saw on one step (computed in the worker, aggregated by the parent)."""

    solver: str
    pid: int
    role: str
    elapsed: float
    deadline: float | None
    status: str = ""
    message: str = ""
    iterations: int = 0
    exception: str = ""
    nonfinite: bool = False
    excess: float = 0.0
    objective_mismatch: bool = False
    flag_mismatch: bool = False
    ref_state: str = "none"
    infeasible_violation: float = 0.0
    row_violation: float = 0.0
    gap: float | None = None
    ratio: float | None = None
    versus_fresh: float | None = None


def _own_box(kind: str, b: Bounds) -> tuple[np.ndarray, np.ndarray] | None:
    if kind == "qp":
        return b.lb, b.ub
    if kind == "baseline":
        return b.velocity_lb, b.velocity_ub
    if kind == "baseline-acc":
        lo, hi, _ = intersect(b.acceleration_lb, b.acceleration_ub, b.velocity_lb, b.velocity_ub)
        return lo, hi
    return None


def observe(
    name: str, pid: int, p: Problem, rho: float, ref: Reference, deadline: float | None, call: Callable[[], Step]
) -> tuple[Observation, Step | None]:
    """Solve once and run every check on the step."""
    kind = kind_of(name)
    t0 = time.perf_counter()
    try:
        step = call()
    except Exception as exc:  # the defect this campaign looks for: solve must always return a step
        obs = Observation(name, pid, "", time.perf_counter() - t0, deadline)
        obs.exception = f"{type(exc).__name__}: {exc}"[:300]
        return obs, None
    obs = Observation(name, pid, "", time.perf_counter() - t0, deadline)
    obs.status, obs.message, obs.iterations = str(step.status), step.message[:200], int(step.iterations)
    dq = np.asarray(step.dq, dtype=float)
    if dq.shape != (p.n,) or not np.isfinite(dq).all():
        obs.nonfinite = True
        return obs, step
    box = _own_box(kind, p.bounds)
    if box is not None:
        obs.excess = float(max((box[0] - dq).max(), (dq - box[1]).max(), 0.0))
    r = p.Z @ dq - p.dU
    task = 0.5 * float(r @ r)
    obs.objective_mismatch = not math.isclose(step.objective, task, rel_tol=1e-6, abs_tol=1e-9 * (1.0 + task))
    is_fallback = step.status in (StepStatus.FALLBACK, StepStatus.DEADLINE)
    obs.flag_mismatch = bool(step.fallback) != is_fallback
    if kind != "qp":
        return obs, step
    if ref.feasible is False:
        obs.ref_state = "infeasible"
        if not is_fallback:
            obs.infeasible_violation = hard_row_violation(p, dq)
        return obs, step
    if ref.dq is None:
        obs.ref_state = "failed"
        return obs, step
    obs.ref_state = "ok"
    if is_fallback:
        return obs, step
    if p.constraints:
        obs.row_violation = hard_row_violation(p, dq)
    f = stated_objective(p, rho, dq)
    half = 0.5 * float(p.dU @ p.dU)
    obs.gap = (f - ref.objective) / max(half, abs(ref.objective), 1e-300)
    if ref.objective > 1e-9 * half and ref.objective > 0.0:
        obs.ratio = f / ref.objective
    return obs, step


# -- the parent's statistics -----------------------------------------------------------------------


@dataclass
class SolverStats:
    """What the checks found for one solver."""

    name: str
    kind: str
    steps: int = 0
    nonfinite: int = 0
    out_of_box: int = 0
    out_of_box_1e9: int = 0
    worst_excess: float = 0.0
    row_violations: int = 0
    exceptions: int = 0
    hangs: int = 0
    field_mismatch: int = 0
    statuses: Counter[str] = field(default_factory=Counter)
    causes: Counter[str] = field(default_factory=Counter)
    times: list[float] = field(default_factory=list)
    times_deadline: list[float] = field(default_factory=list)
    deadline_steps: int = 0
    deadline_misses: int = 0
    overruns: int = 0
    gaps: list[float] = field(default_factory=list)
    ratios: list[float] = field(default_factory=list)
    projected_gaps: list[float] = field(default_factory=list)
    suboptimal: int = 0
    fallback_on_feasible: int = 0
    infeasible_not_fallback: int = 0
    examples: list[dict[str, Any]] = field(default_factory=list)
    worst: list[dict[str, Any]] = field(default_factory=list)

    def _note(self, what: str, o: Observation, detail: str) -> None:
        if sum(1 for e in self.examples if e["what"] == what) < 5:
            self.examples.append({"what": what, "problem": o.pid, "role": o.role, "detail": detail[:300]})

    def add(self, o: Observation) -> None:
        """Count one observation."""
        self.steps += 1
        if o.exception:
            self.exceptions += 1
            self._note("exception", o, o.exception)
            return
        if o.deadline is None:
            self.times.append(o.elapsed)
        else:
            self.times_deadline.append(o.elapsed)
            self.deadline_steps += 1
            if o.elapsed > o.deadline + OVERRUN_SLACK:
                self.overruns += 1
                self._note("overran its deadline", o, f"{o.elapsed * 1e3:.1f} ms, {o.status}: {o.message}")
        self.statuses[o.status] += 1
        if o.nonfinite:
            self.nonfinite += 1
            self._note("non-finite or misshapen step", o, o.status)
            return
        if o.excess > 0.0:
            self.out_of_box += 1
            self.worst_excess = max(self.worst_excess, o.excess)
            if o.excess > 1e-9:
                self.out_of_box_1e9 += 1
                self._note("outside its box", o, f"{o.status} by {o.excess:.3g} rad: {o.message}")
        if o.objective_mismatch or o.flag_mismatch:
            self.field_mismatch += 1
            self._note("Step fields disagree with the step", o, o.status)
        fallback = o.status in ("fallback", "deadline")
        if fallback:
            self.causes[fallback_cause(o.status, o.message)] += 1
            if o.status == "deadline":
                self.deadline_misses += 1
        if o.ref_state == "infeasible" and o.infeasible_violation > 1e-7:
            self.infeasible_not_fallback += 1
            self._note("acted on an infeasible problem", o, f"{o.status}: {o.message}")
        if o.ref_state == "ok" and fallback:
            self.fallback_on_feasible += 1
        if o.row_violation > 1e-7:
            self.row_violations += 1
            self._note("broke a hard row", o, f"{o.status} by {o.row_violation:.3g}: {o.message}")
        if o.gap is None:
            return
        if o.status == "projected":
            self.projected_gaps.append(o.gap)
            return
        self.gaps.append(o.gap)
        if o.ratio is not None:
            self.ratios.append(o.ratio)
        if o.gap > GAP_TOL:
            self.suboptimal += 1
            self._note("suboptimal", o, f"{o.status}, gap {o.gap:.3g}: {o.message}")
        if len(self.worst) < 5 or o.gap > self.worst[-1]["gap"]:
            self.worst.append({"gap": o.gap, "ratio": o.ratio, "problem": o.pid, "role": o.role, "status": o.status})
            self.worst.sort(key=lambda w: -w["gap"])
            del self.worst[5:]

    def hung(self, pid: int, role: str) -> None:
        """Count a solve that did not return within `HANG_AFTER`."""
        self.steps += 1
        self.hangs += 1
        self.statuses["hung"] += 1
        if sum(1 for e in self.examples if e["what"] == "hung") < 5:
            self.examples.append({"what": "hung", "problem": pid, "role": role, "detail": f"> {HANG_AFTER:g} s"})

    def summary(self) -> dict[str, Any]:
        """The figures of the tables (JSON-ready)."""
        t = np.array(self.times) if self.times else np.zeros(0)
        td = np.array(self.times_deadline) if self.times_deadline else np.zeros(0)
        g = np.array(self.gaps) if self.gaps else np.zeros(0)
        r = np.array(self.ratios) if self.ratios else np.zeros(0)
        pg = np.array(self.projected_gaps) if self.projected_gaps else np.zeros(0)
        return {
            "name": self.name,
            "kind": self.kind,
            "steps": self.steps,
            "nonfinite": self.nonfinite,
            "out_of_box": self.out_of_box,
            "out_of_box_1e9": self.out_of_box_1e9,
            "worst_excess": self.worst_excess,
            "row_violations": self.row_violations,
            "exceptions": self.exceptions,
            "hangs": self.hangs,
            "field_mismatch": self.field_mismatch,
            "statuses": dict(self.statuses),
            "causes": dict(self.causes),
            "time_samples": int(t.size),
            "time_median_us": float(np.median(t) * 1e6) if t.size else math.nan,
            "time_p99_us": float(np.percentile(t, 99) * 1e6) if t.size else math.nan,
            "time_max_ms": float(t.max() * 1e3) if t.size else math.nan,
            "deadline_time_p99_us": float(np.percentile(td, 99) * 1e6) if td.size else math.nan,
            "deadline_time_max_ms": float(td.max() * 1e3) if td.size else math.nan,
            "deadline_steps": self.deadline_steps,
            "deadline_misses": self.deadline_misses,
            "overruns": self.overruns,
            "compared": int(g.size),
            "worst_gap": float(g.max()) if g.size else math.nan,
            "best_gap": float(g.min()) if g.size else math.nan,
            "worst_ratio": float(r.max()) if r.size else math.nan,
            "best_ratio": float(r.min()) if r.size else math.nan,
            "ratio_compared": int(r.size),
            "suboptimal": self.suboptimal,
            "projected_compared": int(pg.size),
            "projected_worst_gap": float(pg.max()) if pg.size else math.nan,
            "fallback_on_feasible": self.fallback_on_feasible,
            "infeasible_not_fallback": self.infeasible_not_fallback,
            "examples": self.examples,
            "worst": self.worst,
            "gap_histogram": _histogram(g),
            "time_histogram": _time_histogram(t),
            "deadline_time_histogram": _time_histogram(td),
        }


#: Edges of the solve-time histograms: log10 of seconds, 1 µs to 100 s in twentieths of a decade.
TIME_BINS = np.round(np.arange(-6.0, 2.0001, 0.05), 2)


def _time_histogram(t: np.ndarray) -> list[int]:
    """Counts of ``log10(t)`` in `TIME_BINS` (clipped into the range)."""
    if not t.size:
        return [0] * (TIME_BINS.size - 1)
    lt = np.clip(np.log10(np.maximum(t, 1e-9)), TIME_BINS[0], TIME_BINS[-1] - 1e-9)
    return np.histogram(lt, bins=TIME_BINS)[0].astype(int).tolist()


def _histogram(g: np.ndarray) -> dict[str, int]:
    """Counts of log10 of the relative gap, in decades (``<=-16`` for rounding or better)."""
    out: Counter[str] = Counter()
    for v in g.tolist():
        if v <= 1e-16:
            out["<=-16"] += 1
        else:
            out[str(min(math.floor(math.log10(v)), 12))] += 1
    return dict(out)


@dataclass
class SequenceStats:
    """Warm solver against a fresh solver along correlated sequences, for one backend."""

    backend: str
    periods: int = 0
    compared: int = 0
    warm_worse: int = 0
    fresh_worse: int = 0
    worst_warm_gap: float = 0.0
    worst_fresh_gap: float = 0.0
    disagreements: Counter[str] = field(default_factory=Counter)
    examples: list[dict[str, Any]] = field(default_factory=list)

    def add(self, warm: Observation, fresh: Observation) -> None:
        """Compare the warm and fresh steps of one period."""
        self.periods += 1
        wv, fv = warm.status in VERIFIED, fresh.status in VERIFIED
        if wv != fv:
            self.disagreements[f"warm {warm.status or 'raised'} / fresh {fresh.status or 'raised'}"] += 1
        if warm.versus_fresh is None:
            return
        self.compared += 1
        gap = warm.versus_fresh
        if gap > GAP_TOL:
            self.warm_worse += 1
            if len(self.examples) < 5:
                self.examples.append({"problem": warm.pid, "gap": gap, "warm": warm.status, "message": warm.message})
        elif gap < -GAP_TOL:
            self.fresh_worse += 1
        self.worst_warm_gap = max(self.worst_warm_gap, gap)
        self.worst_fresh_gap = max(self.worst_fresh_gap, -gap)

    def summary(self) -> dict[str, Any]:
        """JSON-ready figures."""
        return {
            "backend": self.backend,
            "periods": self.periods,
            "compared": self.compared,
            "warm_worse": self.warm_worse,
            "fresh_worse": self.fresh_worse,
            "worst_warm_gap": self.worst_warm_gap,
            "worst_fresh_gap": self.worst_fresh_gap,
            "disagreements": dict(self.disagreements),
            "examples": self.examples,
        }


# -- capture of qpservo's log records and warnings -------------------------------------------------


class Capture(logging.Handler):
    """Counts qpservo's log records and the warnings raised from qpservo's modules while active.

    Attributes
    ----------
    levels
        Log records by level name.
    errors
        ERROR-level records (``log.exception``: an internal error a fallback caught), by the
        exception and the innermost qpservo frame, with counts.
    warnings
        Warnings from qpservo's modules, by category, place and message.
    """

    def __init__(self) -> None:
        super().__init__(level=logging.DEBUG)
        self.levels: Counter[str] = Counter()
        self.errors: Counter[str] = Counter()
        self.warnings: Counter[str] = Counter()

    def emit(self, record: logging.LogRecord) -> None:
        self.levels[record.levelname] += 1
        if record.levelno >= logging.ERROR:
            where = ""
            if record.exc_info and record.exc_info[1] is not None:
                exc = record.exc_info[1]
                frames = [f for f in traceback.extract_tb(exc.__traceback__) if "qpservo" in f.filename]
                if frames:
                    f = frames[-1]
                    where = f" at {f.filename.rsplit('qpservo/', 1)[-1]}:{f.lineno} ({f.name})"
                where = f"{type(exc).__name__}: {str(exc)[:80]}{where}"
            self.errors[where or record.getMessage()[:120]] += 1

    @contextmanager
    def active(self) -> Iterator[Capture]:
        """Install the handler (qpservo's records go here only) and the warnings hook."""
        logger = logging.getLogger("qpservo")
        saved = (logger.level, logger.propagate)
        logger.addHandler(self)
        logger.setLevel(logging.WARNING)
        logger.propagate = False
        original = warnings.showwarning

        def hook(message: Any, category: Any, filename: str, lineno: int, file: Any = None, line: Any = None) -> None:
            if "/qpservo/" in filename.replace("\\", "/"):
                place = filename.replace("\\", "/").rsplit("/qpservo/", 1)[-1]
                self.warnings[f"{category.__name__} at {place}:{lineno}: {str(message)[:80]}"] += 1

        with warnings.catch_warnings():
            warnings.simplefilter("always")
            warnings.filterwarnings("ignore", module="qpsolvers")
            warnings.filterwarnings("ignore", module=r"qpsolvers\..*")
            warnings.showwarning = hook
            try:
                yield self
            finally:
                warnings.showwarning = original
                logger.removeHandler(self)
                logger.setLevel(saved[0])
                logger.propagate = saved[1]

    def merge(self, other: dict[str, Any]) -> None:
        """Add a worker's counts."""
        self.levels.update(other.get("levels", {}))
        self.errors.update(other.get("errors", {}))
        self.warnings.update(other.get("warnings", {}))

    def summary(self) -> dict[str, Any]:
        """JSON-ready counts."""
        return {"levels": dict(self.levels), "errors": dict(self.errors), "warnings": dict(self.warnings)}


# -- the worker ------------------------------------------------------------------------------------


def _fuzz_unit(
    seed: int, pid: int, names: list[str], rotating: list[str], solvers: dict[str, Any], beat: Any
) -> list[Observation]:
    p, deadline = problem_of(seed, pid)
    rho = regularization_rho(p.Z, 1e-13)
    beat[0], beat[1], beat[2] = float(pid), -1.0, time.monotonic()  # the reference is watched too
    ref = reference(p, rho)
    beat[2] = 0.0
    chosen = [*names, rotating[pid % len(rotating)]] if rotating else list(names)
    out = []
    for k, name in enumerate(chosen):
        solver = solvers.setdefault(name, make_solver(name))
        dl = deadline if kind_of(name) == "qp" else None
        beat[0], beat[1], beat[2] = float(pid), float(k), time.monotonic()
        obs, _ = observe(
            name,
            pid,
            p,
            rho,
            ref,
            dl,
            lambda solver=solver, dl=dl: solver.solve(
                p.Z, p.dU, p.bounds, constraints=p.constraints, terms=p.terms, deadline=dl
            ),
        )
        beat[2] = 0.0
        obs.role = "fuzz"
        out.append(obs)
    out.append(Observation("reference", pid, ref.method, 0.0, None, status=str(ref.feasible), message=ref.message))
    out[-1].ref_state = ",".join(p.tags)
    return out


def _sequence_unit(seed: int, pid: int, backends: list[str], warm: dict[str, Any], beat: Any) -> list[Observation]:
    k = (pid - SEQUENCE_BASE) // SEQUENCE_LENGTH
    b = backends[k % len(backends)]
    name = f"qp-{b}"
    p = sequence_problem(seed, pid)
    rho = regularization_rho(p.Z, 1e-13)
    beat[0], beat[1], beat[2] = float(pid), -1.0, time.monotonic()
    ref = reference(p, rho)
    beat[2] = 0.0
    solver = warm.setdefault(b, QP(b))
    beat[0], beat[1], beat[2] = float(pid), 0.0, time.monotonic()
    ow, sw = observe(
        name,
        pid,
        p,
        rho,
        ref,
        None,
        lambda: solver.solve(p.Z, p.dU, p.bounds, constraints=p.constraints, terms=p.terms),
    )
    beat[0], beat[1], beat[2] = float(pid), 1.0, time.monotonic()
    of, sf = observe(
        name, pid, p, rho, ref, None, lambda: QP(b).solve(p.Z, p.dU, p.bounds, constraints=p.constraints, terms=p.terms)
    )
    beat[2] = 0.0
    ow.role, of.role = "warm", "fresh"
    if sw is not None and sf is not None and ow.status in VERIFIED and of.status in VERIFIED:
        fw, ff = stated_objective(p, rho, sw.dq), stated_objective(p, rho, sf.dq)
        ow.versus_fresh = (fw - ff) / max(0.5 * float(p.dU @ p.dU), abs(ff), abs(fw), 1e-300)
    return [ow, of]


def worker_context() -> Any:
    """The multiprocessing context of the workers: a fork server that has imported the campaign (a fresh
    worker after a hang starts in milliseconds, and never inherits the parent's threads)."""
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(["benchmarks.fuzz_solvers", "benchmarks.fuzz_problems", "qpservo"])
    return ctx


def _worker(conn: Any, beat: Any, mode: str, seed: int, pids: list[int], names: list[str], rotating: list[str]) -> None:
    """Run units and send their observations (the child side; blocks and errors go to the parent)."""
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    capture = Capture()
    solvers: dict[str, Any] = {}
    with capture.active():
        for pid in pids:
            try:
                if mode == "fuzz":
                    obs = _fuzz_unit(seed, pid, names, rotating, solvers, beat)
                else:
                    obs = _sequence_unit(seed, pid, names, solvers, beat)
            except Exception as exc:  # a bug of the campaign itself: report it, do not hide it
                conn.send(("error", pid, "".join(traceback.format_exception(exc))[-2000:]))
                continue
            conn.send(("obs", pid, obs))
    conn.send(("end", capture.summary(), time.process_time()))


@dataclass
class FuzzResult:
    """The property fuzz's (or the sequences') findings."""

    mode: str
    seed: int
    stats: dict[str, SolverStats]
    sequences: dict[str, SequenceStats]
    units: int
    references: Counter[str]
    reference_failures: list[str]
    tags: Counter[str]
    hangs: list[dict[str, Any]]
    campaign_errors: list[str]
    capture: Capture
    elapsed: float
    cpu: float = 0.0

    @property
    def steps(self) -> int:
        """Solves made (hung ones included)."""
        return sum(s.steps for s in self.stats.values())

    def summary(self) -> dict[str, Any]:
        """JSON-ready figures."""
        return {
            "mode": self.mode,
            "seed": self.seed,
            "units": self.units,
            "steps": self.steps,
            "references": dict(self.references),
            "reference_failures": self.reference_failures[:10],
            "tags": dict(self.tags),
            "hangs": self.hangs,
            "campaign_errors": self.campaign_errors,
            "log": self.capture.summary(),
            "elapsed_s": self.elapsed,
            "cpu_s": self.cpu,
            "solvers": {k: s.summary() for k, s in self.stats.items()},
            "sequences": {k: s.summary() for k, s in self.sequences.items()},
        }


def run_fuzz(
    steps: int,
    *,
    seed: int,
    mode: str = "fuzz",
    jobs: int = 1,
    progress: Callable[[int], None] | None = None,
) -> FuzzResult:
    """Make about ``steps`` fuzzed solves in worker processes.

    Parameters
    ----------
    steps
        Number of solves to make (about).
    seed
        Seed of the problem stream.
    mode
        ``"fuzz"``: random problems, each solved by every direct QP backend, every baseline and one
        ``qpsolvers:NAME`` backend in turn (persistent instances, warm-started from the previous,
        unrelated problem); ``"sequences"``: correlated sequences, warm against fresh, the backends in
        turn by sequence.
    jobs
        Worker processes (problems are dealt out in blocks).
    progress
        Called with the number of solves made, now and then.

    Returns
    -------
    FuzzResult
    """
    t0 = time.perf_counter()
    backends = qp_backends()
    if mode == "fuzz":
        rotating = [f"qp-{b}" for b in backends if b.startswith("qpsolvers:")]
        names = [n for n in solver_names() if n not in rotating]
        per_unit = len(names) + (1 if rotating else 0)
        first = 0
        worker_names = names
    else:
        rotating = []
        names = [f"qp-{b}" for b in backends]
        per_unit = 2
        first = SEQUENCE_BASE
        worker_names = backends
    units = max(1, math.ceil(steps / per_unit))
    if mode == "sequences":
        units = max(SEQUENCE_LENGTH, units)
    all_pids = list(range(first, first + units))
    stats = {n: SolverStats(n, kind_of(n)) for n in (*names, *rotating)}
    sequences = {b: SequenceStats(b) for b in backends} if mode == "sequences" else {}
    refs: Counter[str] = Counter()
    ref_failures: list[str] = []
    tags: Counter[str] = Counter()
    hangs: list[dict[str, Any]] = []
    errors: list[str] = []
    capture = Capture()
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    ctx = worker_context()
    block = SEQUENCE_LENGTH if mode == "sequences" else 64
    blocks = [all_pids[i : i + block] for i in range(0, len(all_pids), block)]
    queues: list[list[int]] = [[] for _ in range(max(1, jobs))]
    for i, b in enumerate(blocks):
        queues[i % len(queues)].extend(b)
    done_steps = 0
    last_report = 0
    cpu = 0.0

    def start(pids: list[int]) -> tuple[Any, Any, Any]:
        parent, child = ctx.Pipe(duplex=False)
        beat = ctx.Array("d", 3, lock=False)
        proc = ctx.Process(target=_worker, args=(child, beat, mode, seed, pids, worker_names, rotating), daemon=True)
        proc.start()
        child.close()
        return proc, parent, beat

    active = []
    for q in queues:
        if q:
            proc, conn, beat = start(q)
            active.append({"proc": proc, "conn": conn, "beat": beat, "pids": q, "next": 0})
    while active:
        for w in list(active):
            conn = w["conn"]
            got = False
            try:
                while conn.poll(0.05 if len(active) > 1 else 0.25):
                    got = True
                    msg = conn.recv()
                    if msg[0] == "obs":
                        pid, obs = msg[1], msg[2]
                        w["next"] = w["pids"].index(pid) + 1
                        if mode == "fuzz":
                            ref = obs[-1]
                            refs[
                                f"{ref.role}: {dict(true='ok', false='infeasible').get(ref.status.lower(), 'failed')}"
                            ] += 1
                            if ref.status.lower() not in ("true", "false") and len(ref_failures) < 50:
                                ref_failures.append(f"problem {pid}: {ref.message}")
                            tags.update(t for t in ref.ref_state.split(",") if t)
                            obs = obs[:-1]
                        for o in obs:
                            stats[o.solver].add(o)
                            done_steps += 1
                        if mode == "sequences" and len(obs) == 2:
                            k = (pid - SEQUENCE_BASE) // SEQUENCE_LENGTH
                            sequences[backends[k % len(backends)]].add(obs[0], obs[1])
                    elif msg[0] == "error":
                        errors.append(f"problem {msg[1]}: {msg[2]}")
                        w["next"] = w["pids"].index(msg[1]) + 1
                    elif msg[0] == "end":
                        capture.merge(msg[1])
                        cpu += float(msg[2])
                        w["proc"].join(timeout=5)
                        active.remove(w)
                        break
            except (EOFError, OSError):
                # The worker died without saying why (a crash in a C extension): count it and go on.
                pid = w["pids"][w["next"]] if w["next"] < len(w["pids"]) else -1
                errors.append(f"worker died at problem {pid} (exit code {w['proc'].exitcode})")
                active.remove(w)
                rest = w["pids"][w["next"] + 1 :]
                if rest:
                    proc, conn, beat = start(rest)
                    active.append({"proc": proc, "conn": conn, "beat": beat, "pids": rest, "next": 0})
                continue
            if got or w not in active:
                continue
            beat = w["beat"]
            waited = time.monotonic() - beat[2] if beat[2] > 0.0 else 0.0
            if waited > (REFERENCE_HANG_AFTER if beat[1] < 0.0 else HANG_AFTER):
                pid, k = int(beat[0]), int(beat[1])
                w["proc"].kill()
                w["proc"].join(timeout=5)
                active.remove(w)
                if k < 0:
                    # The reference (quadprog can cycle on degenerate rows) hung: skip the problem.
                    refs["reference: hung"] += 1
                    ref_failures.append(f"problem {pid}: the reference hung (> {REFERENCE_HANG_AFTER:g} s), skipped")
                elif mode == "fuzz":
                    chosen = [*names, rotating[pid % len(rotating)]] if rotating else list(names)
                    name, role = chosen[k], "fuzz"
                else:
                    name = f"qp-{backends[((pid - SEQUENCE_BASE) // SEQUENCE_LENGTH) % len(backends)]}"
                    role = "warm" if k == 0 else "fresh"
                if k >= 0:
                    stats[name].hung(pid, role)
                    done_steps += 1
                    hangs.append({"solver": name, "problem": pid, "role": role})
                i = w["pids"].index(pid)
                rest = w["pids"][i + 1 :]
                if rest:
                    proc, conn, beat = start(rest)
                    active.append({"proc": proc, "conn": conn, "beat": beat, "pids": rest, "next": 0})
        if progress is not None and done_steps - last_report >= 2000:
            last_report = done_steps
            progress(done_steps)
    return FuzzResult(
        mode,
        seed,
        stats,
        sequences,
        units,
        refs,
        ref_failures,
        tags,
        hangs,
        errors,
        capture,
        time.perf_counter() - t0,
        cpu,
    )


# -- reproductions ---------------------------------------------------------------------------------


def _literal(a: np.ndarray) -> str:
    """``np.array([...])`` that rebuilds ``a`` bit for bit (``repr`` of a float round-trips)."""
    a = np.asarray(a, dtype=float)
    text = repr(a.tolist()).replace("inf", "np.inf").replace("nan", "np.nan")
    return f"np.array({text})"


def problem_repro(p: Problem, *, baseline: bool = False) -> str:
    """Python code that rebuilds ``p`` exactly (with the velocity and acceleration boxes if ``baseline``)."""
    b = p.bounds
    extra = ""
    if baseline:
        extra = (
            f", velocity_lb={_literal(b.velocity_lb)}, velocity_ub={_literal(b.velocity_ub)}"
            f", acceleration_lb={_literal(b.acceleration_lb)}, acceleration_ub={_literal(b.acceleration_ub)}"
            f", previous={_literal(b.previous)}"
        )
    rows = [
        f"LinearInequality({_literal(c.G)}, {_literal(c.h)}, soft={bool(c.soft)}, weight={float(c.weight)!r})"
        for c in p.constraints
    ]
    terms = [f"QuadraticTerm({_literal(t.P)}, {_literal(t.r)})" for t in p.terms]
    return "\n".join(
        [
            "import numpy as np",
            "from qpservo import Bounds",
            "from qpservo.solvers import QP, LinearInequality, QuadraticTerm",
            f"Z = {_literal(p.Z)}",
            f"dU = {_literal(p.dU)}",
            f"bounds = Bounds({_literal(b.lb)}, {_literal(b.ub)}{extra})",
            f"constraints = ({', '.join(rows)}{',' if len(rows) == 1 else ''})",
            f"terms = ({', '.join(terms)}{',' if len(terms) == 1 else ''})",
        ]
    )


def fresh_check(seed: int, pid: int, solver: str) -> dict[str, Any]:
    """Solve problem ``pid`` again with a fresh solver: does the finding reproduce without warm state?"""
    p = sequence_problem(seed, pid) if pid >= SEQUENCE_BASE else problem_of(seed, pid)[0]
    rho = regularization_rho(p.Z, 1e-13)
    ref = reference(p, rho)
    s = make_solver(solver)
    t0 = time.perf_counter()
    try:
        step = s.solve(p.Z, p.dU, p.bounds, constraints=p.constraints, terms=p.terms)
    except Exception as exc:
        return {"raised": f"{type(exc).__name__}: {exc}", "time_s": time.perf_counter() - t0}
    out: dict[str, Any] = {"status": str(step.status), "message": step.message, "time_s": time.perf_counter() - t0}
    if ref.dq is not None and np.isfinite(step.dq).all():
        f = stated_objective(p, rho, step.dq)
        out["gap"] = (f - ref.objective) / max(0.5 * float(p.dU @ p.dU), abs(ref.objective), 1e-300)
        out["max_abs_dq"] = float(np.abs(step.dq).max())
    return out


def _fresh_child(conn: Any, seed: int, pid: int, solver: str) -> None:
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    logging.getLogger("qpservo").setLevel(logging.CRITICAL)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        conn.send(fresh_check(seed, pid, solver))


def fresh_checks(seed: int, items: list[tuple[int, str]], *, timeout: float = 10.0) -> list[dict[str, Any]]:
    """`fresh_check` of each ``(problem, solver)`` in a child process, stopped after ``timeout`` seconds.

    Returns
    -------
    list of dict
        Each with ``problem``, ``solver`` and ``summary`` (a line of text), and the check's fields.
    """
    ctx = worker_context()
    out = []
    for pid, solver in items:
        parent, child = ctx.Pipe(duplex=False)
        proc = ctx.Process(target=_fresh_child, args=(child, seed, pid, solver), daemon=True)
        proc.start()
        child.close()
        got: dict[str, Any] = {}
        if parent.poll(timeout):
            try:
                got = parent.recv()
            except EOFError:
                got = {"died": True}
        proc.kill()
        proc.join(timeout=5)
        if not got:
            text = f"still running after {timeout:g} s"
        elif "raised" in got:
            text = f"raised {got['raised']}"
        elif got.get("died"):
            text = "the process died"
        else:
            text = f"{got['status']} in {got['time_s'] * 1e3:.3g} ms"
            if "gap" in got:
                text += f", gap {got['gap']:.3g}, largest |dq| {got['max_abs_dq']:.3g} rad"
        out.append({"problem": pid, "solver": solver, "summary": text, **got})
    return out
