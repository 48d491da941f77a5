"""Random step problems for the fuzz campaign, and independent references for their optimum.

A `Problem` is one call of ``solver.solve(Z, dU, bounds, constraints=..., terms=...)``. `random_problem`
draws the hard cases the reliability issue lists: 1-4 points (2-8 task rows) on 1-9 joints, image
Jacobians that are rank-deficient, have zero rows or columns or column scales from 1e-6 to 1e6, errors
up to 1e6 px, boxes that are tiny, exclude 0, are one-sided infinite or have ``lb = ub``, field-of-view
style rows (soft or hard), random hard and soft rows (some infeasible), and diagonal and dense terms.
`perturb` moves a problem a little (a warm-started sequence of correlated periods).

The references solve the *stated* problem (`stated_objective`), independently of qpservo:

- box only: scipy's bounded-variable least squares (``lsq_linear(method="bvls")``) on the stacked
  ``[Z; √ρ I]``, ``[dU; 0]``, with the joints that have ``lb = ub`` eliminated;
- with rows or terms: quadprog (Goldfarb-Idnani) on the factor ``R`` of the QR factorisation of the
  stacked least-squares matrix (``factorized=True``: the Hessian is never formed, so its condition
  number is not squared), slacks for soft rows as in qpservo, ``lb = ub`` joints as equalities.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import quadprog
from scipy.linalg import qr, solve_triangular
from scipy.optimize import lsq_linear

from qpservo import Bounds
from qpservo.solvers import LinearInequality, QuadraticTerm

FloatArray = np.ndarray

__all__ = [
    "Problem",
    "Reference",
    "hard_row_violation",
    "perturb",
    "random_problem",
    "reference",
    "regularization_rho",
    "stated_objective",
]

#: Where a camera's image would be, for field-of-view style rows [px].
IMAGE = (1024.0, 768.0)


@dataclass(frozen=True)
class Problem:
    """One step problem, as a solver's ``solve`` takes it.

    Attributes
    ----------
    Z
        ``(2N, n)`` image Jacobian [px/rad].
    dU
        ``(2N,)`` pixel error [px].
    bounds
        The box (and the velocity and acceleration boxes the baselines know).
    constraints
        Rows ``G dq <= h``.
    terms
        Objective terms.
    tags
        What makes this problem hard (``"rank-deficient"``, ``"col-scale"``, ``"excludes-0"``, ...).
    """

    Z: FloatArray
    dU: FloatArray
    bounds: Bounds
    constraints: tuple[LinearInequality, ...] = ()
    terms: tuple[QuadraticTerm, ...] = ()
    tags: tuple[str, ...] = field(default_factory=tuple)

    @property
    def n(self) -> int:
        """Number of joints."""
        return int(self.Z.shape[1])

    @property
    def has_rows(self) -> bool:
        """Whether the problem has inequality rows."""
        return bool(self.constraints)

    @property
    def all_soft(self) -> bool:
        """Whether every row is soft (the problem is then always feasible)."""
        return all(c.soft for c in self.constraints)


@dataclass(frozen=True)
class Reference:
    """An independent solution of a problem.

    Attributes
    ----------
    dq
        ``(n,)`` the reference step, or None (infeasible, or the reference failed).
    objective
        `stated_objective` at ``dq`` (nan without one).
    method
        ``"bvls"`` or ``"quadprog"``.
    feasible
        False when the reference found the hard rows infeasible; None when it failed otherwise.
    message
        What went wrong, if anything.
    """

    dq: FloatArray | None
    objective: float
    method: str
    feasible: bool | None
    message: str = ""


def regularization_rho(Z: FloatArray, regularization: float) -> float:
    """The stated ρ: ``regularization`` × ``‖Z‖²_F / n``, at least ``regularization``."""
    flat = Z.ravel()
    return regularization * max(float(flat @ flat) / Z.shape[1], 1.0)


def stated_objective(p: Problem, rho: float, dq: FloatArray) -> float:
    """``½‖Z dq − dU‖² + ½ρ‖dq‖² + Σ terms + Σ_soft ½ w σ²`` with each slack the least one ``dq`` needs."""
    r = p.Z @ dq - p.dU
    value = 0.5 * float(r @ r) + 0.5 * rho * float(dq @ dq)
    for t in p.terms:
        P = np.asarray(t.P, dtype=float)
        quad = float(P @ (dq * dq)) if P.ndim == 1 else float(dq @ P @ dq)
        value += 0.5 * quad + float(np.asarray(t.r, dtype=float) @ dq)
    for c in p.constraints:
        if c.soft:
            sigma = max(float((np.asarray(c.G) @ dq - np.asarray(c.h)).max(initial=0.0)), 0.0)
            value += 0.5 * float(c.weight) * sigma * sigma
    return value


def hard_row_violation(p: Problem, dq: FloatArray) -> float:
    """The largest violation of a hard row, relative to the row's scale (``|G_i| |dq| + |h_i|``)."""
    worst = 0.0
    for c in p.constraints:
        if c.soft:
            continue
        G, h = np.asarray(c.G), np.asarray(c.h)
        gap = G @ dq - h
        scale = np.abs(G) @ np.abs(dq) + np.abs(h) + 1e-300
        worst = max(worst, float((gap / scale).max(initial=0.0)))
    return worst


