"""qpservo.solvers.predictive: the condensed horizon, against a rollout and an independent solver."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
import qpsolvers
from hypothesis import given, settings
from hypothesis import strategies as st

from qpservo import ImageServo, pa10, pa10_camera, simulate
from qpservo.errors import NonFiniteError, QpservoError, RangeError, ShapeError, SolverError
from qpservo.estimation import ConstantVelocityKalman
from qpservo.limits import AccelerationLimit, FieldOfView, PositionLimit, StepContext, VelocityLimit, bounds_from_limits
from qpservo.solvers import QP, BackendResult, Predictive, StepStatus
from qpservo.solvers.predictive import check_horizon

ROBOT, CAMERA = pa10(), pa10_camera()
ACC = (VelocityLimit(), PositionLimit(braking=True), AccelerationLimit())


def period(seed: int, *, dt: float = 0.02, points: int = 3, near_limit: bool = False):  # type: ignore[no-untyped-def]
    """A period's context on the PA10: random configuration, velocity, pixels and predicted motion."""
    rng = np.random.default_rng(seed)
    lo, hi = ROBOT.limits.q_min, ROBOT.limits.q_max
    q = ROBOT.home + rng.normal(0.0, 0.2, ROBOT.n)
    if near_limit:
        q[3] = hi[3] - 0.01
    q = np.clip(q, lo + 1e-3, hi - 1e-3)
    v = rng.uniform(-0.5, 0.5, ROBOT.n) * ROBOT.v_max
    uv = np.column_stack((rng.uniform(200, 800, points), rng.uniform(150, 600, points)))
    target = uv + rng.normal(0.0, 30.0, uv.shape)
    ff = rng.normal(0.0, 5.0, uv.shape)
    z = np.full(points, 0.5)
    J = ROBOT.camera_jacobian(q)
    from qpservo.camera import point_interaction

    Z = point_interaction(CAMERA.fx, CAMERA.fy, CAMERA.cx, CAMERA.cy, uv, z).dot(J)
    ctx = StepContext(q, v, dt, 0.0, uv, z, Z, ROBOT, CAMERA, target, ff)
    bounds, rows, _ = bounds_from_limits(ACC, ctx)
    dU = (target - uv).ravel() - ff.ravel()
    return ctx, bounds, rows, dU


