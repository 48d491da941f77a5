"""Fault injection: QP backends that raise, return nothing or garbage, overshoot, lie, or are slow.

A `FaultyBackend` wraps a real backend (`qpservo.solvers.backends.make_backend`) and implements the
`QPBackend` protocol, so ``QP(backend=FaultyBackend(...))`` uses it like any backend of a user's. When
*armed* it misbehaves in one way (`FAULTS`); otherwise it passes the call through.

`run_fault_trials`: for each fault and each real backend, on realistic problems (a PA10 image
Jacobian, the velocity box; a third of them with soft field-of-view rows): a healthy step, the
faulty step, then a healthy step again. The faulty step must be finite and inside the box, with
the status the fault calls for (`EXPECTED`); the step after must be a verified optimum equal to a
fresh solver's (*recovery in one step*); with ``strict=True`` the faulty step must raise
`qpservo.SolverError`.

`run_fault_loops`: the closed loop (`qpservo.simulate`) with a backend that misbehaves on a random
10 % of its calls: no crash, no limit broken, every faulty step a fallback (or a deadline, or a
polished step for an overshoot), and the step after a faulty one not.
"""

from __future__ import annotations

import math
import time
from collections import Counter
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from qpservo.errors import SolverError
from qpservo.solvers import QP, BackendResult, LinearInequality
from qpservo.solvers.backends import make_backend

from .fuzz_problems import Problem, reference, regularization_rho, stated_objective

__all__ = ["EXPECTED", "FAULTS", "FaultyBackend", "run_fault_loops", "run_fault_trials"]

#: Each fault, and what it does when armed.
FAULTS: dict[str, str] = {
    "raises": "raises RuntimeError",
    "raises-memory": "raises MemoryError",
    "returns-none": "returns None instead of a BackendResult",
    "x-none": "BackendResult with x = None, ok = False",
    "nan": "an answer with a NaN, flagged optimal",
    "inf": "an answer with an inf, flagged optimal",
    "wrong-shape": "an answer one entry short, flagged optimal",
    "matrix": "an (n, 1) answer, flagged optimal",
    "string": "a string as the answer, flagged optimal",
    "bad-fields": "a result whose iterations are not a number",
    "not-a-result": "an object without the BackendResult fields",
    "out-of-box": "the true answer pushed far outside the box, flagged optimal",
    "overshoot": "the true answer 1e-6 rad past a bound, flagged optimal",
    "wrong-inside": "a random point inside the box, flagged optimal (a lie)",
    "stopped-short": "the true answer, flagged not optimal (iteration limit)",
    "slow": "sleeps 20 ms, then the true answer (a 5 ms deadline)",
    "slow-no-deadline": "sleeps 20 ms, then the true answer (no deadline)",
}

_FALLBACK = {"fallback"}
#: The statuses a faulty step may end in; soft-row problems may also be rescued (``polished``).
EXPECTED: dict[str, set[str]] = {
    "raises": _FALLBACK,
    "raises-memory": _FALLBACK,
    "returns-none": _FALLBACK,
    "x-none": _FALLBACK,
    "nan": _FALLBACK,
    "inf": _FALLBACK,
    "wrong-shape": _FALLBACK,
    "matrix": _FALLBACK,
    "string": _FALLBACK,
    "bad-fields": _FALLBACK,
    "not-a-result": _FALLBACK,
    "out-of-box": {"polished", "projected"},
    "overshoot": {"polished", "projected"},
    "wrong-inside": {"optimal", "polished", "projected"},
    "stopped-short": {"polished", "fallback"},
    "slow": {"deadline"},
    "slow-no-deadline": {"optimal", "polished"},
}
#: Faults after which the soft-row rescue (the exact method from a feasible point) may answer.
_RESCUABLE = {"x-none", "nan", "inf", "wrong-shape", "matrix", "string"}
#: Faults whose step must raise SolverError with ``strict=True``.
_STRICT_RAISES = {k for k, v in EXPECTED.items() if v <= {"fallback", "deadline"}}


class _NotAResult:
    x = None