# -- the generator ---------------------------------------------------------------------------------


def _log_uniform(rng: np.random.Generator, lo: float, hi: float, size: int | None = None) -> FloatArray:
    return np.asarray(10.0 ** rng.uniform(lo, hi, size=size))


def _jacobian(rng: np.random.Generator, m: int, n: int, tags: list[str], realistic: FloatArray | None) -> FloatArray:
    if realistic is not None and realistic.shape == (m, n) and rng.random() < 0.5:
        Z = realistic.copy()
        tags.append("pa10")
    else:
        Z = rng.normal(size=(m, n)) * _log_uniform(rng, 0.0, 4.0)
    u = rng.random(6)
    if u[0] < 0.15 and min(m, n) > 1:
        rank = int(rng.integers(1, min(m, n)))
        Z = (rng.normal(size=(m, rank)) @ rng.normal(size=(rank, n))) * float(np.abs(Z).mean() + 1.0)
        tags.append("rank-deficient")
    if u[1] < 0.10 and m >= 4:
        Z[2:4] = Z[0:2] * (1.0 + 1e-12 * rng.normal())
        tags.append("duplicate-point")
    if u[2] < 0.10:
        rows = rng.random(m) < 0.5
        rows[int(rng.integers(m))] = True
        Z[rows] = 0.0
        tags.append("zero-rows")
    if u[3] < 0.08:
        Z[:, int(rng.integers(n))] = 0.0
        tags.append("zero-column")
    if u[4] < 0.20:
        Z = Z * _log_uniform(rng, -6.0, 6.0, size=n)[None, :]
        tags.append("col-scale")
    if u[5] < 0.01:
        Z = np.zeros((m, n))
        tags.append("zero-Z")
    return Z