def stage_blocks(horizon: int, moves: int) -> list[int]:
    """Each stage's block, by the documented rule (not the module's matrices): stage 0 alone; stages
    1..N−1 in ``moves − 1`` contiguous blocks, the shorter ones first; −1: no step change (moves 1)."""
    if moves >= horizon:
        return list(range(horizon))
    later = horizon - 1
    if moves == 1:
        return [0] + [-1] * later
    count = moves - 1
    sizes = [later // count + (1 if b >= count - later % count else 0) for b in range(count)]
    out = [0]
    for b, size in enumerate(sizes, start=1):
        out += [b] * size
    return out


def rollout_cost(mpc: Predictive, ctx, x: np.ndarray, gain: float = 1.0) -> float:  # type: ignore[no-untyped-def]
    """Σ_j ‖e_{j+1} − (1−λ)^{j+1} e_0‖² by simulating the linear image model stage by stage."""
    st_ = mpc._structure
    n = ROBOT.n
    span = ctx.dt - ctx.tau
    u = x[: st_.blocks * n].reshape(st_.blocks, n)
    dq = ctx.v_prev * span
    s = ctx.pixels.ravel().copy()
    e0 = (ctx.target - ctx.pixels).ravel()
    decay = mpc.decay
    block = stage_blocks(mpc.horizon, mpc.moves)  # stage → block, from the documented rule
    cost = 0.0
    for j in range(mpc.horizon):
        if block[j] >= 0:
            dq = dq + u[block[j]]
        s = s + ctx.Z.dot(dq) + decay**j * ctx.feedforward.ravel()
        e = ctx.target.ravel() - s
        cost += float(np.sum((e - (1.0 - gain) ** (j + 1) * e0) ** 2))
    return cost


@pytest.mark.parametrize("moves", [None, 5, 3, 2, 1])
@pytest.mark.parametrize("gain", [1.0, 0.6])
def test_the_condensed_cost_is_the_rollout_of_the_image_model(moves, gain: float) -> None:  # type: ignore[no-untyped-def]
    mpc = Predictive(8, moves=moves, decay=0.7)
    ctx, bounds, rows, _ = period(0)
    p = mpc.build_period(ctx, bounds, rows, limits=ACC, gain=gain)
    rng = np.random.default_rng(5)
    xs = [rng.normal(0.0, 1e-3, p.nx) for _ in range(3)]
    # ½xᵀHx + fᵀx (times scale, ridge removed) and ½ rollout differ by the same constant for every x.
    H = p.H * p.scale - np.eye(p.nx) * p.rho * p.scale
    consts = [0.5 * rollout_cost(mpc, ctx, x, gain) - (0.5 * x @ H @ x + p.f @ x * p.scale) for x in xs]
    assert max(consts) - min(consts) <= 1e-7 * abs(consts[0]) + 1e-6


@pytest.mark.parametrize("seed", range(6))
def test_the_plan_is_the_optimum_an_independent_solver_finds(seed: int) -> None:
    mpc = Predictive(10)
    ctx, bounds, rows, _ = period(seed, near_limit=seed % 2 == 1)
    p = mpc.build_period(ctx, bounds, rows, limits=ACC)
    G = p.G if p.m else None
    h = p.h if p.m else None
    ours = mpc.backend.solve(p)
    ub = np.minimum(p.ub, 1e20)
    theirs = qpsolvers.solve_qp(p.H, p.f, G, h, lb=p.lb, ub=ub, solver="quadprog")
    assert ours.ok and theirs is not None
    assert p.objective(ours.x) <= p.objective(theirs) + 1e-9 * (1.0 + abs(p.objective(theirs)))
    np.testing.assert_allclose(ours.x[: ROBOT.n], theirs[: ROBOT.n], atol=1e-5)


def every_stage_velocity_rows(mpc: Predictive, ctx, p, scale: float = 1.0) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[no-untyped-def]
    """``|dq_j| <= scale v_max (dt − tau)`` at every later stage j, written from the documented block
    rule (on the later stages' slack, if the problem has one): the rows the planner keeps only at
    stage 1 and the ends of blocks."""
    n = ROBOT.n
    span = ctx.dt - ctx.tau
    V = scale * ROBOT.v_max * span
    last = ctx.v_prev * span
    block = stage_blocks(mpc.horizon, mpc.moves)
    blocks = max(block) + 1
    coef = np.zeros(blocks)  # stage j's step is last + Σ_b coef[b] u_b
    G, h = [], []
    for j in range(mpc.horizon):
        if block[j] >= 0:
            coef[block[j]] += 1.0
        if j == 0:
            continue
        for k in range(n):
            for sign in (1.0, -1.0):
                g = np.zeros(p.nx)
                g[np.arange(blocks) * n + k] = sign * coef
                if p.nx > p.n:
                    g[p.n] = -1.0
                G.append(g)
                h.append(V[k] - sign * last[k])
    return np.array(G), np.array(h)


@pytest.mark.parametrize("relaxed", [False, True], ids=["velocity box kept", "velocity box relaxed"])
@pytest.mark.parametrize("moves", [None, 5, 3, 2, 1])
@pytest.mark.parametrize("seed", range(4))
def test_velocity_rows_at_the_ends_of_blocks_keep_every_stage(moves, seed: int, relaxed: bool) -> None:  # type: ignore[no-untyped-def]
    # Within a block the step changes by the same move each stage: it lies between its values at
    # the block's first and last stages, so the plan with rows at stage 1 and the ends of blocks is
    # the plan with rows at every stage. Stage 1 matters when the servo's box for stage 0 reaches
    # beyond the velocity box: the velocity limit, the lowest priority, is relaxed first (here half
    # the velocity limits with the arm at 0.9 v_max and the acceleration box around it).
    mpc = Predictive(12, moves=moves)
    ctx, _, rows, _ = period(seed, dt=0.05 if relaxed else 0.01, near_limit=seed % 2 == 1 and not relaxed)
    # The arm near full speed, so that later stages can reach the velocity limits.
    signs = np.where(np.random.default_rng(seed).random(ROBOT.n) < 0.5, -1.0, 1.0)
    ctx = dataclasses.replace(ctx, v_prev=(0.9 if relaxed else 0.95) * ROBOT.v_max * signs)
    scale = 0.5 if relaxed else 1.0
    # By descending priority, as the servo sorts them (the velocity limit last, relaxed first).
    limits = (AccelerationLimit(), PositionLimit(braking=True), VelocityLimit(scale=scale))
    bounds = bounds_from_limits(limits, ctx)[0]
    if relaxed:
        V = scale * ROBOT.v_max * (ctx.dt - ctx.tau)
        assert ((bounds.ub > V * (1 + 1e-9)) | (bounds.lb < -V * (1 + 1e-9))).any()  # stage 0 beyond ±V
    p = mpc.build_period(ctx, bounds, rows, limits=limits)
    if mpc.moves > 1:
        assert (np.abs(p.G).sum(axis=1) > 0).any()  # rows to test
    G_all, h_all = every_stage_velocity_rows(mpc, ctx, p, scale)
    ub = np.minimum(p.ub, 1e20)
    G = np.vstack((p.G, G_all)) if p.m else G_all
    h = np.concatenate((p.h, h_all)) if p.m else h_all
    # The planner's problem and the one with every stage's rows, both by quadprog; where it refuses
    # either (a box collapsed to a point, lb = ub, when the velocity limit is relaxed), both by
    # ProxQP at a tight tolerance.
    ours = qpsolvers.solve_qp(p.H, p.f, p.G if p.m else None, p.h if p.m else None, lb=p.lb, ub=ub, solver="quadprog")
    theirs = qpsolvers.solve_qp(p.H, p.f, G, h, lb=p.lb, ub=ub, solver="quadprog")
    tol = 1e-9
    if ours is None or theirs is None:
        tight = {"solver": "proxqp", "eps_abs": 1e-12, "eps_rel": 0.0, "max_iter": 100_000}
        ours = qpsolvers.solve_qp(p.H, p.f, p.G if p.m else None, p.h if p.m else None, lb=p.lb, ub=ub, **tight)
        theirs = qpsolvers.solve_qp(p.H, p.f, G, h, lb=p.lb, ub=ub, **tight)
        tol = 1e-7
    assert ours is not None and theirs is not None
    assert (G_all @ ours - h_all).max() <= tol * (1.0 + np.abs(h_all).max())  # every stage kept
    assert p.objective(ours) == pytest.approx(p.objective(theirs), rel=tol, abs=1e-12)
    np.testing.assert_allclose(ours[: ROBOT.n], theirs[: ROBOT.n], atol=1e-6 if tol > 1e-9 else 1e-8)


def test_a_joint_without_an_acceleration_limit_leaves_the_others_braking_rows() -> None:
    # Braking rows are per joint: the wrist roll without an acceleration limit has none, and joint
    # 4, driven at its upper limit, keeps the same rows as on the fully limited arm (it had none).
    part = pa10()
    a_max = part.limits.a_max.copy()
    a_max[6] = np.inf
    part.limits = dataclasses.replace(part.limits, a_max=a_max)
    ctx, _, rows, _ = period(1, near_limit=True)
    v = np.zeros(ROBOT.n)
    v[3] = 0.9 * ROBOT.v_max[3]  # toward its upper limit, 0.01 rad away
    counts = []
    for robot in (ROBOT, part):
        c = dataclasses.replace(ctx, robot=robot, v_prev=v)
        bounds = bounds_from_limits(ACC, c)[0]
        p = Predictive(10).build_period(c, bounds, rows, limits=ACC)
        G = p.G[:, : p.n].reshape(p.G.shape[0], -1, ROBOT.n)
        counts.append(int((np.abs(G[:, :, 3]).sum(axis=1) > 0).sum()))  # rows on joint 4
    assert counts[0] > 0
    assert counts[1] == counts[0]


@pytest.mark.parametrize("seed", range(8))
def test_a_horizon_of_one_is_the_one_step_qp(seed: int) -> None:
    # Same task optimum; they differ only in the null space of Z, which the one-step QP's ridge sends
    # toward dq = 0 and the planner's toward dq = v_prev (dt − tau), the smallest velocity change.
    ctx, bounds, rows, dU = period(seed, near_limit=seed % 2 == 0)
    one = QP("daqp").solve(ctx.Z, dU, bounds)
    mpc = Predictive(1).solve_period(ctx, dU, bounds, rows, (), limits=ACC, gain=1.0, deadline=None)
    assert mpc.status is StepStatus.OPTIMAL
    assert mpc.objective == pytest.approx(one.objective, rel=1e-6, abs=1e-6)
    np.testing.assert_allclose(ctx.Z @ mpc.dq, ctx.Z @ one.dq, atol=1e-4)


@pytest.mark.parametrize("horizon", [0, -3, 2.5, True, "10", None, 1001, 10**400])
def test_a_horizon_must_be_a_whole_number_of_periods(horizon) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(RangeError, match="horizon"):
        Predictive(horizon)
    with pytest.raises(RangeError, match="horizon"):
        check_horizon(horizon)


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"decay": 0.0}, "decay"),
        ({"decay": 1.5}, "decay"),
        ({"moves": 11}, "moves"),
        ({"moves": 0}, "moves"),
        ({"regularization": -1.0}, "regularization"),
    ],
)
def test_bad_options_name_the_argument(kwargs, name: str) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(RangeError, match=name):
        Predictive(10, **kwargs)


