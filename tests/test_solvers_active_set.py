"""Tests of qpservo.solvers.active_set on its own: exact solves on a working set, their KKT check,
and the polish from perturbed answers, with and without rows, against BVLS and quadprog."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from reference import bvls, quadprog_step

from qpservo.bounds import Bounds
from qpservo.solvers.active_set import WorkingSet, polish, try_working_set, working_set_of
from qpservo.solvers.problem import LinearInequality, assemble

N = 7


def problem(seed: int, rows: int = 6, width: float = 0.01, rho_rel: float = 1e-9):  # type: ignore[no-untyped-def]
    rng = np.random.default_rng(seed)
    Z = rng.normal(size=(rows, N)) * 1e3
    dU = rng.uniform(-80.0, 80.0, size=rows)
    lb = -rng.uniform(0.2, 1.0, size=N) * width
    ub = rng.uniform(0.2, 1.0, size=N) * width
    rho = rho_rel * float(np.sum(Z * Z)) / N
    return Z, dU, lb, ub, rho


def reference(Z: np.ndarray, dU: np.ndarray, lb: np.ndarray, ub: np.ndarray, rho: float) -> np.ndarray:
    return bvls(np.vstack((Z, np.sqrt(rho) * np.eye(N))), np.concatenate((dU, np.zeros(N))), lb, ub)


def cutting_rows(seed: int, k: int):  # type: ignore[no-untyped-def]
    """A two-row task with ``k`` random rows ``G dq <= h`` that every one cut the box optimum off."""
    Z, dU, lb, ub, rho = problem(seed, rows=2, width=0.05, rho_rel=1e-7)
    rng = np.random.default_rng(seed)
    G = rng.normal(size=(k, N))
    h = G @ reference(Z, dU, lb, ub, rho) - rng.uniform(0.001, 0.01, size=k)
    return Z, dU, lb, ub, rho, G, h


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), rows=st.sampled_from([2, 6]))
def test_the_true_active_set_verifies_and_wrong_ones_do_not(seed: int, rows: int) -> None:
    Z, dU, lb, ub, rho = problem(seed, rows)
    x = reference(Z, dU, lb, ub, rho)
    p = assemble(Z, dU, Bounds(lb, ub), (), (), rho)
    ws = working_set_of(p, x, tol=1e-10)
    solution = try_working_set(p, ws)
    assert solution is not None
    np.testing.assert_allclose(solution.x, x, atol=1e-8)
    assert solution.task_error == pytest.approx(0.5 * float(np.sum((Z @ x - dU) ** 2)), rel=1e-8, abs=1e-12)
    # Free every joint that is on a bound: the unconstrained optimum is outside the box, so no.
    if any(ws.state):
        assert try_working_set(p, WorkingSet((0,) * N, ())) is None


@settings(max_examples=200, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    rows=st.sampled_from([2, 6]),
    z_scale=st.sampled_from([1e-8, 1e-3, 1.0, 1e3, 1e8]),
    state=st.lists(st.sampled_from([-1, 0, 1]), min_size=N, max_size=N),
)
def test_a_boxed_solution_is_inside_its_box_exactly(seed: int, rows: int, z_scale: float, state: list[int]) -> None:
    # `Solution.boxed` lets the QP skip its second look at the box: it must hold with no tolerance,
    # for any working set tried (the true one, wrong ones) and any scale of Z.
    Z, dU, lb, ub, rho = problem(seed, rows)
    p = assemble(Z * z_scale, dU, Bounds(lb, ub), (), (), rho * z_scale**2)
    for ws in (WorkingSet(tuple(state), ()), working_set_of(p, reference(Z * z_scale, dU, lb, ub, rho * z_scale**2))):
        solution = try_working_set(p, ws)
        if solution is None or not solution.boxed:
            continue
        x = solution.x
        assert x.shape == (N,) and np.isfinite(x).all()
        assert (lb <= x).all() and (x <= ub).all()
        fixed = np.array(solution.working_set.state)
        np.testing.assert_array_equal(x[fixed > 0], ub[fixed > 0])
        np.testing.assert_array_equal(x[fixed < 0], lb[fixed < 0])


def test_an_answer_with_rows_is_never_boxed() -> None:
    Z, dU, lb, ub, rho, G, h = cutting_rows(3, 2)
    p = assemble(Z, dU, Bounds(lb, ub), (LinearInequality(G, h),), (), rho)
    x, _ = quadprog_step(Z, dU, rho, lb, ub, G=G, h=h)
    solution = polish(p, x)
    assert solution is not None and not solution.boxed
    # The box alone, from its own optimum: boxed.
    box = assemble(Z, dU, Bounds(lb, ub), (), (), rho)
    alone = try_working_set(box, working_set_of(box, reference(Z, dU, lb, ub, rho), tol=1e-10))
    assert alone is not None and alone.boxed


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 10_000), scale=st.sampled_from([1e-4, 1e-3, 1e-2]))
def test_polish_from_a_perturbed_answer_finds_the_optimum(seed: int, scale: float) -> None:
    Z, dU, lb, ub, rho = problem(seed)
    x = reference(Z, dU, lb, ub, rho)
    start = x + np.random.default_rng(seed).normal(scale=scale, size=N)  # possibly outside the box
    p = assemble(Z, dU, Bounds(lb, ub), (), (), rho)
    solution = polish(p, start)
    assert solution is not None
    np.testing.assert_allclose(solution.x, x, atol=1e-7)
    assert ((solution.x >= lb) & (solution.x <= ub)).all()


def test_polish_never_divides_by_zero_on_a_joint_past_its_bound() -> None:
    """Issue 13, defect 1: a freed joint ~1e-17 past its bound whose target equals its value."""
    Z, dU, lb, ub, rho = problem(3)
    x = reference(Z, dU, lb, ub, rho)
    p = assemble(Z, dU, Bounds(lb, ub), (), (), rho)
    for i in range(N):
        start = x.copy()
        start[i] = ub[i] + 1e-17
        solution = polish(p, start)
        assert solution is not None
        np.testing.assert_allclose(solution.x, x, atol=1e-7)


@pytest.mark.parametrize("soft", [False, True], ids=["hard", "soft"])
def test_rows_in_the_working_set_give_the_exact_optimum(soft: bool) -> None:
    """Rows that bind: G dq <= h with h below the unconstrained answer; against quadprog."""
    checked = 0
    for seed in range(30):
        Z, dU, lb, ub, rho, G, h = cutting_rows(seed, 3)
        rng = np.random.default_rng(seed + 1)
        row = LinearInequality(G, h, soft, 50.0)
        p = assemble(Z, dU, Bounds(lb, ub), (row,), (), rho)
        if soft:
            dq_ref, slack = quadprog_step(Z, dU, rho, lb, ub, soft=[(G, h, 50.0)])
            x_ref = np.concatenate((dq_ref, slack))
        else:
            try:
                dq_ref, _ = quadprog_step(Z, dU, rho, lb, ub, G=G, h=h)
            except ValueError:
                continue  # infeasible rows for this seed
            x_ref = dq_ref
        start = x_ref + rng.normal(scale=1e-4, size=x_ref.shape[0])
        solution = polish(p, start)
        assert solution is not None
        np.testing.assert_allclose(solution.x, x_ref, atol=1e-7)
        assert try_working_set(p, solution.working_set) is not None
        checked += 1
    assert checked >= 10


@pytest.mark.parametrize("backend", ["daqp", "proxqp", "osqp"])
@pytest.mark.parametrize("pid", [567, 1139, 2023, 7117, 7960, 20684, 22348, 24328, 34864, 41825])
def test_the_polish_never_certifies_a_worse_point_than_quadprogs(backend: str, pid: int) -> None:
    """Problems of the reliability campaign (seed 0) with hard and soft rows, where the polish once
    returned a point 0.2 % to 27× worse than quadprog's (all of them feasible) as ``optimal``: it
    compared the rows' bare multipliers with a tolerance in gradient units, and widened its tolerance
    by a working set's non-stationary solve; and (22348, soft rows, |Z| 3e7) it kept a slack at 0 whose
    multiplier it compared with a tolerance scaled by ‖A‖ (3e14); (24328 on ProxQP, 41825 on daqp,
    34864) the gradient's rounding scale ‖A‖² max|x| over joints and slacks hid a wrong-signed
    multiplier; and (20684) a working set's inaccurate solve did, until it was refined. Now a step
    that says it is the optimum is within rounding of quadprog's; one that cannot be certified says
    so (a backend's projected answer, or the safe step)."""
    import logging

    from benchmarks.fuzz_problems import reference, stated_objective
    from benchmarks.fuzz_solvers import problem_of
    from qpservo import QP, StepStatus
    from qpservo.solvers import regularization_weight

    logging.getLogger("qpservo").setLevel(logging.ERROR)
    p, _ = problem_of(0, pid)
    solver = QP(backend)
    step = solver.solve(p.Z, p.dU, p.bounds, constraints=p.constraints, terms=p.terms)
    rho = regularization_weight(p.Z, solver.regularization)
    ref = reference(p, rho)
    assert ref.feasible and ref.dq is not None
    half = 0.5 * float(p.dU @ p.dU)
    gap = (stated_objective(p, rho, step.dq) - ref.objective) / max(half, abs(ref.objective))
    assert p.bounds.contains(step.dq, tol=0.0)
    if step.status in (StepStatus.OPTIMAL, StepStatus.POLISHED):
        assert gap < 1e-6, (step.status, step.message)
    elif step.status is StepStatus.PROJECTED:
        assert gap < 1e-4, step.message  # the backend's own accuracy, unverified and said so
    else:
        assert step.fallback and step.message


@pytest.mark.parametrize("copies", ["repeated", "parallel"])
def test_polish_starts_from_independent_rows_when_the_active_rows_are_dependent(copies: str) -> None:
    """Rows that bind at the optimum, each given twice (the same row, or a multiple of it): the
    working set read off the optimum holds dependent rows, whose equality-constrained solve has no
    unique answer. The polish starts from an independent subset (once it gave up: ``None``)."""
    checked = 0
    for seed in range(20):
        Z, dU, lb, ub, rho, G, h = cutting_rows(seed, 2)
        try:
            dq_ref, _ = quadprog_step(Z, dU, rho, lb, ub, G=G, h=h)
        except ValueError:
            continue  # infeasible rows for this seed
        factor = 1.0 if copies == "repeated" else 3.0
        rows = LinearInequality(np.vstack((G, factor * G)), np.concatenate((h, factor * h)), False, 1.0)
        p = assemble(Z, dU, Bounds(lb, ub), (rows,), (), rho)
        solution = polish(p, dq_ref)
        assert solution is not None, seed
        np.testing.assert_allclose(solution.x, dq_ref, atol=1e-7)
        assert ((solution.x >= lb) & (solution.x <= ub)).all()
        checked += 1
    assert checked >= 8


@pytest.mark.parametrize("pid", [11294, 25417, 30496, 36465, 38284])
def test_the_campaigns_dependent_row_problems_are_solved_exactly(pid: int) -> None:
    """Problems of the reliability campaign (seed 0) whose backend answer held dependent rows (and
    a row added while polishing was spanned by the working set's): they ended ``projected``, up to
    8.5e3 times the optimum's objective above it. Now they end in the verified optimum."""
    import logging

    from benchmarks.fuzz_problems import reference, stated_objective
    from benchmarks.fuzz_solvers import problem_of
    from qpservo import QP, StepStatus
    from qpservo.solvers import regularization_weight

    logging.getLogger("qpservo").setLevel(logging.ERROR)
    p, _ = problem_of(0, pid)
    solver = QP("daqp")
    step = solver.solve(p.Z, p.dU, p.bounds, constraints=p.constraints, terms=p.terms)
    rho = regularization_weight(p.Z, solver.regularization)
    ref = reference(p, rho)
    assert ref.feasible and ref.dq is not None
    gap = (stated_objective(p, rho, step.dq) - ref.objective) / max(0.5 * float(p.dU @ p.dU), abs(ref.objective))
    assert step.status in (StepStatus.OPTIMAL, StepStatus.POLISHED), step.message
    assert gap < 1e-9
    assert p.bounds.contains(step.dq, tol=0.0)


def test_of_two_parallel_rows_the_polish_keeps_the_tighter() -> None:
    """A row and a multiple of it with a slightly smaller offset (the tighter one), both within the
    near-active band at the optimum: the working set keeps the tighter, so the answer breaks neither
    (keeping the first would put the answer 1e-9 past the second, and the polish never returns a
    point that breaks a row it left out)."""
    checked = 0
    for seed in range(20):
        Z, dU, lb, ub, rho, G, h = cutting_rows(seed, 1)
        tighter = (3.0 * G, 3.0 * h - 3e-9)
        try:
            dq_ref, _ = quadprog_step(Z, dU, rho, lb, ub, G=tighter[0], h=tighter[1])
        except ValueError:
            continue
        rows = LinearInequality(np.vstack((G, tighter[0])), np.concatenate((h, tighter[1])), False, 1.0)
        p = assemble(Z, dU, Bounds(lb, ub), (rows,), (), rho)
        solution = polish(p, dq_ref)
        assert solution is not None, seed
        assert (rows.G @ solution.x - rows.h).max() <= 1e-12
        np.testing.assert_allclose(solution.x, dq_ref, atol=1e-7)
        checked += 1
    assert checked >= 8


@settings(max_examples=80, deadline=None)
@given(
    seed=st.integers(0, 100_000),
    backend=st.sampled_from(["daqp", "proxqp", "osqp"]),
    copies=st.integers(1, 3),
    scale_exp=st.integers(-2, 6),
)
def test_rows_given_several_times_give_the_verified_optimum(
    seed: int, backend: str, copies: int, scale_exp: int
) -> None:
    """Binding rows, each repeated with random positive multiples and offsets a hair apart, on a
    task scaled by 10^k: on daqp the step is the verified optimum (the dependent rows once left the
    polish without a start, and the backend's answer went out ``projected``); on any backend a step
    that says it is the optimum is within 1e-9 of quadprog's objective and keeps every row, and
    every step keeps its box."""
    import logging

    from qpservo import QP, StepStatus

    logging.getLogger("qpservo").setLevel(logging.ERROR)
    Z, dU, lb, ub, rho, G, h = cutting_rows(seed % 1000, 2)
    Z = Z * 10.0**scale_exp
    rho = rho * 100.0**scale_exp
    rng = np.random.default_rng(seed)
    blocks, offsets = [G], [h]
    for _ in range(copies):
        factor = rng.uniform(0.1, 10.0, size=(2, 1))
        blocks.append(factor * G)
        offsets.append(factor[:, 0] * h + rng.uniform(0.0, 1e-9, size=2))
    Gs, hs = np.vstack(blocks), np.concatenate(offsets)
    try:
        dq_ref, _ = quadprog_step(Z, dU, rho, lb, ub, G=G, h=h)  # the copies are looser: same optimum
    except ValueError:
        return  # infeasible rows
    solver = QP(backend, regularization=rho / (float(np.sum(Z * Z)) / N))
    step = solver.solve(Z, dU, Bounds(lb, ub), constraints=[LinearInequality(Gs, hs, False, 1.0)])
    assert ((step.dq >= lb) & (step.dq <= ub)).all()
    if backend == "daqp":  # exact: its answer must verify (once: projected); the others may fail, said so
        assert step.status in (StepStatus.OPTIMAL, StepStatus.POLISHED), step.message
    if step.status in (StepStatus.OPTIMAL, StepStatus.POLISHED):

        def f(x: np.ndarray) -> float:
            return 0.5 * float(np.sum((Z @ x - dU) ** 2)) + 0.5 * rho * float(x @ x)

        assert f(step.dq) <= f(dq_ref) + 1e-9 * max(abs(f(dq_ref)), 0.5 * float(dU @ dU)), step.message
        assert (Gs @ step.dq - hs).max() <= 1e-7 * (np.abs(Gs) @ np.abs(step.dq) + np.abs(hs)).max()