class FaultyBackend:
    """A real backend that misbehaves in one way while `armed`.

    Parameters
    ----------
    backend
        The real backend's name (``"daqp"``, ``"proxqp"``, ``"osqp"``).
    fault
        A key of `FAULTS`.
    seed
        Seed of the lies (``wrong-inside``) and of `schedule`.
    rate
        With a rate, each call is armed with this probability (for the loop runs).
    """

    def __init__(self, backend: str, fault: str, *, seed: int = 0, rate: float | None = None) -> None:
        if fault not in FAULTS:
            raise ValueError(f"fault: expected one of {sorted(FAULTS)}, got {fault!r}")
        self.real = make_backend(backend, tolerance=1e-10)
        self.fault = fault
        self.name = f"{backend}+{fault}"
        self.armed = False
        self.rate = rate
        self.rng = np.random.default_rng(seed)
        self.calls: list[bool] = []
        self.resets = 0

    def solve(self, problem: Any, *, x0: Any = None, time_limit: float | None = None) -> Any:
        """The real backend's answer, or the fault's."""
        armed = self.armed if self.rate is None else bool(self.rng.random() < self.rate)
        self.calls.append(armed)
        if not armed:
            return self.real.solve(problem, x0=x0, time_limit=time_limit)
        f = self.fault
        if f == "raises":
            raise RuntimeError("injected fault")
        if f == "raises-memory":
            raise MemoryError("injected fault")
        if f == "returns-none":
            return None
        if f == "x-none":
            return BackendResult(None, False, "injected failure", 0)
        if f == "not-a-result":
            return _NotAResult()
        if f in ("slow", "slow-no-deadline"):
            time.sleep(0.02)
            return self.real.solve(problem, x0=x0)
        good = self.real.solve(problem, x0=x0, time_limit=time_limit)
        x = np.zeros(problem.nx) if good.x is None else np.array(good.x, dtype=float)
        lb, ub = np.asarray(problem.lb), np.asarray(problem.ub)
        if f == "nan":
            x[0] = math.nan
        elif f == "inf":
            x[-1] = math.inf
        elif f == "wrong-shape":
            x = x[:-1]
        elif f == "matrix":
            x = x[:, None]
        elif f == "string":
            return BackendResult("garbage", True, "optimal", 1)  # type: ignore[arg-type]
        elif f == "bad-fields":
            return BackendResult(x, True, "optimal", "many")  # type: ignore[arg-type]
        elif f == "out-of-box":
            span = np.where(np.isfinite(ub - lb), ub - lb, 1.0)
            x = x + 10.0 * (span + 1.0) * np.where(self.rng.random(x.shape[0]) < 0.5, -1.0, 1.0)
        elif f == "overshoot":
            i = int(self.rng.integers(problem.n))
            x[i] = (ub[i] + 1e-6) if np.isfinite(ub[i]) else (lb[i] - 1e-6)
        elif f == "wrong-inside":
            lo = np.where(np.isfinite(lb), lb, -1.0)
            hi = np.where(np.isfinite(ub), ub, 1.0)
            x = lo + (hi - lo) * self.rng.random(x.shape[0])
        elif f == "stopped-short":
            return BackendResult(x, False, "iteration limit", 1000)
        return BackendResult(x, True, "optimal", int(good.iterations))

    def reset(self) -> None:
        """Reset the real backend's workspace."""
        self.resets += 1
        self.real.reset()


def trial_problems(rng: np.random.Generator, count: int) -> list[Problem]:
    """Realistic problems: a PA10 image Jacobian of 1-4 points, a velocity box that binds half the time."""
    from benchmarks.common import pa10_models
    from qpservo import Bounds
    from qpservo.camera import point_interaction

    robot, camera = pa10_models()
    out = []
    for k in range(count):
        q = robot.q_min + (robot.q_max - robot.q_min) * rng.uniform(0.3, 0.7, size=robot.nq)
        J = robot.camera_jacobian(q)
        npts = int(rng.integers(1, 5))
        uv = np.column_stack((rng.uniform(100, camera.width - 100, npts), rng.uniform(100, camera.height - 100, npts)))
        z = rng.uniform(0.3, 1.5, npts)
        Z = point_interaction(camera.fx, camera.fy, camera.cx, camera.cy, uv, z) @ J
        dU = rng.normal(size=2 * npts) * 10.0 ** rng.uniform(0.0, 2.5)
        span = 0.01
        v = robot.v_max * span
        bounds = Bounds(-v, v)
        rows: tuple[LinearInequality, ...] = ()
        if k % 3 == 2:
            s = uv.ravel()
            hi = np.tile([camera.width - 10.5, camera.height - 10.5], npts)
            lo = np.full(2 * npts, 9.5)
            rows = (LinearInequality(np.concatenate((Z, -Z)), np.concatenate((hi - s, s - lo)), True, 1e4, "fov"),)
        out.append(Problem(Z, dU, bounds, rows, (), ("pa10", "fov-rows") if rows else ("pa10",)))
    return out