def test_the_field_of_view_of_later_stages_needs_the_limit() -> None:
    servo = ImageServo(ROBOT, CAMERA, Predictive(5, field_of_view=True), target=np.full((1, 2), 500.0), limits=ACC)
    with pytest.raises(RangeError, match="field_of_view"):
        servo.step(ROBOT.home, np.array([[480.0, 400.0]]), dt=0.02)


class Hostile:
    """A backend that raises, returns NaN, None, the wrong shape, or says it failed."""

    name = "hostile"

    def __init__(self, how: str) -> None:
        self.how = how

    def solve(self, problem, *, x0=None, time_limit=None):  # type: ignore[no-untyped-def]
        if self.how == "raise":
            raise RuntimeError("boom")
        if self.how == "nan":
            return BackendResult(np.full(problem.nx, np.nan), True, "optimal", 3)
        if self.how == "none":
            return BackendResult(None, False, "failed", 0)
        if self.how == "shape":
            return BackendResult(np.zeros(problem.nx + 2), True, "optimal", 1)
        return BackendResult(np.full(problem.nx, 1e3), False, "iteration limit", 99)

    def reset(self) -> None:
        pass


@settings(max_examples=30, deadline=None)
@given(st.sampled_from(["raise", "nan", "none", "shape", "fail"]), st.integers(0, 50))
def test_whatever_the_backend_returns_the_step_is_finite_and_in_the_box(how: str, seed: int) -> None:
    mpc = Predictive(6, backend=Hostile(how))
    ctx, bounds, rows, dU = period(seed)
    step = mpc.solve_period(ctx, dU, bounds, rows, (), limits=ACC, gain=1.0, deadline=None)
    assert step.status is StepStatus.FALLBACK and step.fallback and step.message.startswith("horizon")
    assert np.isfinite(step.dq).all()
    assert (step.dq >= bounds.lb).all() and (step.dq <= bounds.ub).all()