def _box(rng: np.random.Generator, n: int, tags: list[str]) -> tuple[FloatArray, FloatArray]:
    style = rng.choice(["velocity", "tiny", "mixed", "huge"], p=[0.35, 0.1, 0.5, 0.05])
    if style == "velocity":
        v = _log_uniform(rng, -4.0, -1.0, size=n)
        return -v, v.copy()
    if style == "tiny":
        tags.append("tiny-box")
        v = _log_uniform(rng, -12.0, -6.0, size=n)
        return -v, v.copy()
    if style == "huge":
        tags.append("huge-box")
        v = _log_uniform(rng, 2.0, 6.0, size=n)
        return -v, v.copy()
    lb, ub = np.empty(n), np.empty(n)
    for i in range(n):
        kind = rng.choice(
            ["sym", "asym", "excl0", "lower-inf", "upper-inf", "free", "fixed", "fixed0", "tiny"],
            p=[0.25, 0.15, 0.15, 0.1, 0.1, 0.05, 0.08, 0.04, 0.08],
        )
        v = float(_log_uniform(rng, -4.0, -1.0))
        if kind == "sym":
            lb[i], ub[i] = -v, v
        elif kind == "asym":
            lb[i], ub[i] = -v * rng.uniform(0.0, 2.0), v * rng.uniform(0.0, 2.0)
        elif kind == "excl0":
            a = v * rng.uniform(0.01, 1.0)
            lo, hi = (a, a + v) if rng.random() < 0.5 else (-a - v, -a)
            lb[i], ub[i] = lo, hi
            tags.append("excludes-0")
        elif kind == "lower-inf":
            lb[i], ub[i] = -math.inf, v * rng.uniform(-1.0, 1.0)
            tags.append("one-sided-inf")
        elif kind == "upper-inf":
            lb[i], ub[i] = v * rng.uniform(-1.0, 1.0), math.inf
            tags.append("one-sided-inf")
        elif kind == "free":
            lb[i], ub[i] = -math.inf, math.inf
            tags.append("free-joint")
        elif kind == "fixed":
            lb[i] = ub[i] = v * rng.uniform(-1.0, 1.0)
            tags.append("lb=ub")
        elif kind == "fixed0":
            lb[i] = ub[i] = 0.0
            tags.append("lb=ub")
        else:
            t = float(_log_uniform(rng, -12.0, -6.0))
            lb[i], ub[i] = -t, t
            tags.append("tiny-box")
    return lb, ub


def _bounds(rng: np.random.Generator, n: int, tags: list[str]) -> Bounds:
    lb, ub = _box(rng, n, tags)
    vel = _log_uniform(rng, -4.0, -1.0, size=n)
    velocity_lb, velocity_ub = -vel, vel
    if rng.random() < 0.1:
        velocity_lb, velocity_ub = lb, ub
    previous = rng.normal(size=n) * vel * rng.uniform(0.0, 1.5)
    acc = _log_uniform(rng, -6.0, -2.0, size=n)
    if rng.random() < 0.5:
        return Bounds(
            lb,
            ub,
            velocity_lb=velocity_lb,
            velocity_ub=velocity_ub,
            acceleration_lb=previous - acc,
            acceleration_ub=previous + acc,
            previous=previous,
        )
    return Bounds(lb, ub, velocity_lb=velocity_lb, velocity_ub=velocity_ub)


def _inside(rng: np.random.Generator, lb: FloatArray, ub: FloatArray) -> FloatArray:
    """A random point of the box (finite)."""
    lo = np.where(np.isfinite(lb), lb, np.minimum(ub, 0.0) - 0.05)
    hi = np.where(np.isfinite(ub), ub, np.maximum(lb, 0.0) + 0.05)
    return lo + (hi - lo) * rng.random(lb.shape[0])


