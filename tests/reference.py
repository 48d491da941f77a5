"""Independent exact solvers of the step QP, for the tests (not qpservo's code).

- `bvls`: ``min ½‖A x − b‖²`` within a box, by scipy's bounded-variable least squares on the stacked
  system (an exact active-set method on a well-conditioned matrix).
- `quadprog_step`: the step QP with rows, hard or soft, by quadprog (Goldfarb-Idnani dual active set);
  soft rows get one slack each as in qpservo (``G dq <= h + σ``, ``σ >= 0``, ``½ w σ²``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import quadprog
from scipy.optimize import lsq_linear


def bvls(A: np.ndarray, b: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> np.ndarray:
    """``argmin ½‖A x − b‖²`` s.t. ``lb <= x <= ub`` (``lb < ub``)."""
    result = lsq_linear(A, b, bounds=(lb, ub), method="bvls", tol=1e-15, max_iter=2000)
    assert result.status > 0, result.message
    return np.asarray(result.x)


def stacked(
    Z: np.ndarray, dU: np.ndarray, rho: float, terms: Sequence[tuple[np.ndarray, np.ndarray]] = ()
) -> tuple[np.ndarray, np.ndarray]:
    """``A, b`` with ``½‖A x − b‖² = ½‖Z x − dU‖² + ½ρ‖x‖² + Σ (½ xᵀ P x + rᵀ x)`` + const (P diagonal or dense)."""
    n = Z.shape[1]
    blocks = [Z, np.sqrt(rho) * np.eye(n)]
    rhs = [dU, np.zeros(n)]
    for P, r in terms:
        Pm = np.diag(P) if np.ndim(P) == 1 else np.asarray(P)
        e, V = np.linalg.eigh(Pm)
        keep = e > 1e-12 * max(1.0, e.max())
        F = np.sqrt(e[keep])[:, None] * V[:, keep].T
        # ½ xᵀ P x + rᵀ x = ½‖F x + c‖² + const with Fᵀ c = r (r in the range of P).
        c = np.linalg.lstsq(F.T, r, rcond=None)[0]
        blocks.append(F)
        rhs.append(-c)
    return np.vstack(blocks), np.concatenate(rhs)


def quadprog_step(
    Z: np.ndarray,
    dU: np.ndarray,
    rho: float,
    lb: np.ndarray,
    ub: np.ndarray,
    *,
    G: np.ndarray | None = None,
    h: np.ndarray | None = None,
    soft: Sequence[tuple[np.ndarray, np.ndarray, float]] = (),
    terms: Sequence[tuple[np.ndarray, np.ndarray]] = (),
) -> tuple[np.ndarray, np.ndarray]:
    """The step QP by quadprog: ``(dq, slacks)``.

    Parameters
    ----------
    G, h
        Hard rows ``G dq <= h``.
    soft
        Soft constraints ``(G, h, weight)``: ``G dq <= h + σ``, ``σ >= 0``, cost ``½ weight σ²``.
    terms
        Objective terms ``(P, r)``: ``½ dqᵀ P dq + rᵀ dq`` (P diagonal ``(n,)`` or ``(n, n)``).
    """
    n = Z.shape[1]
    ns = len(soft)
    nx = n + ns
    H = np.zeros((nx, nx))
    H[:n, :n] = Z.T @ Z + rho * np.eye(n)
    f = np.zeros(nx)
    f[:n] = -Z.T @ dU
    for P, r in terms:
        H[:n, :n] += np.diag(P) if np.ndim(P) == 1 else P
        f[:n] += r
    for k, (_, _, w) in enumerate(soft):
        H[n + k, n + k] = w
    # quadprog: min ½ xᵀ H x − aᵀ x  s.t.  Cᵀ x >= b.
    rows, rhs = [], []
    finite_lb = np.isfinite(lb)
    finite_ub = np.isfinite(ub)
    for i in range(n):
        if finite_lb[i]:
            e = np.zeros(nx)
            e[i] = 1.0
            rows.append(e)
            rhs.append(lb[i])
        if finite_ub[i]:
            e = np.zeros(nx)
            e[i] = -1.0
            rows.append(e)
            rhs.append(-ub[i])
    if G is not None:
        assert h is not None
        for g, hv in zip(G, h, strict=True):
            rows.append(-np.concatenate((g, np.zeros(ns))))
            rhs.append(-hv)
    for k, (Gs, hs, _) in enumerate(soft):
        for g, hv in zip(Gs, hs, strict=True):
            row = np.concatenate((-g, np.zeros(ns)))
            row[n + k] = 1.0
            rows.append(row)
            rhs.append(-hv)
        e = np.zeros(nx)
        e[n + k] = 1.0
        rows.append(e)
        rhs.append(0.0)
    C = np.array(rows).T if rows else np.zeros((nx, 0))
    x = quadprog.solve_qp(H, -f, C, np.array(rhs), 0)[0]
    return x[:n], x[n:]


def objective(
    Z: np.ndarray, dU: np.ndarray, rho: float, dq: np.ndarray, terms: Sequence[tuple[np.ndarray, np.ndarray]] = ()
) -> float:
    """``½‖Z dq − dU‖² + ½ρ‖dq‖² + Σ (½ dqᵀ P dq + rᵀ dq)``."""
    r = Z @ dq - dU
    value = 0.5 * float(r @ r) + 0.5 * rho * float(dq @ dq)
    for P, rr in terms:
        Pm = np.diag(P) if np.ndim(P) == 1 else P
        value += 0.5 * float(dq @ Pm @ dq) + float(rr @ dq)
    return value