def test_a_strict_planner_raises_with_the_problem() -> None:
    mpc = Predictive(6, backend=Hostile("none"), strict=True)
    ctx, bounds, rows, dU = period(1)
    with pytest.raises(SolverError) as info:
        mpc.solve_period(ctx, dU, bounds, rows, (), limits=ACC, gain=1.0, deadline=None)
    assert info.value.problem is not None


@settings(max_examples=40, deadline=None)
@given(st.integers(0, 10_000), st.sampled_from([0.05, 0.02, 0.01, 0.005]), st.booleans())
def test_the_applied_step_never_leaves_the_servos_box(seed: int, dt: float, near: bool) -> None:
    mpc = Predictive(10)
    ctx, bounds, rows, dU = period(seed, dt=dt, near_limit=near)
    step = mpc.solve_period(ctx, dU, bounds, rows, (), limits=ACC, gain=1.0, deadline=None)
    assert np.isfinite(step.dq).all()
    assert (step.dq >= bounds.lb).all() and (step.dq <= bounds.ub).all()
    assert step.status in (StepStatus.OPTIMAL, StepStatus.FALLBACK)


def test_the_field_of_view_rows_of_later_stages_are_kept_soft() -> None:
    limits = (*ACC, FieldOfView(margin=10.0, braking=True))
    ctx, bounds, rows, dU = period(4)
    mpc = Predictive(6, field_of_view=True)
    rows = bounds_from_limits(limits, ctx)[1]
    p = mpc.build_period(ctx, bounds, rows, limits=limits)
    assert p.nx > 5 * ROBOT.n  # slacks: the servo's field of view and the horizon's
    step = mpc.solve_period(ctx, dU, bounds, rows, (), limits=limits, gain=1.0, deadline=None)
    assert step.status is StepStatus.OPTIMAL and math.isfinite(step.slack)