def _rows(rng: np.random.Generator, Z: FloatArray, bounds: Bounds, tags: list[str]) -> tuple[LinearInequality, ...]:
    n = Z.shape[1]
    out: list[LinearInequality] = []
    for _ in range(int(rng.integers(1, 4))):
        kind = rng.choice(["fov", "random", "degenerate"], p=[0.45, 0.45, 0.1])
        soft = bool(rng.random() < 0.6)
        weight = float(_log_uniform(rng, -2.0, 8.0))
        if kind == "fov" and Z.shape[0] % 2 == 0:
            npts = Z.shape[0] // 2
            s = np.column_stack(
                (rng.uniform(-100.0, IMAGE[0] + 100.0, npts), rng.uniform(-100.0, IMAGE[1] + 100.0, npts))
            ).ravel()
            margin = rng.uniform(0.0, 50.0)
            hi = np.tile([IMAGE[0] - 0.5 - margin, IMAGE[1] - 0.5 - margin], npts)
            lo = np.full(2 * npts, -0.5 + margin)
            Zb = Z * (1.0 + rng.uniform(0.0, 20.0)) if rng.random() < 0.5 else Z
            G = np.concatenate((Zb, -Zb))
            h = np.concatenate((hi - s, s - lo))
            tags.append("fov-rows")
        elif kind == "degenerate":
            k = int(rng.integers(1, 4))
            G = np.zeros((k, n))
            h = np.abs(rng.normal(size=k)) * (rng.random(k) < 0.5)
            if rng.random() < 0.5 and n > 1:
                g = rng.normal(size=n)
                G = np.vstack((G, g, g * (1.0 + 1e-14), -g))
                h = np.concatenate((h, [1e-3, 1e-3, 1e-3]))
            tags.append("degenerate-rows")
        else:
            k = int(rng.integers(1, 7))
            G = rng.normal(size=(k, n)) * _log_uniform(rng, -2.0, 4.0)
            x0 = _inside(rng, bounds.lb, bounds.ub)
            u = rng.random()
            if u < 0.15:
                h = G @ x0  # every row tight at x0
            elif u < 0.25 and not soft:
                h = G @ x0 - np.abs(G).sum(axis=1) * 1e3  # most likely infeasible with the box
                tags.append("maybe-infeasible")
            else:
                h = G @ x0 + np.abs(rng.normal(size=k)) * np.abs(G).sum(axis=1) * _log_uniform(rng, -6.0, -1.0)
            tags.append("random-rows")
        tags.append("soft" if soft else "hard")
        out.append(LinearInequality(np.asarray(G, dtype=float), np.asarray(h, dtype=float), soft, weight, kind))
    return tuple(out)


def _terms(rng: np.random.Generator, Z: FloatArray, tags: list[str]) -> tuple[QuadraticTerm, ...]:
    n = Z.shape[1]
    scale = max(float((Z * Z).sum()) / n, 1.0)
    out = []
    for _ in range(int(rng.integers(1, 3))):
        kind = rng.choice(["diagonal", "dense", "posture"])
        w = scale * float(_log_uniform(rng, -8.0, 2.0))
        if kind == "diagonal":
            P = w * rng.random(n) * (rng.random(n) < 0.8)
            r = rng.normal(size=n) * w * float(_log_uniform(rng, -4.0, 0.0))
        elif kind == "dense":
            F = rng.normal(size=(int(rng.integers(1, n + 1)), n))
            P = w * (F.T @ F) / max(F.shape[0], 1)
            P = 0.5 * (P + P.T)
            r = rng.normal(size=n) * w * float(_log_uniform(rng, -4.0, 0.0))
        else:
            e = rng.normal(size=n) * 0.01
            P = np.full(n, w)
            r = -w * e
        tags.append(f"term-{kind}")
        out.append(QuadraticTerm(np.asarray(P, dtype=float), np.asarray(r, dtype=float)))
    return tuple(out)


def random_problem(
    rng: np.random.Generator,
    *,
    realistic: FloatArray | None = None,
    rows: float = 0.35,
    terms: float = 0.25,
) -> Problem:
    """Draw one hard step problem.

    Parameters
    ----------
    rng
        The random generator (the campaign is reproducible from its seed).
    realistic
        ``(8, 7)`` a PA10 image Jacobian of 4 points (its first ``2N`` rows are used half the time
        for 7 joints), or None.
    rows, terms
        Probabilities of inequality rows and of objective terms.

    Returns
    -------
    Problem
    """
    tags: list[str] = []
    n = 7 if rng.random() < 0.7 else int(rng.integers(1, 10))
    npts = int(rng.integers(1, 5))
    m = 2 * npts
    real = realistic[:m] if realistic is not None and n == realistic.shape[1] else None
    Z = _jacobian(rng, m, n, tags, real)
    u = rng.random()
    magnitude = float(_log_uniform(rng, -3.0, 6.0))
    if u < 0.03:
        dU = np.zeros(m)
        tags.append("zero-dU")
    elif u < 0.23:
        dU = Z @ (rng.normal(size=n) * 1e-2)
        tags.append("reachable-dU")
    else:
        dU = rng.normal(size=m) * magnitude
    if magnitude > 1e5:
        tags.append("huge-dU")
    bounds = _bounds(rng, n, tags)
    constraints = _rows(rng, Z, bounds, tags) if rng.random() < rows else ()
    objective_terms = _terms(rng, Z, tags) if rng.random() < terms else ()
    return Problem(Z, dU, bounds, constraints, objective_terms, tuple(dict.fromkeys(tags)))