@dataclass
class FaultStats:
    """What one fault did, over every backend and problem."""

    fault: str
    trials: int = 0
    backend_called: int = 0
    statuses: Counter[str] = field(default_factory=Counter)
    unexpected: int = 0
    nonfinite: int = 0
    out_of_box: int = 0
    raised: int = 0
    recovered: int = 0
    not_recovered: int = 0
    strict_trials: int = 0
    strict_solver_error: int = 0
    strict_other: Counter[str] = field(default_factory=Counter)
    wrong_optimum: int = 0
    examples: list[str] = field(default_factory=list)

    def summary(self) -> dict[str, Any]:
        """JSON-ready figures."""
        return {
            "fault": self.fault,
            "what": FAULTS[self.fault],
            "expected": sorted(EXPECTED[self.fault]),
            "trials": self.trials,
            "backend_called": self.backend_called,
            "statuses": dict(self.statuses),
            "unexpected": self.unexpected,
            "nonfinite": self.nonfinite,
            "out_of_box": self.out_of_box,
            "raised": self.raised,
            "recovered": self.recovered,
            "not_recovered": self.not_recovered,
            "strict_trials": self.strict_trials,
            "strict_solver_error": self.strict_solver_error,
            "strict_other": dict(self.strict_other),
            "wrong_optimum": self.wrong_optimum,
            "examples": self.examples[:5],
        }


def _gap(p: Problem, dq: np.ndarray) -> float:
    rho = regularization_rho(p.Z, 1e-13)
    ref = reference(p, rho)
    if ref.dq is None:
        return math.nan
    f = stated_objective(p, rho, dq)
    return (f - ref.objective) / max(0.5 * float(p.dU @ p.dU), abs(ref.objective), 1e-300)


def run_fault_trials(problems: int, *, seed: int, backends: tuple[str, ...] = ("daqp", "proxqp", "osqp")) -> dict:
    """Every fault on every backend: healthy step, faulty step, healthy step, and the strict variant.

    Parameters
    ----------
    problems
        Problems per (fault, backend).
    seed
        Seed of the problems.
    backends
        The real backends the faults wrap.

    Returns
    -------
    dict
        Per fault: `FaultStats.summary`; and ``"steps"``, the solves made.
    """
    rng = np.random.default_rng([seed, 31337])
    pool = trial_problems(rng, max(problems, 3))
    out: dict[str, Any] = {}
    steps = 0
    for fault in FAULTS:
        st = FaultStats(fault)
        deadline = 0.005 if fault == "slow" else None
        for backend in backends:
            for j in range(problems):
                p = pool[j % len(pool)]
                q = pool[(j + 1) % len(pool)]
                fb = FaultyBackend(backend, fault, seed=seed + j)
                solver = QP(fb, warm_active_set=False)
                solver.solve(p.Z, p.dU, p.bounds, constraints=p.constraints)
                fb.armed = True
                before = len(fb.calls)
                st.trials += 1
                try:
                    step = solver.solve(p.Z, p.dU, p.bounds, constraints=p.constraints, deadline=deadline)
                except Exception as exc:  # an escape is the defect this trial looks for
                    st.raised += 1
                    st.examples.append(f"{backend}: {type(exc).__name__}: {exc}")
                    fb.armed = False
                    steps += 2
                    continue
                fb.armed = False
                steps += 3
                st.backend_called += int(len(fb.calls) > before and fb.calls[before])
                status = str(step.status)
                st.statuses[status] += 1
                allowed = set(EXPECTED[fault])
                if fault in _RESCUABLE and p.constraints and all(c.soft for c in p.constraints):
                    allowed.add("polished")
                if status not in allowed:
                    st.unexpected += 1
                    st.examples.append(f"{backend}: {status} ({step.message[:120]})")
                if not np.isfinite(step.dq).all():
                    st.nonfinite += 1
                elif not p.bounds.contains(step.dq, tol=0.0):
                    st.out_of_box += 1
                if status in ("optimal", "polished") and _gap(p, step.dq) > 1e-6:
                    st.wrong_optimum += 1
                    st.examples.append(f"{backend}: {status} but suboptimal by {_gap(p, step.dq):.3g}")
                nxt = solver.solve(q.Z, q.dU, q.bounds, constraints=q.constraints)
                fresh = QP(backend, warm_active_set=False).solve(q.Z, q.dU, q.bounds, constraints=q.constraints)
                rho = regularization_rho(q.Z, 1e-13)
                same = math.isclose(
                    stated_objective(q, rho, nxt.dq),
                    stated_objective(q, rho, fresh.dq),
                    rel_tol=1e-6,
                    abs_tol=1e-9 * (1.0 + 0.5 * float(q.dU @ q.dU)),
                )
                if str(nxt.status) in ("optimal", "polished") and same:
                    st.recovered += 1
                else:
                    st.not_recovered += 1
                    st.examples.append(f"{backend}: next step {nxt.status} ({nxt.message[:100]})")
                if fault in _STRICT_RAISES and not (fault in _RESCUABLE and p.constraints):
                    st.strict_trials += 1
                    fs = FaultyBackend(backend, fault, seed=seed + j)
                    fs.armed = True
                    strict = QP(fs, warm_active_set=False, strict=True)
                    steps += 1
                    try:
                        strict.solve(p.Z, p.dU, p.bounds, constraints=p.constraints, deadline=deadline)
                    except SolverError:
                        st.strict_solver_error += 1
                    except Exception as exc:
                        st.strict_other[type(exc).__name__] += 1
                    else:
                        st.strict_other["no error"] += 1
        out[fault] = st.summary()
    out["steps"] = steps
    return out