ACC_RUNS = [(s, n, dt) for s in ("medium", "fast") for n in (1, 3) for dt in (0.05, 0.02, 0.01)]


@pytest.fixture(scope="module")
def acceleration_runs() -> list[tuple[dict, dict]]:
    out = []
    for s, n, dt in ACC_RUNS:
        base = simulate(ROBOT, CAMERA, s, n, solver=QP("daqp"), dt=dt, limits=ACC).summary()
        mpc = simulate(
            ROBOT, CAMERA, s, n, solver=Predictive(), dt=dt, limits=ACC, feedforward=ConstantVelocityKalman()
        ).summary()
        out.append((base, mpc))
    return out


def test_the_predictive_step_halves_the_rms_error_under_acceleration_limits(acceleration_runs) -> None:  # type: ignore[no-untyped-def]
    rms = [m["rms_error_after_start_px"] / b["rms_error_after_start_px"] for b, m in acceleration_runs]
    worst = [m["max_error_after_start_px"] / b["max_error_after_start_px"] for b, m in acceleration_runs]
    assert math.exp(np.mean(np.log(rms))) <= 0.5
    # Issue 11's worst run: at most 1.1 (the auto horizon's 20 periods at 10 ms; 10 gave 1.21 on
    # fast, 1 point, where the one-step servo loses 16 steps and their errors go uncounted).
    assert max(rms) <= 1.1
    assert math.exp(np.mean(np.log(worst))) <= 0.65
    for base, mpc in acceleration_runs:
        for key in ("velocity_violations", "position_violations", "acceleration_violations"):
            assert mpc[key] == 0
        assert mpc["lost_steps"] <= base["lost_steps"]


def test_one_free_move_plans_the_first_step_held_over_the_horizon() -> None:
    mpc = Predictive(6, moves=1)
    ctx, bounds, rows, dU = period(3)
    step = mpc.solve_period(ctx, dU, bounds, rows, (), limits=ACC, gain=1.0, deadline=None)
    assert step.status is StepStatus.OPTIMAL
    assert np.all((bounds.lb <= step.dq) & (step.dq <= bounds.ub))
    p = mpc.build_period(ctx, bounds, rows, limits=ACC)
    assert p.n == ROBOT.n  # one move: the applied step's change, no later ones
    assert mpc._shifted(p.nx, ROBOT.n) is not None  # the warm start of a single block


def _arrays(problem):  # type: ignore[no-untyped-def]
    return (problem.H, problem.f, problem.lb, problem.ub, problem.G, problem.h)


def test_the_planner_sees_limits_that_change_between_periods() -> None:
    """The planner keeps what it derives from the robot's limits and the servo's limits for the
    period's timing; a new `JointLimits` on the same robot, or another limit (another scale) in the
    same list, must give the problem a fresh planner builds (it gave the old one's)."""
    robot = pa10()
    ctx, _, _, _ = period(3)
    ctx = dataclasses.replace(ctx, robot=robot)
    limits = [VelocityLimit(), PositionLimit(braking=True), AccelerationLimit()]

    def problem(planner: Predictive):  # type: ignore[no-untyped-def]
        bounds, _, _ = bounds_from_limits(tuple(sorted(limits, key=lambda lim: -lim.priority)), ctx)
        return planner.build_period(ctx, bounds, limits=limits)

    mpc = Predictive()
    last = problem(mpc)
    changes = (
        lambda: setattr(robot, "limits", dataclasses.replace(robot.limits, a_max=0.5 * robot.limits.a_max)),
        lambda: limits.__setitem__(0, VelocityLimit(scale=0.5)),
        lambda: limits.__setitem__(2, AccelerationLimit(scale=0.8)),
    )
    for change in changes:
        change()
        mine, fresh = problem(mpc), problem(Predictive())
        for a, b in zip(_arrays(mine), _arrays(fresh), strict=True):
            np.testing.assert_array_equal(a, b)
        assert any(
            a.shape != b.shape or not np.array_equal(a, b) for a, b in zip(_arrays(mine), _arrays(last), strict=True)
        )
        last = mine