def perturb(rng: np.random.Generator, p: Problem, *, jump: float = 0.03) -> Problem:
    """The next period of a correlated sequence: ``Z``, ``dU`` and the box moved a little.

    With probability ``jump`` the rows appear or vanish (the QP's shape changes); the box drifts so
    joints meet and leave their bounds.
    """
    eps = float(_log_uniform(rng, -4.0, -1.5))
    Z = p.Z + eps * rng.normal(size=p.Z.shape) * (np.abs(p.Z) + 1e-9)
    dU = p.dU * (1.0 + eps * rng.normal()) + eps * rng.normal(size=p.dU.shape) * (np.abs(p.dU).mean() + 1e-9)
    b = p.bounds
    drift = 1.0 + 0.1 * rng.normal(size=p.n)
    shift = 0.02 * rng.normal(size=p.n) * np.where(np.isfinite(b.ub - b.lb), b.ub - b.lb, 0.0)
    lb = np.where(np.isfinite(b.lb), b.lb * drift + shift, b.lb)
    ub = np.where(np.isfinite(b.ub), b.ub * drift + shift, b.ub)
    fixed = b.lb == b.ub
    ub = np.where(fixed, lb, np.maximum(ub, lb))
    bounds = Bounds(
        lb,
        ub,
        velocity_lb=b.velocity_lb,
        velocity_ub=b.velocity_ub,
        acceleration_lb=b.acceleration_lb,
        acceleration_ub=b.acceleration_ub,
        previous=b.previous,
    )
    constraints = p.constraints
    if rng.random() < jump:
        tags: list[str] = []
        constraints = () if constraints else _rows(rng, Z, bounds, tags)
    else:
        constraints = tuple(
            LinearInequality(
                c.G * (1.0 + eps * rng.normal()),
                c.h + eps * rng.normal(size=c.h.shape) * (np.abs(c.h) + 1e-6),
                c.soft,
                c.weight,
                c.name,
            )
            for c in constraints
        )
    return Problem(Z, dU, bounds, constraints, p.terms, p.tags)


# -- the references --------------------------------------------------------------------------------


def _bvls(p: Problem, rho: float) -> Reference:
    n = p.n
    lb, ub = p.bounds.lb, p.bounds.ub
    fixed = lb == ub
    x = np.where(fixed, lb, 0.0)
    free = np.flatnonzero(~fixed)
    if free.size:
        b = p.dU - p.Z[:, fixed] @ lb[fixed]
        A = np.vstack((p.Z[:, free], math.sqrt(rho) * np.eye(free.size)))
        rhs = np.concatenate((b, np.zeros(free.size)))
        try:
            res = lsq_linear(A, rhs, bounds=(lb[free], ub[free]), method="bvls", tol=1e-15, max_iter=5000)
        except (ValueError, np.linalg.LinAlgError) as exc:
            return Reference(None, math.nan, "bvls", None, f"bvls raised {type(exc).__name__}: {exc}")
        if res.status <= 0 and not np.isfinite(res.x).all():
            return Reference(None, math.nan, "bvls", None, f"bvls failed: {res.message}")
        x[free] = np.minimum(np.maximum(res.x, lb[free]), ub[free])
    assert x.shape == (n,)
    return Reference(x, stated_objective(p, rho, x), "bvls", True)


