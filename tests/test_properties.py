"""Property tests (hypothesis) of every entry point at small scale: the promises the fuzz campaign checks.

- every solver (QP on every backend, the baselines) returns a finite step inside the box it promises,
  for random Jacobians, errors, boxes, rows and terms; a status it documents;
- bad arguments raise a typed qpservo error naming the argument;
- ``ImageServo.step`` with random limits gives a finite step inside its bounds;
- ``simulate`` with a damaged measurement and a faulty backend runs to the end without breaking a limit.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from benchmarks.fuzz_faults import FaultyBackend
from benchmarks.fuzz_loop import FaultyMeasurement
from benchmarks.fuzz_solvers import qp_backends
from qpservo import (
    QP,
    AccelerationLimit,
    Bounds,
    DampedLeastSquares,
    FieldOfView,
    ImageServo,
    JointDamper,
    LinearInequality,
    PositionLimit,
    PseudoInverse,
    QuadraticTerm,
    StepStatus,
    VelocityLimit,
    pa10,
    pa10_camera,
    simulate,
)
from qpservo.bounds import intersect
from qpservo.errors import BoundsError, NonFiniteError, QpservoError, ShapeError

ROBOT = pa10()
CAMERA = pa10_camera()
SETTINGS = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
#: Measurement faults and a backend fault, drawn by the closed-loop property tests.
LOOP_FAULTS = {
    "noise": st.sampled_from([0.0, 0.5, 5.0]),
    "drop": st.sampled_from([0.0, 0.1, 0.3]),
    "outliers": st.sampled_from([0.0, 0.05]),
    "nan": st.sampled_from([0.0, 0.05]),
    "fault": st.sampled_from(["raises", "nan", "wrong-shape", "out-of-box", "stopped-short", "returns-none"]),
}
LOOP_SETTINGS = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)

finite = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False, allow_infinity=False)


@st.composite
def problems(draw: st.DrawFn, *, rows: bool = True, terms: bool = True) -> dict:
    """A step problem: Z (2N, n), dU, a box of mixed kinds, maybe rows and terms."""
    n = draw(st.integers(1, 8))
    m = 2 * draw(st.integers(1, 4))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    Z = rng.normal(size=(m, n)) * 10.0 ** draw(st.floats(0.0, 3.5))
    if draw(st.booleans()):
        Z[: m // 2] = 0.0  # zero rows
    if n > 1 and draw(st.booleans()):
        Z[:, -1] = Z[:, 0]  # rank-deficient
    dU = rng.normal(size=m) * 10.0 ** draw(st.floats(-2.0, 4.0))
    lb, ub = np.empty(n), np.empty(n)
    for i in range(n):
        kind = draw(st.sampled_from(["sym", "excl0", "fixed", "lower-inf", "upper-inf", "tiny"]))
        v = 10.0 ** draw(st.floats(-4.0, -1.0))
        lb[i], ub[i] = {
            "sym": (-v, v),
            "excl0": (v, 2.0 * v),
            "fixed": (v / 3.0, v / 3.0),
            "lower-inf": (-math.inf, v),
            "upper-inf": (-v, math.inf),
            "tiny": (-1e-9, 1e-9),
        }[kind]
    previous = rng.normal(size=n) * 1e-3
    bounds = Bounds(
        lb,
        ub,
        velocity_lb=-np.abs(rng.normal(size=n)) * 1e-2,
        velocity_ub=np.abs(rng.normal(size=n)) * 1e-2,
        acceleration_lb=previous - 1e-3,
        acceleration_ub=previous + 1e-3,
        previous=previous,
    )
    constraints: list[LinearInequality] = []
    if rows and draw(st.booleans()):
        k = draw(st.integers(1, 4))
        G = rng.normal(size=(k, n)) * 10.0 ** draw(st.floats(0.0, 3.0))
        x0 = np.clip(rng.normal(size=n) * 1e-3, lb, ub)
        h = G @ x0 + np.abs(rng.normal(size=k))
        constraints.append(LinearInequality(G, h, draw(st.booleans()), 10.0 ** draw(st.floats(0.0, 5.0))))
    objective: list[QuadraticTerm] = []
    if terms and draw(st.booleans()):
        F = rng.normal(size=(n, n))
        P = F.T @ F if draw(st.booleans()) else np.abs(rng.normal(size=n))
        objective.append(QuadraticTerm(P * 10.0 ** draw(st.floats(-3.0, 3.0)), rng.normal(size=n)))
    return {"Z": Z, "dU": dU, "bounds": bounds, "constraints": constraints, "terms": objective}


def _check_qp_step(step, bounds: Bounds) -> None:  # type: ignore[no-untyped-def]
    assert isinstance(step.status, StepStatus)
    assert np.isfinite(step.dq).all()
    assert bounds.contains(step.dq, tol=0.0), (step.status, step.message)
    assert step.fallback == (step.status in (StepStatus.FALLBACK, StepStatus.DEADLINE))
    assert math.isfinite(step.objective) and step.objective >= 0.0


@pytest.mark.parametrize("backend", qp_backends())
@SETTINGS
@given(problem=problems())
def test_every_qp_backend_gives_a_finite_step_inside_the_box(backend: str, problem: dict) -> None:
    solver = QP(backend)
    for _ in range(2):  # cold, then warm from the first answer
        step = solver.solve(
            problem["Z"],
            problem["dU"],
            problem["bounds"],
            constraints=problem["constraints"],
            terms=problem["terms"],
            deadline=0.5,
        )
        _check_qp_step(step, problem["bounds"])


@pytest.mark.parametrize("name", ["pinv-scale", "pinv-clip", "pinv-none", "pinv-scale-acc", "dls"])
@SETTINGS
@given(problem=problems())
def test_every_baseline_gives_a_finite_step_inside_its_box(name: str, problem: dict) -> None:
    solver = {
        "pinv-scale": lambda: PseudoInverse("scale"),
        "pinv-clip": lambda: PseudoInverse("clip"),
        "pinv-none": lambda: PseudoInverse("none"),
        "pinv-scale-acc": lambda: PseudoInverse("scale", acceleration=True),
        "dls": lambda: DampedLeastSquares(10.0),
    }[name]()
    b = problem["bounds"]
    step = solver.solve(problem["Z"], problem["dU"], b, constraints=problem["constraints"], terms=problem["terms"])
    assert np.isfinite(step.dq).all()
    if name == "pinv-none":
        assert step.status is StepStatus.UNBOUNDED
        return
    if name == "pinv-scale-acc":
        lo, hi, _ = intersect(b.acceleration_lb, b.acceleration_ub, b.velocity_lb, b.velocity_ub)
    else:
        lo, hi = b.velocity_lb, b.velocity_ub
    assert ((step.dq >= lo) & (step.dq <= hi)).all()
    assert step.status in (StepStatus.OPTIMAL, StepStatus.SATURATED)


@st.composite
def extreme_problems(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray, Bounds]:
    """Finite problems at the ends of float range: Z from 1e-320 (subnormal) to 1e300 [px/rad], dU from
    1e-300 to 1e300 [px], a box finite or infinite: the numbers overflow or underflow inside a solve."""
    n = draw(st.integers(1, 7))
    m = draw(st.integers(1, 6))
    rng = np.random.default_rng(draw(st.integers(0, 2**31 - 1)))
    Z = rng.uniform(-1.0, 1.0, size=(m, n)) * 10.0 ** draw(st.integers(-320, 300))
    dU = rng.uniform(-1.0, 1.0, size=m) * 10.0 ** draw(st.integers(-300, 300))
    v = draw(st.sampled_from([1e-3, 1.0, 1e300, math.inf]))
    vel = draw(st.sampled_from([1e-3, 1.0, math.inf]))
    bounds = Bounds(np.full(n, -v), np.full(n, v), velocity_lb=np.full(n, -vel), velocity_ub=np.full(n, vel))
    return Z, dU, bounds


# numpy reports the overflow it meets on the way (as a RuntimeWarning); the answer is what is tested.
@pytest.mark.filterwarnings(
    "ignore:overflow encountered:RuntimeWarning", "ignore:invalid value encountered:RuntimeWarning"
)
@SETTINGS
@given(problem=extreme_problems())
def test_a_problem_that_overflows_float_range_still_ends_in_a_finite_step_that_says_so(problem: tuple) -> None:
    """Finite arguments whose solve overflows (dU 1e300 px on a Z of 1e-8, say) or underflows: every
    solver gives a finite step inside the box it promises, and a step that is not the solver's own
    answer says so (status ``fallback``); no solver raises."""
    from qpservo.solvers import Predictive

    Z, dU, bounds = problem
    velocity = Bounds(bounds.velocity_lb, bounds.velocity_ub)
    native = [name for name in qp_backends() if not name.startswith("qpsolvers:")]  # those with a time limit
    solvers = [QP(name) for name in native] + [Predictive(horizon=2)]
    baselines = [PseudoInverse("scale"), PseudoInverse("clip"), PseudoInverse("clip", truncation=1e-6)]
    for solver in [*solvers, *baselines, DampedLeastSquares(10.0)]:
        # A budget, as a servo gives one: an iterative backend may otherwise run its full iteration
        # limit on a badly scaled problem (ProxQP: 1.5 million inner iterations, seconds).
        step = solver.solve(Z, dU, bounds, deadline=0.05)
        assert isinstance(step.status, StepStatus)
        assert np.isfinite(step.dq).all(), (solver.name, step.status, step.message)
        assert step.fallback == (step.status in (StepStatus.FALLBACK, StepStatus.DEADLINE)), solver.name
        box = bounds if solver in solvers or step.fallback else velocity
        assert box.contains(step.dq, tol=0.0), (solver.name, step.status, step.message)
        if step.fallback:
            assert step.message, solver.name


@SETTINGS
@given(
    problem=problems(rows=False, terms=False),
    what=st.sampled_from(["Z-nan", "Z-shape", "dU-shape", "dU-inf", "bounds-n", "bounds-type", "deadline", "rows"]),
    solver=st.sampled_from(["qp", "pinv", "dls"]),
)
def test_bad_arguments_raise_a_typed_error_naming_them(problem: dict, what: str, solver: str) -> None:
    s = {"qp": lambda: QP("daqp"), "pinv": PseudoInverse, "dls": lambda: DampedLeastSquares(1.0)}[solver]()
    Z, dU, bounds = problem["Z"], problem["dU"], problem["bounds"]
    kwargs: dict = {}
    name, error = what.split("-")[0], QpservoError
    if what == "Z-nan":
        Z = Z.copy()
        Z[0, 0] = math.nan
        error = NonFiniteError
    elif what == "Z-shape":
        Z = Z.ravel()
        error = ShapeError
    elif what == "dU-shape":
        dU = np.concatenate((dU, [1.0]))
        error = ShapeError
    elif what == "dU-inf":
        dU = dU.copy()
        dU[-1] = math.inf
        error = NonFiniteError
    elif what == "bounds-n":
        bounds = Bounds(np.full(Z.shape[1] + 1, -1.0), np.full(Z.shape[1] + 1, 1.0))
        error = BoundsError
    elif what == "bounds-type":
        bounds = (bounds.lb, bounds.ub)  # type: ignore[assignment]
        error = ShapeError
    elif what == "deadline":
        kwargs["deadline"] = -1.0
    else:
        kwargs["constraints"] = [LinearInequality(np.ones((1, Z.shape[1] + 1)), np.ones(1))]
        name = "constraints"
    with pytest.raises(error) as info:
        s.solve(Z, dU, bounds, **kwargs)
    assert name in str(info.value)


@LOOP_SETTINGS
@given(
    limits=st.lists(
        st.sampled_from(
            ["velocity", "position", "braking", "acceleration", "damper", "fov", "fov-hard", "fov-braking"]
        ),
        min_size=1,
        max_size=4,
        unique=True,
    ),
    seed=st.integers(0, 2**31 - 1),
    solver=st.sampled_from(["daqp", "proxqp", "osqp", "pinv"]),
    missing=st.booleans(),
)
def test_image_servo_step_with_random_limits_is_finite_and_inside_its_bounds(
    limits: list[str], seed: int, solver: str, missing: bool
) -> None:
    rng = np.random.default_rng(seed)
    accel = float(rng.uniform(0.1, 1.0))
    # Braking counts on no more deceleration than the acceleration limit allows (check_braking).
    decel = accel * float(rng.uniform(0.5, 1.0)) if "acceleration" in limits else float(rng.uniform(0.1, 1.0))
    make = {
        "velocity": lambda: VelocityLimit(scale=float(rng.uniform(0.1, 1.0))),
        "position": lambda: PositionLimit(),
        "braking": lambda: PositionLimit(braking=True, deceleration=decel),
        "acceleration": lambda: AccelerationLimit(scale=accel),
        "damper": lambda: JointDamper(),
        "fov": lambda: FieldOfView(margin=float(rng.uniform(0.0, 50.0))),
        "fov-hard": lambda: FieldOfView(margin=10.0, soft=False),
        "fov-braking": lambda: FieldOfView(margin=10.0, braking=True, deceleration=decel),
    }
    chosen = tuple(make[k]() for k in limits)
    s = QP(solver) if solver != "pinv" else PseudoInverse("scale")
    target = np.column_stack((rng.uniform(100, 900, 3), rng.uniform(100, 650, 3)))
    servo = ImageServo(ROBOT, CAMERA, s, target=target, limits=chosen)
    q = ROBOT.q_min + (ROBOT.q_max - ROBOT.q_min) * rng.uniform(0.02, 0.98, ROBOT.nq)
    v_prev = rng.normal(size=ROBOT.n) * 0.2
    for _ in range(3):
        pixels = target + rng.normal(size=target.shape) * rng.uniform(1.0, 300.0)
        if missing:
            pixels[int(rng.integers(3))] = math.nan
        out = servo.step(q, pixels, dt=0.01, tau=float(rng.uniform(0.0, 0.005)), v_prev=v_prev, deadline=None)
        dq = out.step.dq
        assert np.isfinite(dq).all()
        if solver != "pinv":
            assert out.bounds.contains(dq, tol=0.0), (out.step.status, out.step.message)
        q = ROBOT.integrate(q, dq)
        v_prev = None  # type: ignore[assignment]


@LOOP_SETTINGS
@given(
    **LOOP_FAULTS,
    backend=st.sampled_from(["daqp", "proxqp", "osqp"]),
    seed=st.integers(0, 1000),
)
def test_simulate_with_faults_runs_to_the_end_inside_the_limits(
    noise: float, drop: float, outliers: float, nan: float, fault: str, backend: str, seed: int
) -> None:
    source = FaultyMeasurement(
        CAMERA, noise=noise, drop=drop, outliers=outliers, nan_points=nan, inf_points=nan, seed=seed
    )
    solver = QP(FaultyBackend(backend, fault, seed=seed, rate=0.2), warm_active_set=False)
    trace = simulate(ROBOT, CAMERA, "medium", 3, solver=solver, dt=0.01, tau=0.002, measurement=source, max_steps=25)
    s = trace.summary()
    assert trace.steps == 25
    assert np.isfinite(trace.dq).all()
    assert s["velocity_violations"] == 0 and s["position_violations"] == 0


@LOOP_SETTINGS
@given(
    **LOOP_FAULTS,
    dt=st.sampled_from([0.05, 0.02, 0.01, 0.005]),
    seed=st.integers(0, 1000),
)
def test_the_predictive_loop_with_faults_runs_to_the_end_inside_every_limit(
    noise: float, drop: float, outliers: float, nan: float, fault: str, dt: float, seed: int
) -> None:
    """The planner (auto horizon: 10 to 40 periods over these ΔT) with a target-motion estimate,
    under measurement faults and a backend that fails a fifth of the time: every step finite,
    no velocity, position or acceleration violation."""
    from qpservo import ConstantVelocityKalman
    from qpservo.limits import AccelerationLimit
    from qpservo.solvers import Predictive

    source = FaultyMeasurement(
        CAMERA, noise=noise, drop=drop, outliers=outliers, nan_points=nan, inf_points=nan, seed=seed
    )
    limits = (VelocityLimit(), PositionLimit(braking=True), AccelerationLimit())
    solver = Predictive(backend=FaultyBackend("daqp", fault, seed=seed, rate=0.2))
    trace = simulate(
        ROBOT,
        CAMERA,
        "fast",
        3,
        solver=solver,
        dt=dt,
        tau=0.002,
        measurement=source,
        limits=limits,
        feedforward=ConstantVelocityKalman(),
        max_steps=25,
    )
    s = trace.summary()
    assert trace.steps == 25
    assert np.isfinite(trace.dq).all()
    assert s["velocity_violations"] == 0 and s["position_violations"] == 0 and s["acceleration_violations"] == 0


# -- what may be assigned after construction --------------------------------------------------------
any_number = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(min_value=-10.0, max_value=10.0),
    st.integers(-5, 5),
    st.just("1.0"),
    st.none(),
)


@pytest.mark.filterwarnings(  # a gain near float's range overflows in numpy first (see the note in the test)
    "ignore:overflow encountered:RuntimeWarning", "ignore:invalid value encountered:RuntimeWarning"
)
@LOOP_SETTINGS
@given(
    gain=any_number,
    shift=st.lists(st.floats(allow_nan=True, allow_infinity=True, width=64), min_size=0, max_size=8),
    home=st.floats(-1.0, 1.0),
    scale=st.floats(0.05, 1.0),
)
def test_assigning_servo_and_robot_attributes_gives_a_typed_error_or_a_safe_step(
    gain: object, shift: list[float], home: float, scale: float
) -> None:
    """Whatever is assigned to a servo's gain, target and limits and to its robot's home, the
    assignment raises a typed error naming the attribute, or the next step is finite and inside its
    bounds; a refused assignment leaves the old value. A gain or target accepted but so large that
    the error overflows float range (1e153 and up) is named when the step raises, as a gain given at
    construction is (`test_target_depth_gain_and_timing_are_named_when_wrong`)."""
    from qpservo.errors import JointLimitError, RangeError

    robot = pa10()
    target = np.array([[563.9, 458.1], [600.0, 440.0]])
    servo = ImageServo(robot, CAMERA, QP("daqp"), target=target)
    old_gain = servo.gain
    try:
        servo.gain = gain  # type: ignore[assignment]
    except (RangeError, NonFiniteError, ShapeError) as exc:
        assert "gain" in str(exc)
        assert servo.gain == old_gain
    new = np.array(shift + [0.0] * 4)[:4].reshape(2, 2) + target
    old_target = servo.target
    try:
        servo.target = new if len(shift) != 3 else new[:1]
    except (NonFiniteError, ShapeError) as exc:
        assert "target" in str(exc)
        assert servo.target is old_target
    old_home = robot.home
    try:
        robot.home = robot.home + home
    except JointLimitError as exc:
        assert "home" in str(exc)
        assert robot.home is old_home
    servo.limits = (VelocityLimit(scale=scale), PositionLimit(braking=True), AccelerationLimit())
    try:
        out = servo.step(robot.home, target + 7.0, dt=0.01)
    except NonFiniteError as exc:
        assert "gain" in str(exc) and "target" in str(exc)
        assert servo.gain * float(np.abs(servo.target).max()) > 1e150  # λ (target − pixels) past 1e154
        return
    assert np.isfinite(out.step.dq).all()
    assert out.bounds.contains(out.step.dq, tol=0.0)


@SETTINGS
@given(process=any_number, measurement=any_number, drift=st.floats(-50.0, 50.0))
def test_assigning_the_kalman_noises_gives_a_typed_error_or_finite_predictions(
    process: object, measurement: object, drift: float
) -> None:
    from qpservo.errors import RangeError
    from qpservo.estimation import ConstantVelocityKalman

    kf = ConstantVelocityKalman()
    for name, value in (("process_noise", process), ("measurement_noise", measurement)):
        before = getattr(kf, name)
        try:
            setattr(kf, name, value)
        except (RangeError, NonFiniteError, ShapeError) as exc:
            assert name in str(exc)
            assert getattr(kf, name) == before
    pixels = np.array([[500.0, 400.0], [520.0, 410.0]])
    for k in range(6):
        kf.update(pixels + k * drift, np.zeros((2, 2)))
    predicted = kf.predict()
    assert predicted is not None and np.isfinite(predicted).all()


any_object = st.one_of(any_number, st.booleans(), st.just("daqp"), st.just("nonesuch"), st.just(np.bool_(False)))


@SETTINGS
@given(jump=any_number, switch=any_object, backend=any_object, kf=st.booleans())
def test_assigning_switches_backends_and_jumps_gives_a_typed_error_or_a_finite_step(
    jump: object, switch: object, backend: object, kf: bool
) -> None:
    """Whatever is assigned to a QP's switches and backend and to an estimate's jump threshold, the
    assignment raises a typed error naming it (the old value kept), or the next step is finite and
    inside its box and the estimate's prediction finite."""
    from qpservo.errors import RangeError
    from qpservo.estimation import ConstantVelocityKalman, FiniteDifference

    rng = np.random.default_rng(0)
    Z = rng.normal(size=(4, 7)) * 1e3
    dU = rng.uniform(-50.0, 50.0, 4)
    bounds = Bounds(np.full(7, -0.01), np.full(7, 0.01))
    qp = QP("daqp")
    for name in ("warm_active_set", "polish", "strict"):
        before = getattr(qp, name)
        try:
            setattr(qp, name, switch)
        except ShapeError as exc:
            assert name in str(exc) and getattr(qp, name) is before
        else:
            assert getattr(qp, name) is bool(switch)
    old = qp.backend
    try:
        qp.backend = backend  # type: ignore[assignment]
    except QpservoError as exc:
        assert "backend" in str(exc) and qp.backend is old
    step = qp.solve(Z, dU, bounds)
    assert np.isfinite(step.dq).all() and bounds.contains(step.dq, tol=0.0)
    est = ConstantVelocityKalman() if kf else FiniteDifference()
    try:
        est.jump = jump  # type: ignore[assignment]
    except (RangeError, NonFiniteError, ShapeError) as exc:
        assert "jump" in str(exc) and est.jump == 50.0
    for k in range(5):
        est.update(np.array([[500.0 + 3.0 * k, 400.0]]), np.zeros((1, 2)))
    predicted = est.predict()
    assert predicted is None or np.isfinite(predicted).all()


@SETTINGS
@given(dt=any_number, lookahead=any_number)
@example(dt=5.755447082879462e-304, lookahead=103466.0)  # found by hypothesis: lookahead / dt is inf
def test_the_auto_horizon_of_any_period_is_a_bounded_whole_number_or_a_typed_error(
    dt: object, lookahead: object
) -> None:
    from qpservo.errors import RangeError
    from qpservo.solvers import Predictive
    from qpservo.solvers.predictive import DEFAULT_HORIZON, MAX_AUTO_HORIZON

    try:
        mpc = Predictive(lookahead=lookahead)  # type: ignore[arg-type]
    except (RangeError, NonFiniteError, ShapeError) as exc:
        assert "lookahead" in str(exc)
        mpc = Predictive()
    try:
        N = mpc.horizon_at(dt)  # type: ignore[arg-type]
    except (RangeError, NonFiniteError, ShapeError) as exc:
        assert "dt" in str(exc)
    else:
        assert isinstance(N, int) and DEFAULT_HORIZON <= N <= MAX_AUTO_HORIZON