@pytest.mark.parametrize("name", ["horizon", "decay", "moves", "tolerance", "lookahead"])
def test_the_planners_shape_cannot_be_reassigned(name: str) -> None:
    """Review defect: ``mpc.horizon = 5`` left the condensed problem's structure at the old horizon
    (the next build failed on shapes, and the step fell back, unexplained)."""
    mpc = Predictive()
    with pytest.raises(AttributeError, match=f"{name}: fixed"):
        setattr(mpc, name, getattr(mpc, name))
    mpc.regularization = 1e-6  # read every period: assigning it checks it and takes effect
    assert mpc.regularization == 1e-6
    with pytest.raises(RangeError, match="regularization"):
        mpc.regularization = -1.0


def test_the_auto_horizon_spans_the_lookahead_within_its_floor_and_cap() -> None:
    mpc = Predictive()
    assert mpc.lookahead == 0.2 and mpc.horizon == 10 and mpc.moves == 5
    assert [mpc.horizon_at(dt) for dt in (1.0, 0.05, 0.02, 0.015, 0.01, 0.005, 0.001)] == [10, 10, 10, 14, 20, 40, 40]
    assert Predictive(lookahead=0.5).horizon_at(0.02) == 25
    fixed = Predictive(7)
    assert fixed.lookahead is None and fixed.horizon_at(0.001) == 7
    assert "lookahead=0.2" in repr(mpc) and "horizon='auto'" in repr(mpc) and "lookahead" not in repr(fixed)


def test_the_auto_horizon_plans_what_a_fixed_horizon_of_as_many_periods_plans() -> None:
    ctx, bounds, rows, dU = period(2, dt=0.01, near_limit=True)
    auto, fixed = Predictive(), Predictive(20)
    for a, b in zip(
        _arrays(auto.build_period(ctx, bounds, rows, limits=ACC)),
        _arrays(fixed.build_period(ctx, bounds, rows, limits=ACC)),
        strict=True,
    ):
        np.testing.assert_array_equal(a, b)
    assert auto.horizon == 20
    one = auto.solve_period(ctx, dU, bounds, rows, (), limits=ACC, gain=1.0, deadline=None)
    two = fixed.solve_period(ctx, dU, bounds, rows, (), limits=ACC, gain=1.0, deadline=None)
    np.testing.assert_array_equal(one.dq, two.dq)


def test_a_jittering_period_keeps_the_auto_horizon_and_a_new_one_changes_it() -> None:
    mpc = Predictive()

    def plan(dt: float) -> int:
        ctx, bounds, rows, dU = period(1, dt=dt)
        step = mpc.solve_period(ctx, dU, bounds, rows, (), limits=ACC, gain=1.0, deadline=None)
        assert step.status is StepStatus.OPTIMAL
        assert np.all((bounds.lb <= step.dq) & (step.dq <= bounds.ub))
        return mpc.horizon

    assert plan(0.01) == 20
    assert [plan(dt) for dt in (0.00999, 0.01001, 0.0099, 0.0101)] == [20] * 4  # 21 or 20 wanted: kept
    assert plan(0.005) == 40
    assert plan(0.05) == 10
    mpc.reset()
    assert plan(0.00999) == 21  # after a reset the period's own horizon, exactly


@pytest.mark.parametrize(
    ("lookahead", "error"),
    [(0.0, RangeError), (-0.1, RangeError), (math.nan, NonFiniteError), (math.inf, NonFiniteError), ("s", ShapeError)],
)
def test_a_lookahead_must_be_a_positive_time(lookahead, error) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(error, match="lookahead"):
        Predictive(lookahead=lookahead)


def test_a_lookahead_needs_the_auto_horizon_and_a_period_must_be_positive() -> None:
    with pytest.raises(RangeError, match="lookahead: only with horizon='auto'"):
        Predictive(5, lookahead=0.2)
    for dt in (0.0, -0.01, math.nan, math.inf):
        with pytest.raises(QpservoError, match="dt"):
            Predictive().horizon_at(dt)
    ctx, bounds, rows, _ = period(0)
    for dt in (0.0, math.nan):  # a context built by hand: the planner names the period, not a ZeroDivisionError
        with pytest.raises(QpservoError, match="dt"):
            Predictive().build_period(dataclasses.replace(ctx, dt=dt), bounds, rows, limits=ACC)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.sampled_from([0.05, 0.02, 0.0125, 0.01, 0.00999, 0.0101, 0.005, 0.004]), min_size=1, max_size=6))