def _term_factor(P: FloatArray) -> FloatArray:
    e, V = np.linalg.eigh(0.5 * (P + P.T))
    keep = e > 1e-15 * max(1.0, float(e.max(initial=0.0)))
    return np.sqrt(e[keep])[:, None] * V[:, keep].T


def _quadprog(p: Problem, rho: float) -> Reference:
    n = p.n
    soft = [c for c in p.constraints if c.soft]
    ns = len(soft)
    nx = n + ns
    diag = np.full(n, rho)
    lin = np.zeros(nx)
    blocks = [np.hstack((p.Z, np.zeros((p.Z.shape[0], ns))))]
    rhs = [p.dU]
    for t in p.terms:
        P = np.asarray(t.P, dtype=float)
        if P.ndim == 1:
            diag = diag + P
        else:
            F = _term_factor(P)
            blocks.append(np.hstack((F, np.zeros((F.shape[0], ns)))))
            rhs.append(np.zeros(F.shape[0]))
        lin[:n] += np.asarray(t.r, dtype=float)
    D = np.zeros((nx, nx))
    D[np.arange(n), np.arange(n)] = np.sqrt(diag)
    for k, c in enumerate(soft):
        D[n + k, n + k] = math.sqrt(c.weight)
    blocks.append(D)
    rhs.append(np.zeros(nx))
    A = np.vstack(blocks)
    b = np.concatenate(rhs)
    f = lin - A.T @ b
    R = qr(A, mode="r")[0][:nx, :nx]
    Rinv = solve_triangular(R, np.eye(nx))
    cols_eq, rhs_eq, cols, rhs_in = [], [], [], []
    lb, ub = p.bounds.lb, p.bounds.ub
    for i in range(n):
        e = np.zeros(nx)
        e[i] = 1.0
        if lb[i] == ub[i]:
            cols_eq.append(e)
            rhs_eq.append(lb[i])
            continue
        if np.isfinite(lb[i]):
            cols.append(e)
            rhs_in.append(lb[i])
        if np.isfinite(ub[i]):
            cols.append(-e)
            rhs_in.append(-ub[i])
    k = 0
    for c in p.constraints:
        G, h = np.asarray(c.G, dtype=float), np.asarray(c.h, dtype=float)
        for g, hv in zip(G, h, strict=True):
            row = np.zeros(nx)
            row[:n] = -g
            if c.soft:
                row[n + k] = 1.0
            cols.append(row)
            rhs_in.append(-hv)
        if c.soft:
            e = np.zeros(nx)
            e[n + k] = 1.0
            cols.append(e)
            rhs_in.append(0.0)
            k += 1
    if not (cols_eq or cols):
        x = -(Rinv @ (Rinv.T @ f))  # no constraint at all: the unconstrained minimiser
    else:
        C = np.array(cols_eq + cols).T
        bb = np.array(rhs_eq + rhs_in, dtype=float)
        try:
            x = quadprog.solve_qp(Rinv, -f, C, bb, len(cols_eq), factorized=True)[0]
        except ValueError as exc:
            if "inconsistent" in str(exc):
                return Reference(None, math.nan, "quadprog", False, "quadprog: the constraints are inconsistent")
            return Reference(None, math.nan, "quadprog", None, f"quadprog raised ValueError: {exc}")
        except Exception as exc:  # the reference must not stop the campaign
            return Reference(None, math.nan, "quadprog", None, f"quadprog raised {type(exc).__name__}: {exc}")
    dq = np.minimum(np.maximum(np.asarray(x[:n], dtype=float), lb), ub)
    return Reference(dq, stated_objective(p, rho, dq), "quadprog", True)


def reference(p: Problem, rho: float) -> Reference:
    """The independent optimum of the stated problem (BVLS for a box alone, quadprog otherwise).

    Parameters
    ----------
    p
        The problem.
    rho
        The stated ridge ρ (`regularization_rho`).

    Returns
    -------
    Reference
    """
    if not p.constraints and not p.terms:
        return _bvls(p, rho)
    return _quadprog(p, rho)