def run_fault_loops(*, seed: int, max_steps: int | None = None) -> dict[str, Any]:
    """`qpservo.simulate` on the medium sequence (3 points, ΔT = 10 ms) with a backend faulty on 10 % of calls.

    Parameters
    ----------
    seed
        Seed of the fault schedule.
    max_steps
        Cut the sequence (for quick runs).

    Returns
    -------
    dict
        Per fault and backend: steps, faulty calls, statuses of the faulty steps, steps after a fault
        that fell back again, crashes and limit violations.
    """
    from benchmarks.common import pa10_models
    from qpservo import simulate

    robot, camera = pa10_models()
    out: dict[str, Any] = {}
    loops = ("raises", "returns-none", "nan", "wrong-shape", "out-of-box", "wrong-inside", "stopped-short", "slow")
    for fault in loops:
        for backend in ("daqp", "proxqp", "osqp"):
            fb = FaultyBackend(backend, fault, seed=seed, rate=0.1)
            solver = QP(fb, warm_active_set=False)
            key = f"{fault}/{backend}"
            try:
                tr = simulate(
                    robot,
                    camera,
                    "medium",
                    3,
                    solver=solver,
                    dt=0.010,
                    tau=0.002,
                    deadline=0.004 if fault == "slow" else None,
                    max_steps=max_steps,
                )
            except Exception as exc:  # a crash of the loop is the defect this run looks for
                out[key] = {"crash": f"{type(exc).__name__}: {exc}"}
                continue
            solved = [k for k in range(tr.steps) if tr.status[k] not in ("lost", "overrun")]
            armed = fb.calls[: len(solved)]
            faulty = [solved[i] for i, a in enumerate(armed) if a]
            after = [solved[i + 1] for i, a in enumerate(armed[:-1]) if a and not armed[i + 1]]
            s = tr.summary()
            out[key] = {
                "steps": tr.steps,
                "faulty_steps": len(faulty),
                "faulty_statuses": dict(Counter(str(tr.status[k]) for k in faulty)),
                "after_fault": len(after),
                "after_fault_fallback": sum(1 for k in after if tr.status[k] in ("fallback", "deadline")),
                "velocity_violations": s["velocity_violations"],
                "position_violations": s["position_violations"],
                "fallbacks": s["fallbacks"],
                "deadline_misses": s["deadline_misses"],
                "max_error_after_start_px": s["max_error_after_start_px"],
                "crash": "",
            }
    return out