def test_whatever_the_periods_the_auto_horizon_stays_near_its_own_and_the_step_in_its_box(periods) -> None:  # type: ignore[no-untyped-def]
    mpc = Predictive()
    for i, dt in enumerate(periods):
        ctx, bounds, rows, dU = period(i, dt=dt)
        step = mpc.solve_period(ctx, dU, bounds, rows, (), limits=ACC, gain=1.0, deadline=None)
        assert np.isfinite(step.dq).all()
        assert np.all((bounds.lb <= step.dq) & (step.dq <= bounds.ub))
        assert abs(mpc.horizon - mpc.horizon_at(dt)) <= 1 and 10 <= mpc.horizon <= 40


def test_assigning_the_planners_backend_and_switches_checks_them() -> None:
    """Review defect: ``backend``, ``field_of_view`` and ``strict`` were plain attributes: a
    non-backend was taken (the next period fell back, logged), ``strict`` did not reach the
    one-step QP, and ``field_of_view="no"`` switched the rows on."""
    mpc = Predictive(4)
    ctx, bounds, rows, dU = period(0)
    mpc.solve_period(ctx, dU, bounds, rows, (), limits=ACC, gain=1.0, deadline=None)
    assert mpc._last is not None
    mpc.backend = "proxqp"  # type: ignore[assignment]
    assert mpc.name == "mpc-proxqp" and mpc._last is None  # the old backend's plan is dropped
    assert mpc.one_step.name == "qp-daqp"  # the plain-solver QP keeps its own
    step = mpc.solve_period(ctx, dU, bounds, rows, (), limits=ACC, gain=1.0, deadline=None)
    assert step.status is StepStatus.OPTIMAL
    with pytest.raises(QpservoError, match="backend: expected a backend name"):
        mpc.backend = object()  # type: ignore[assignment]
    assert mpc.name == "mpc-proxqp"
    mpc.strict = True
    assert mpc.one_step.strict is True
    for name in ("strict", "field_of_view"):
        with pytest.raises(ShapeError, match=f"{name}: expected True or False"):
            setattr(mpc, name, "no")
        with pytest.raises(ShapeError, match=f"{name}: expected True or False"):
            Predictive(**{name: 1})
    assert mpc.strict is True and mpc.field_of_view is False


class FailsOnce:
    """daqp, except that its first call says "infeasible" (as daqp itself has on feasible plans)."""

    name = "fails-once"

    def __init__(self) -> None:
        from qpservo.solvers.backends import make_backend

        self.inner = make_backend("daqp", tolerance=1e-9)
        self.problems: list = []

    def solve(self, problem, *, x0=None, time_limit=None):  # type: ignore[no-untyped-def]
        self.problems.append(problem)
        if len(self.problems) == 1:
            return BackendResult(None, False, "infeasible", 4)
        return self.inner.solve(problem, x0=x0, time_limit=time_limit)

    def reset(self) -> None:
        self.inner.reset()


def test_a_plan_the_backend_fails_on_is_solved_again_with_a_larger_ridge() -> None:
    """daqp called feasible plans infeasible (30 periods of the acceleration sweep, slow 3 points at
    12-19 ms), and each ended in the clipped least-norm step; once more with the ridge 1e-6, each is
    a plan. The step says so in its message."""
    from qpservo.solvers.predictive import RETRY_REGULARIZATION

    backend = FailsOnce()
    mpc = Predictive(6, backend=backend)
    ctx, bounds, rows, dU = period(2, near_limit=True)
    step = mpc.solve_period(ctx, dU, bounds, rows, (), limits=ACC, gain=1.0, deadline=None)
    assert step.status is StepStatus.OPTIMAL and not step.fallback
    assert "re-solved with the ridge 1e-06" in step.message and "infeasible" in step.message
    first, second = backend.problems
    added = np.diag(second.H) - np.diag(first.H)
    np.testing.assert_allclose(added, RETRY_REGULARIZATION - mpc.regularization, rtol=0, atol=1e-13)
    assert np.all((bounds.lb <= step.dq) & (step.dq <= bounds.ub))
    fresh = Predictive(6, regularization=RETRY_REGULARIZATION).solve_period(
        ctx, dU, bounds, rows, (), limits=ACC, gain=1.0, deadline=None
    )
    np.testing.assert_allclose(step.dq, fresh.dq, atol=1e-9)  # the plan of the larger ridge
    always = Predictive(6, backend=Hostile("fail")).solve_period(
        ctx, dU, bounds, rows, (), limits=ACC, gain=1.0, deadline=None
    )
    assert always.status is StepStatus.FALLBACK and "with the ridge 1e-06 too" in always.message


