"""Tests of qpservo.solvers.pinv: the 2016 baseline (least-norm step, saturated) and damped least squares."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from qpservo.bounds import Bounds
from qpservo.errors import RangeError, ShapeError
from qpservo.solvers import (
    DampedLeastSquares,
    PseudoInverse,
    Step,
    StepSolver,
    StepStatus,
    least_norm_step,
    saturate,
    task_objective,
)

N_JOINTS = 7


def loose_bounds(n: int = N_JOINTS, width: float = 100.0) -> Bounds:
    return Bounds(lb=np.full(n, -width), ub=np.full(n, width))


def velocity_box(limit: np.ndarray, position_lb: np.ndarray | None = None) -> Bounds:
    """A box whose velocity part is ±limit (and whose position part may be tighter)."""
    lb = -limit if position_lb is None else position_lb
    return Bounds(lb=lb, ub=limit, velocity_lb=-limit, velocity_ub=limit)


def random_problem(rng: np.random.Generator, rows: int, rank: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """A Gaussian image Jacobian [px/rad] (of the given rank) and a pixel error [px]."""
    rank = rows if rank is None else rank
    Z = rng.normal(size=(rows, rank)) @ rng.normal(size=(rank, N_JOINTS)) * 1e3 / np.sqrt(rank)
    dU = rng.uniform(1.0, 100.0, size=rows) * rng.choice([-1.0, 1.0], size=rows)
    return Z, dU


def ratio_to_box(dq: np.ndarray, limit: np.ndarray) -> float:
    return float(np.max(np.abs(dq) / limit))


# ----------------------------------------------------------------------------- least-norm step


@pytest.mark.parametrize(("rows", "rank"), [(2, 2), (6, 6), (6, 3), (6, 1), (8, 5)])
def test_least_norm_step_equals_numpy_pinv(rows: int, rank: int) -> None:
    rng = np.random.default_rng(rows * 10 + rank)
    for _ in range(10):
        Z, dU = random_problem(rng, rows, rank)
        expected = np.linalg.pinv(Z) @ dU
        np.testing.assert_allclose(least_norm_step(Z, dU), expected, rtol=1e-8, atol=1e-12)
        step = PseudoInverse("none").solve(Z, dU, loose_bounds())
        np.testing.assert_allclose(step.dq, expected, rtol=1e-8, atol=1e-12)


def test_least_norm_step_of_a_reachable_error_on_a_rank_deficient_jacobian() -> None:
    rng = np.random.default_rng(3)
    Z, _ = random_problem(rng, 6, 3)
    dU = Z @ rng.normal(size=N_JOINTS) * 0.01  # in the range of Z: solved exactly
    dq = least_norm_step(Z, dU)
    np.testing.assert_allclose(Z @ dq, dU, rtol=1e-8, atol=1e-8)
    np.testing.assert_allclose(dq, np.linalg.pinv(Z) @ dU, rtol=1e-8, atol=1e-12)


def test_least_norm_step_of_a_zero_jacobian_is_zero() -> None:
    dq = least_norm_step(np.zeros((6, N_JOINTS)), np.full(6, 50.0))
    np.testing.assert_array_equal(dq, np.zeros(N_JOINTS))
    step = PseudoInverse().solve(np.zeros((6, N_JOINTS)), np.full(6, 50.0), loose_bounds())
    np.testing.assert_array_equal(step.dq, np.zeros(N_JOINTS))
    assert step.objective == pytest.approx(0.5 * 6 * 2500.0)


def test_least_norm_step_is_the_smallest_exact_step() -> None:
    rng = np.random.default_rng(4)
    Z, dU = random_problem(rng, 2)
    dq = least_norm_step(Z, dU)
    null = np.linalg.svd(Z)[2][2:].T  # a basis of Z's null space
    for _ in range(5):
        other = dq + null @ rng.normal(size=N_JOINTS - 2) * 1e-3
        np.testing.assert_allclose(Z @ other, dU, rtol=1e-8)
        assert np.linalg.norm(other) > np.linalg.norm(dq)


# ----------------------------------------------------------------------------- saturation


def test_scale_divides_by_the_largest_ratio() -> None:
    rng = np.random.default_rng(5)
    limit = np.deg2rad([90.0, 94.0, 180.0, 143.0, 270.0, 120.0, 360.0]) * 0.005
    for _ in range(20):
        Z, dU = random_problem(rng, 6)
        raw = least_norm_step(Z, dU)
        assert ratio_to_box(raw, limit) > 1.0  # the box binds
        step = PseudoInverse("scale").solve(Z, dU, velocity_box(limit))
        expected = raw / ratio_to_box(raw, limit)
        np.testing.assert_allclose(step.dq, expected, rtol=1e-12, atol=1e-15)
        assert ratio_to_box(step.dq, limit) == pytest.approx(1.0, abs=1e-12)
        cosine = step.dq @ raw / (np.linalg.norm(step.dq) * np.linalg.norm(raw))
        assert cosine == pytest.approx(1.0, abs=1e-12)  # same direction
        assert (np.abs(step.dq) <= limit).all()
        assert step.status is StepStatus.SATURATED
        assert step.saturated
        assert not step.fallback
        assert step.active_bounds >= 1


def test_scale_leaves_a_step_inside_the_box_alone() -> None:
    rng = np.random.default_rng(6)
    Z, dU = random_problem(rng, 6)
    raw = least_norm_step(Z, dU)
    limit = np.abs(raw) * 1.5 + 1e-3
    step = PseudoInverse("scale").solve(Z, dU, velocity_box(limit))
    np.testing.assert_array_equal(step.dq, raw)
    assert step.status is StepStatus.OPTIMAL
    assert not step.saturated
    assert step.active_bounds == 0
    assert step.message == ""
    assert step.iterations == 0


def test_clip_clips_each_joint() -> None:
    rng = np.random.default_rng(7)
    limit = np.full(N_JOINTS, 0.01)
    for _ in range(10):
        Z, dU = random_problem(rng, 6)
        raw = least_norm_step(Z, dU)
        step = PseudoInverse("clip").solve(Z, dU, velocity_box(limit))
        np.testing.assert_array_equal(step.dq, np.clip(raw, -limit, limit))
        assert step.status is StepStatus.SATURATED
        assert step.saturated
        assert step.active_bounds == int(np.count_nonzero(np.abs(raw) >= limit))


def test_none_ignores_the_bounds() -> None:
    rng = np.random.default_rng(8)
    Z, dU = random_problem(rng, 6)
    limit = np.full(N_JOINTS, 1e-4)
    step = PseudoInverse("none").solve(Z, dU, velocity_box(limit))
    np.testing.assert_allclose(step.dq, np.linalg.pinv(Z) @ dU, rtol=1e-8)
    assert step.status is StepStatus.UNBOUNDED
    assert not step.saturated
    assert (np.abs(step.dq) > limit).any()


def test_baseline_saturates_against_the_velocity_box_only() -> None:
    # As in 2016, position limits (a tighter lb, ub) are unknown to the baseline.
    rng = np.random.default_rng(9)
    Z, dU = random_problem(rng, 6)
    raw = least_norm_step(Z, dU)
    limit = np.abs(raw) * 2.0
    position_lb = np.where(raw < 0, raw / 2.0, -limit)  # the step leaves [lb, ub]
    bounds = velocity_box(limit, position_lb)
    step = PseudoInverse("scale").solve(Z, dU, bounds)
    np.testing.assert_array_equal(step.dq, raw)
    assert not bounds.contains(step.dq)


def test_saturate_scale_to_a_box_with_no_room_gives_zero() -> None:
    dq = np.array([0.5, -0.2])
    out, changed = saturate(dq, np.array([-1.0, -1.0]), np.array([-0.0, 1.0]), "scale")
    np.testing.assert_array_equal(out, [0.0, 0.0])
    assert changed


def test_saturate_scale_respects_a_zero_lower_bound() -> None:
    # lb = +0.0 for a joint that may only move up: a downward step must be scaled to 0
    # (dq / lb is -inf there, which a max over the ratios would miss).
    dq = np.array([-0.5, 0.2])
    out, changed = saturate(dq, np.array([0.0, -1.0]), np.array([1.0, 1.0]), "scale")
    assert changed
    np.testing.assert_array_equal(out, [0.0, 0.0])


def test_pinv_scale_stays_in_a_box_with_a_zero_side() -> None:
    rng = np.random.default_rng(10)
    Z, dU = random_problem(rng, 6)
    raw = least_norm_step(Z, dU)
    joint = int(np.flatnonzero(raw < 0)[0])
    lb = np.full(N_JOINTS, -10.0)
    lb[joint] = 0.0  # this joint may not move down
    bounds = Bounds(lb=lb, ub=np.full(N_JOINTS, 10.0))
    step = PseudoInverse("scale").solve(Z, dU, bounds)
    assert bounds.contains(step.dq, tol=0.0)


# ----------------------------------------------------------------------------- robustness


@pytest.mark.parametrize("saturation", ["scale", "clip", "none"])
@pytest.mark.parametrize(
    "case",
    ["zero", "zero-error", "huge-error", "rank-1", "tiny", "duplicate-rows"],
)
def test_baseline_never_returns_nan(saturation: str, case: str) -> None:
    rng = np.random.default_rng(11)
    Z, dU = random_problem(rng, 6)
    if case == "zero":
        Z = np.zeros_like(Z)
    elif case == "zero-error":
        dU = np.zeros_like(dU)
    elif case == "huge-error":
        dU = dU * 1e6
    elif case == "rank-1":
        Z = np.outer(rng.normal(size=6), rng.normal(size=N_JOINTS)) * 1e3
        dU = dU * 1e4
    elif case == "tiny":
        Z = Z * 1e-12
    elif case == "duplicate-rows":
        Z[1] = Z[0]
        dU[1] = dU[0] + 5.0  # inconsistent: no exact answer
    limit = np.full(N_JOINTS, 0.02)
    for solver in (PseudoInverse(saturation), DampedLeastSquares(10.0, saturation=saturation)):
        step = solver.solve(Z, dU, velocity_box(limit))
        assert np.isfinite(step.dq).all()
        assert np.isfinite(step.objective)
        if saturation != "none":
            assert (np.abs(step.dq) <= limit).all()


def test_step_reports_the_task_objective() -> None:
    rng = np.random.default_rng(12)
    Z, dU = random_problem(rng, 6)
    step = PseudoInverse("clip").solve(Z, dU, velocity_box(np.full(N_JOINTS, 0.01)))
    assert isinstance(step, Step)
    assert step.objective == pytest.approx(task_objective(Z, dU, step.dq), rel=1e-14)
    residual = Z @ step.dq - dU
    assert step.objective == pytest.approx(0.5 * residual @ residual, rel=1e-12)
    assert step.solve_time >= 0.0


def test_solvers_are_step_solvers() -> None:
    for solver in (PseudoInverse(), DampedLeastSquares(1.0)):
        assert isinstance(solver, StepSolver)
        solver.reset()
    assert PseudoInverse("clip").name == "pinv-clip"
    assert repr(PseudoInverse("clip")) == "PseudoInverse(saturation='clip')"


def test_unknown_saturation_is_rejected() -> None:
    with pytest.raises(RangeError, match="saturation"):
        PseudoInverse("squash")  # type: ignore[arg-type]
    with pytest.raises(RangeError, match="saturation"):
        DampedLeastSquares(1.0, saturation="squash")  # type: ignore[arg-type]


# ----------------------------------------------------------------------------- damped least squares


@pytest.mark.parametrize("damping", [0.1, 10.0, 1e3, 1e5])
@pytest.mark.parametrize(("rows", "rank"), [(2, 2), (6, 6), (6, 2)])
def test_damped_least_squares_equals_the_closed_form(damping: float, rows: int, rank: int) -> None:
    rng = np.random.default_rng(13)
    for _ in range(5):
        Z, dU = random_problem(rng, rows, rank)
        G = Z @ Z.T + damping**2 * np.eye(rows)
        closed_form = Z.T @ np.linalg.solve(G, dU)
        # The accurate answer: least squares of [Z; λI] dq = [dU; 0], which is well conditioned.
        stacked = np.vstack((Z, damping * np.eye(N_JOINTS)))
        accurate = np.linalg.lstsq(stacked, np.concatenate((dU, np.zeros(N_JOINTS))), rcond=None)[0]
        # Any solve of the 2N × 2N system is good to about eps · cond(G) (1e8 for rank 2 and λ = 0.1).
        atol = max(100.0 * np.finfo(float).eps * np.linalg.cond(G), 1e-12) * np.abs(accurate).max()
        np.testing.assert_allclose(closed_form, accurate, rtol=0, atol=atol)
        np.testing.assert_allclose(least_norm_step(Z, dU, damping=damping), accurate, rtol=0, atol=atol)
        step = DampedLeastSquares(damping, saturation="none").solve(Z, dU, loose_bounds())
        np.testing.assert_allclose(step.dq, accurate, rtol=0, atol=atol)
        assert step.status is StepStatus.UNBOUNDED


def test_damped_least_squares_tends_to_the_least_norm_step() -> None:
    rng = np.random.default_rng(14)
    Z, dU = random_problem(rng, 6)
    np.testing.assert_allclose(
        DampedLeastSquares(1e-6).solve(Z, dU, loose_bounds()).dq, np.linalg.pinv(Z) @ dU, rtol=1e-6
    )
    big = DampedLeastSquares(1e8).solve(Z, dU, loose_bounds()).dq
    assert np.linalg.norm(big) < 1e-6 * np.linalg.norm(np.linalg.pinv(Z) @ dU)


def test_damped_least_squares_saturates_like_the_baseline() -> None:
    rng = np.random.default_rng(15)
    Z, dU = random_problem(rng, 6)
    limit = np.full(N_JOINTS, 0.005)
    raw = least_norm_step(Z, dU, damping=50.0)
    step = DampedLeastSquares(50.0).solve(Z, dU, velocity_box(limit))
    np.testing.assert_allclose(step.dq, raw / ratio_to_box(raw, limit), rtol=1e-12)
    assert step.status is StepStatus.SATURATED


@pytest.mark.parametrize("damping", [0.0, -1.0])
def test_damped_least_squares_rejects_non_positive_damping(damping: float) -> None:
    with pytest.raises(ValueError, match="damping"):
        DampedLeastSquares(damping)


def test_the_truncated_step_is_numpys_pseudo_inverse_of_z_zt_with_robworks_cut() -> None:
    from qpservo.solvers.pinv import truncated_step

    rng = np.random.default_rng(4)
    for rank in (6, 5, 3):
        Z = rng.normal(size=(6, rank)) @ rng.normal(size=(rank, 7)) * 400.0
        Z += rng.normal(size=Z.shape) * 1e-6  # a nearly singular task: tiny singular values to cut
        dU = rng.normal(size=6) * 20.0
        G = Z @ Z.T
        reference = Z.T @ np.linalg.pinv(G, rcond=1e-6 * 6) @ dU  # numpy cuts s <= rcond σ_max
        np.testing.assert_allclose(truncated_step(Z, dU, 1e-6), reference, rtol=1e-8, atol=1e-12)
    well = rng.normal(size=(4, 7)) * 300.0
    dU = rng.normal(size=4)
    np.testing.assert_allclose(truncated_step(well, dU, 1e-6), np.linalg.pinv(well) @ dU, rtol=1e-8)
    np.testing.assert_array_equal(truncated_step(np.zeros((2, 7)), np.ones(2), 1e-6), np.zeros(7))


def test_the_2016_step_clips_each_joint_and_refuses_a_bad_precision() -> None:
    from qpservo.bounds import Bounds
    from qpservo.errors import NonFiniteError

    rng = np.random.default_rng(1)
    Z = rng.normal(size=(2, 7)) * 500.0
    dU = np.array([300.0, -200.0])
    box = Bounds(np.full(7, -1e-3), np.full(7, 1e-3))
    step = PseudoInverse("clip", truncation=1e-6).solve(Z, dU, box)
    raw = np.linalg.pinv(Z) @ dU
    np.testing.assert_allclose(step.dq, np.clip(raw, -1e-3, 1e-3), rtol=1e-9)
    assert "truncation=1e-06" in repr(PseudoInverse("clip", truncation=1e-6))
    for bad, error in ((0.0, RangeError), (-1.0, RangeError), (float("nan"), NonFiniteError)):
        with pytest.raises(error, match="truncation"):
            PseudoInverse("clip", truncation=bad)


@given(
    rows=st.integers(1, 8),
    rank=st.integers(0, 8),
    scale=st.floats(1e-3, 1e4),
    saturation=st.sampled_from(["clip", "scale"]),
    seed=st.integers(0, 2**32 - 1),
)
@settings(max_examples=80, deadline=None)
def test_the_2016_step_is_finite_and_inside_the_velocity_box(
    rows: int, rank: int, scale: float, saturation: str, seed: int
) -> None:
    from qpservo.bounds import Bounds

    rng = np.random.default_rng(seed)
    r = min(rank, rows, 7)
    Z = rng.normal(size=(rows, r)) @ rng.normal(size=(r, 7)) * scale
    dU = rng.normal(size=rows) * 100.0
    half = rng.uniform(1e-4, 1e-1, 7)
    box = Bounds(-half, half)
    step = PseudoInverse(saturation, truncation=1e-6).solve(Z, dU, box)  # type: ignore[arg-type]
    assert np.isfinite(step.dq).all()
    assert np.all(np.abs(step.dq) <= half + 1e-15)


# numpy reports the overflow it meets on the way (as a RuntimeWarning); the answer is what is tested.
@pytest.mark.filterwarnings(
    "ignore:overflow encountered:RuntimeWarning", "ignore:invalid value encountered:RuntimeWarning"
)
@pytest.mark.parametrize(
    ("solver", "Z", "dU", "why"),
    [
        (PseudoInverse("clip"), np.array([[1e-300, 2e-300]]), np.array([1e300]), "not finite"),
        (PseudoInverse("scale"), np.array([[1e-10]]), np.array([1e300]), "not finite"),
        (PseudoInverse("none"), np.array([[1e-10]]), np.array([1e300]), "not finite"),
        (PseudoInverse("clip", truncation=1e-6), np.eye(3) * 1e300, np.ones(3), "LinAlgError"),
    ],
)
def test_a_least_norm_step_beyond_float_range_falls_back_to_the_box_point_nearest_zero(
    solver: PseudoInverse, Z: np.ndarray, dU: np.ndarray, why: str
) -> None:
    """Finite arguments whose least-norm step overflows (or whose Z Zᵀ does): the step is the box
    point nearest zero, status ``fallback``, never NaN or inf."""
    n = Z.shape[1]
    bounds = Bounds(np.full(n, -1.0), np.full(n, 1.0))
    step = solver.solve(Z, dU, bounds)
    assert step.status is StepStatus.FALLBACK and step.fallback
    assert why in step.message
    np.testing.assert_array_equal(step.dq, np.zeros(n))


@pytest.mark.parametrize(
    ("make", "name"),
    [
        (PseudoInverse, "saturation"),
        (PseudoInverse, "acceleration"),
        (PseudoInverse, "truncation"),
        (lambda: DampedLeastSquares(10.0), "damping"),
        (lambda: DampedLeastSquares(10.0), "truncation"),
        (lambda: DampedLeastSquares(10.0), "saturation"),
    ],
)
def test_a_baselines_settings_are_fixed_once_built(make, name: str) -> None:  # type: ignore[no-untyped-def]
    """Review defect: ``PseudoInverse().saturation = "bogus"`` was taken unchecked (the step then
    scaled, whatever was asked), ``saturation = "clip"`` left the name ``pinv-scale`` in every
    record, and ``DampedLeastSquares(10.0).damping = 0.0`` made it the undamped step; the settings
    are checked when the solver is built."""
    solver = make()
    with pytest.raises(AttributeError, match=f"{name}: fixed when the {type(solver).__name__} is built"):
        setattr(solver, name, getattr(solver, name))


@pytest.mark.parametrize("value", ["yes", 1, None])
def test_the_acceleration_switch_must_be_a_bool(value: object) -> None:
    with pytest.raises(ShapeError, match="acceleration: expected True or False"):
        PseudoInverse(acceleration=value)  # type: ignore[arg-type]
    with pytest.raises(ShapeError, match="acceleration: expected True or False"):
        DampedLeastSquares(10.0, acceleration=value)  # type: ignore[arg-type]