def test_the_sweeps_daqp_failures_on_the_slow_sequence_are_planned_again() -> None:
    trace = simulate(
        ROBOT, CAMERA, "slow", 3, solver=Predictive(), dt=0.012, limits=ACC, feedforward=ConstantVelocityKalman()
    )
    s = trace.summary()
    assert s["fallbacks"] == 0  # 9 before the re-solve
    assert s["rms_error_after_start_px"] < 5.0  # 11.05 px with those 9 fallbacks, 3.59 without


def test_the_planner_keeps_its_problems_shape_when_the_later_rows_come_and_go() -> None:
    # A period with later-stage rows, then one without: the second keeps the first's slack, idle,
    # so the backend updates its workspace instead of setting it up afresh (13 set-ups on medium,
    # 3 points, 10 ms before, 5 now); its plan is the one a fresh planner makes.
    mpc = Predictive(10)
    near = period(1, near_limit=True)
    first = mpc.build_period(near[0], near[1], near[2], limits=ACC)
    assert first.nx > first.n  # the later stages' rows, with their slack
    ctx = dataclasses.replace(period(2)[0], v_prev=np.zeros(ROBOT.n))  # at rest: no stage reaches a limit
    bounds, rows, _ = bounds_from_limits(ACC, ctx)
    second = mpc.build_period(ctx, bounds, rows, limits=ACC)
    fresh = Predictive(10).build_period(ctx, bounds, rows, limits=ACC)
    assert fresh.nx == fresh.n and fresh.m == 0  # nothing to slacken
    assert second.H.shape == first.H.shape and second.G.shape == first.G.shape
    ours, theirs = Predictive(10).backend.solve(second), Predictive(10).backend.solve(fresh)
    assert ours.ok and theirs.ok
    np.testing.assert_allclose(ours.x[: fresh.nx], theirs.x, rtol=1e-9, atol=1e-12)
    assert abs(ours.x[fresh.nx :]).max() <= 1e-12  # the idle slack


def test_an_idle_slack_is_kept_only_for_a_problem_of_the_same_moves() -> None:
    mpc = Predictive(moves=None)  # one move per stage: the variables follow the automatic horizon
    near = period(1, dt=0.01, near_limit=True)
    first = mpc.build_period(near[0], near[1], near[2], limits=ACC)  # 20 periods at 10 ms, with rows
    assert first.nx > first.n == 20 * ROBOT.n
    ctx = dataclasses.replace(period(2, dt=0.02)[0], v_prev=np.zeros(ROBOT.n))
    bounds, rows, _ = bounds_from_limits(ACC, ctx)
    second = mpc.build_period(ctx, bounds, rows, limits=ACC)  # 10 periods at 20 ms, no later rows
    assert second.n == 10 * ROBOT.n and second.nx == second.n  # no slacks of the other problem


@settings(max_examples=30, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 10_000), st.booleans(), st.booleans()), min_size=2, max_size=6))
def test_one_planner_over_periods_whose_rows_come_and_go_plans_as_a_fresh_one(periods) -> None:  # type: ignore[no-untyped-def]
    # The kept shape (idle slacks, padded rows, the backend's workspace) must leave no trace: each
    # period's step is finite, in its box, and as good as a fresh planner's on the same period.
    mpc = Predictive(10)
    for seed, near, still in periods:
        ctx, bounds, rows, dU = period(seed, near_limit=near)
        if still:  # at rest: no later stage reaches a limit, the rows go
            ctx = dataclasses.replace(ctx, v_prev=np.zeros(ROBOT.n))
            bounds, rows, _ = bounds_from_limits(ACC, ctx)
        step = mpc.solve_period(ctx, dU, bounds, rows, (), limits=ACC, gain=1.0, deadline=None)
        fresh = Predictive(10).solve_period(ctx, dU, bounds, rows, (), limits=ACC, gain=1.0, deadline=None)
        assert np.isfinite(step.dq).all()
        assert (step.dq >= bounds.lb).all() and (step.dq <= bounds.ub).all()
        assert step.status is fresh.status
        assert step.objective == pytest.approx(fresh.objective, rel=1e-6, abs=1e-6)
