"""Tests of qpservo.analysis: the linearised discrete-time servo loop."""

from __future__ import annotations

import control
import numpy as np
import pytest

from qpservo import analysis as an
from qpservo.errors import NonFiniteError, QpservoError, RangeError, ShapeError, TimingError
from qpservo.estimation import ConstantVelocityKalman, FiniteDifference

DT = 0.04  # s, an arbitrary control period

DELTAS = [0.0, 0.01, 0.1, 0.2, 0.24, 0.25, 0.26, 0.3, 0.5, 0.7, 0.9, 0.99]


def hand_recursion(w: np.ndarray, gain: float, delta: float = 0.0) -> np.ndarray:
    """e_k = e_{k-1} − λ(1−δ) e_{k-1} − λδ e_{k-2} + w_k from rest, written out by hand."""
    e = np.zeros_like(w, dtype=float)
    prev, prev2 = 0.0, 0.0
    for k in range(len(w)):
        e[k] = prev - gain * (1.0 - delta) * prev - gain * delta * prev2 + w[k]
        prev2, prev = prev, e[k]
    return e


def piecewise_constant_w() -> np.ndarray:
    """Initial error, then three constant-velocity segments and a pause (px per period)."""
    return np.concatenate([[4.0], np.full(30, -1.5), np.zeros(25), np.full(20, 2.25), np.full(24, -0.75)])


# ----------------------------------------------------------------------------- stability


@pytest.mark.parametrize("delta", DELTAS)
def test_closed_form_max_gain_matches_numeric_poles(delta: float) -> None:
    lam_max = an.max_stable_gain(delta)
    tau = delta * DT

    def radius(gain: float) -> float:
        return float(np.abs(an.loop_poles(gain, DT, tau=tau)).max())

    assert radius(lam_max * (1 - 1e-6)) < 1.0
    assert radius(lam_max * (1 + 1e-6)) > 1.0
    assert radius(lam_max) == pytest.approx(1.0, abs=1e-6)
    # every gain below λ_max is stable (coarse scan of python-control's poles)
    for gain in np.linspace(0.01, lam_max * 0.999, 15):
        assert radius(float(gain)) < 1.0
    # the scan/bisection method agrees with the closed form
    assert an.max_stable_gain(delta, method="numeric") == pytest.approx(lam_max, rel=1e-7)


@pytest.mark.parametrize("delta", [0.0, 0.1, 0.2, 0.3, 0.6, 0.95])
def test_closed_form_max_gain_against_brute_force_roots(delta: float) -> None:
    gains = np.arange(1, 6001) * 1e-3  # λ grid, step 0.001
    a1, a0 = -(1 - gains + gains * delta), gains * delta  # z² + a1 z + a0, roots by the quadratic formula
    disc = np.sqrt((a1**2 - 4 * a0).astype(complex))
    stable = np.maximum(np.abs(-a1 + disc), np.abs(-a1 - disc)) / 2 < 1.0
    largest_stable = gains[np.flatnonzero(~stable)[0] - 1]
    assert stable[: np.flatnonzero(~stable)[0]].all()
    assert abs(largest_stable - an.max_stable_gain(delta)) <= 1e-3


@pytest.mark.parametrize(("delta", "expect_real_at_minus_one"), [(0.1, True), (0.2, True), (0.4, False), (0.8, False)])
def test_which_jury_condition_is_active(delta: float, expect_real_at_minus_one: bool) -> None:
    poles = an.loop_poles(an.max_stable_gain(delta), DT, tau=delta * DT)
    if expect_real_at_minus_one:
        assert np.min(np.abs(poles - (-1.0))) < 1e-9
    else:
        assert np.all(np.abs(poles.imag) > 1e-3)
        np.testing.assert_allclose(np.abs(poles), 1.0, atol=1e-12)


def test_closed_form_values() -> None:
    assert an.max_stable_gain(0.0) == 2.0
    assert an.max_stable_gain(0.25) == 4.0
    assert an.max_stable_gain(0.5) == 2.0
    assert an.max_stable_gain(0.125) == pytest.approx(2.0 / 0.75)


def test_stable_gain_table() -> None:
    delta, gain = an.stable_gain_table(num=40)
    assert delta.shape == gain.shape == (40,)
    assert delta[0] == 0.0 and delta[-1] < 1.0
    np.testing.assert_allclose(gain, [an.max_stable_gain(d) for d in delta])
    assert gain.max() == 4.0 and delta[np.argmax(gain)] == 0.25
    assert np.all(np.diff(gain[delta <= 0.25]) > 0) and np.all(np.diff(gain[delta >= 0.25]) < 0)
    _, g2 = an.stable_gain_table([0.0, 0.3], method="numeric")
    np.testing.assert_allclose(g2, [2.0, 1 / 0.3], rtol=1e-9)


# ----------------------------------------------------------------------------- model


@pytest.mark.parametrize("gain", [0.3, 1.0, 1.7, 2.5])  # 2.5: unstable, compared relatively
def test_delta_zero_is_first_order_and_matches_recursion(gain: float) -> None:
    sys = an.loop_system(gain, DT)
    assert sys.nstates == 1 and sys.dt == DT
    np.testing.assert_allclose(sys.A, [[1.0 - gain]])
    rng = np.random.default_rng(0)
    w = rng.normal(size=60)
    e = an.predicted_tracking_error(w, gain, DT).e
    # e_{k+1} = (1 − λ) e_k + w_{k+1}, written independently of hand_recursion
    expected = np.empty_like(w)
    expected[0] = w[0]
    for k in range(len(w) - 1):
        expected[k + 1] = (1.0 - gain) * expected[k] + w[k + 1]
    scale = max(1.0, float(np.abs(expected).max()))
    np.testing.assert_allclose(e, expected, rtol=0, atol=1e-12 * scale)


@pytest.mark.parametrize("gain", [0.5, 1.0, 1.8])
@pytest.mark.parametrize("delta", [0.0, 0.1, 0.25, 0.6])
def test_forced_response_piecewise_constant_matches_recursion(gain: float, delta: float) -> None:
    w = piecewise_constant_w()
    pred = an.predicted_tracking_error(w, gain, DT, tau=delta * DT)
    np.testing.assert_allclose(pred.e, hand_recursion(w, gain, delta), rtol=0, atol=1e-12)
    np.testing.assert_allclose(pred.t, DT * np.arange(len(w)))


def test_tiny_delay_is_close_to_delta_zero() -> None:
    w = piecewise_constant_w()
    e0 = an.predicted_tracking_error(w, 1.0, DT).e
    e1 = an.predicted_tracking_error(w, 1.0, DT, tau=1e-9 * DT).e
    np.testing.assert_allclose(e1, e0, atol=1e-7)


def test_two_dimensional_motion_is_per_column() -> None:
    w = piecewise_constant_w()
    both = np.c_[w, -2.0 * w, np.zeros_like(w)]
    e = an.predicted_tracking_error(both, 0.8, DT, tau=0.3 * DT).e
    assert e.shape == both.shape
    for j in range(3):
        np.testing.assert_allclose(e[:, j], hand_recursion(both[:, j], 0.8, 0.3), atol=1e-12)


def test_single_period() -> None:
    pred = an.predicted_tracking_error([2.5], 0.5, DT, tau=0.01)
    np.testing.assert_array_equal(pred.e, [2.5])


def test_unit_gain_no_delay_error_equals_motion() -> None:
    """The 'rectangular' error: with λ = 1, δ = 0 the loop is deadbeat and e_k = w_k."""
    w = piecewise_constant_w()
    np.testing.assert_allclose(an.predicted_tracking_error(w, 1.0, DT).e, w, atol=1e-12)


def test_transfer_function_matches_state_space() -> None:
    for gain, delta in [(1.0, 0.0), (0.7, 0.2), (1.3, 0.6)]:
        tf = an.loop_system(gain, DT, tau=delta * DT, form="tf")
        from_ss = control.ss2tf(an.loop_system(gain, DT, tau=delta * DT))
        num_ss, den_ss = from_ss.num[0][0], from_ss.den[0][0]
        n = len(tf.den[0][0])
        np.testing.assert_allclose(den_ss[-n:], tf.den[0][0], atol=1e-12)
        np.testing.assert_allclose(num_ss[-n:], tf.num[0][0], atol=1e-12)
        np.testing.assert_allclose(tf.den[0][0], an.characteristic_polynomial(gain, DT, tau=delta * DT))
        assert tf.dt == DT


# ----------------------------------------------------------------------------- steady state


@pytest.mark.parametrize("gain", [0.2, 1.0, 1.5])
@pytest.mark.parametrize("delta", [0.0, 0.2, 0.5])
def test_dc_gain_is_inverse_gain(gain: float, delta: float) -> None:
    tau = delta * DT
    assert float(control.dcgain(an.loop_system(gain, DT, tau=tau))) == pytest.approx(1.0 / gain, rel=1e-12)
    assert float(control.dcgain(an.loop_system(gain, DT, tau=tau, form="tf"))) == pytest.approx(1.0 / gain, rel=1e-12)
    # a long constant motion settles to w/λ
    w = np.full(400, 3.0)
    pred = an.predicted_tracking_error(w, gain, DT, tau=tau)
    assert pred.e[-1] == pytest.approx(3.0 / gain, rel=1e-9)
    np.testing.assert_allclose(pred.e_ss, 3.0 / gain)


def test_steady_state_error_units_and_instability() -> None:
    assert an.steady_state_error(50.0, 0.5, DT) == pytest.approx(50.0 * DT / 0.5)
    assert an.steady_state_error(2.0, 0.5, DT, units="px/period") == pytest.approx(4.0)
    np.testing.assert_allclose(an.steady_state_error([1.0, -2.0], 2.0, DT, units="px/period"), [np.nan, np.nan])
    # λ = 3 is unstable without delay but stable with δ = 0.25
    assert np.isnan(an.steady_state_error(1.0, 3.0, DT, units="px/period"))
    assert an.steady_state_error(1.0, 3.0, DT, tau=0.25 * DT, units="px/period") == pytest.approx(1 / 3)
    assert np.isnan(an.predicted_tracking_error([1.0, 1.0], 3.0, DT).e_ss).all()


# ----------------------------------------------------------------------------- segments


def test_constant_velocity_segments() -> None:
    rng = np.random.default_rng(1)
    d = np.concatenate([np.full(10, -1.2), np.zeros(5), np.full(8, 0.9)]) + rng.uniform(-1e-8, 1e-8, 23)
    seg = an.constant_velocity_segments(d)
    np.testing.assert_array_equal(seg.start, [0, 10, 15])
    np.testing.assert_array_equal(seg.stop, [10, 15, 23])
    np.testing.assert_allclose(seg.displacement, [-1.2, 0.0, 0.9], atol=1e-8)
    # a slow drift is split once it leaves the tolerance of the run's first value
    ramp = np.linspace(0.0, 1.0, 11)
    seg = an.constant_velocity_segments(ramp, atol=0.25)
    assert (seg.stop - seg.start).max() <= 3
    assert seg.start[0] == 0 and seg.stop[-1] == 11 and np.all(seg.start[1:] == seg.stop[:-1])


def test_constant_velocity_segments_2d_and_min_length() -> None:
    d = np.zeros((12, 2))
    d[4:, 0] = 1.0
    d[6, 1] = 5.0  # a one-step glitch in the second coordinate
    seg = an.constant_velocity_segments(d, min_length=2)
    np.testing.assert_array_equal(seg.start, [0, 4, 7])
    np.testing.assert_array_equal(seg.stop, [4, 6, 12])
    np.testing.assert_allclose(seg.displacement, [[0.0, 0.0], [1.0, 0.0], [1.0, 0.0]])
    empty = an.constant_velocity_segments(np.zeros((0, 3)))
    assert empty.start.shape == (0,) and empty.displacement.shape == (0, 3)


# ----------------------------------------------------------------------------- errors


@pytest.mark.parametrize(
    ("kwargs", "error"),
    [
        ({"gain": 1.0, "dt": 0.0}, TimingError),
        ({"gain": 1.0, "dt": -0.1}, TimingError),
        ({"gain": 1.0, "dt": DT, "tau": DT}, TimingError),
        ({"gain": 1.0, "dt": DT, "tau": 2 * DT}, TimingError),
        ({"gain": 1.0, "dt": DT, "tau": -1e-3}, TimingError),
        ({"gain": 0.0, "dt": DT}, RangeError),
        ({"gain": -1.0, "dt": DT}, RangeError),
        ({"gain": float("nan"), "dt": DT}, NonFiniteError),
        ({"gain": 1.0, "dt": float("nan")}, NonFiniteError),
        ({"gain": 1.0, "dt": DT, "tau": float("inf")}, NonFiniteError),
        ({"gain": 1.0, "dt": DT, "form": "zpk"}, RangeError),
    ],
)
def test_loop_system_bad_arguments(kwargs: dict, error: type[Exception]) -> None:
    with pytest.raises(error) as info:
        an.loop_system(**kwargs)
    assert isinstance(info.value, QpservoError) and isinstance(info.value, ValueError)


def test_other_bad_arguments() -> None:
    with pytest.raises(TimingError):
        an.max_stable_gain(1.0)
    with pytest.raises(TimingError):
        an.max_stable_gain(-0.1)
    with pytest.raises(NonFiniteError):
        an.max_stable_gain(float("nan"))
    with pytest.raises(TimingError):
        an.delay_fraction(DT, tau=DT)
    with pytest.raises(NonFiniteError):
        an.predicted_tracking_error([0.0, np.nan], 1.0, DT)
    with pytest.raises(ShapeError):
        an.predicted_tracking_error(np.zeros((2, 2, 2)), 1.0, DT)
    with pytest.raises(ShapeError):
        an.predicted_tracking_error([], 1.0, DT)
    with pytest.raises(TimingError):
        an.predicted_tracking_error([1.0], 1.0, DT, tau=DT)
    with pytest.raises(RangeError):
        an.predicted_tracking_error([1.0], 0.0, DT)
    with pytest.raises(NonFiniteError):
        an.steady_state_error([1.0, np.inf], 1.0, DT)
    with pytest.raises(NonFiniteError):
        an.constant_velocity_segments([0.0, np.nan])
    with pytest.raises(RangeError):
        an.constant_velocity_segments([0.0, 1.0], atol=-1.0)
    with pytest.raises(RangeError):
        an.constant_velocity_segments([0.0, 1.0], min_length=0)
    with pytest.raises(RangeError):
        an.stable_gain_table(num=0)


# ----------------------------------------------------------------------------- feed-forward

ESTIMATORS = ["finite_difference", "kalman"]


def make_estimator(name: str, jump: float = 50.0) -> FiniteDifference | ConstantVelocityKalman:
    return FiniteDifference(jump=jump) if name == "finite_difference" else ConstantVelocityKalman(jump=jump)


def scalar_servo_loop(estimator: object, gain: float, delta: float, w: np.ndarray) -> np.ndarray:
    """One pixel coordinate servoed as `ImageServo` does, with the real estimator object.

    The pixel ``s`` (target 0, so ``e = −s``) moves by the marker's ``−w`` and by the part of the
    commands executed in the period, ``(1 − δ) dU_{k−1} + δ dU_{k−2}``; the servo commands
    ``dU = λe − ŝ`` and tells the estimate that its last step moved the pixel by the whole ``dU``.
    """
    s = np.zeros((1, 2))
    u1 = u2 = 0.0
    explained = None
    e = np.empty(len(w))
    for k in range(len(w)):
        s = s - w[k] + (1.0 - delta) * u1 + delta * u2
        e[k] = -s[0, 0]
        estimator.update(s.copy(), explained)  # type: ignore[attr-defined]
        predicted = estimator.predict()  # type: ignore[attr-defined]
        u = gain * e[k] - (0.0 if predicted is None else predicted[0, 0])
        explained = np.full((1, 2), u)
        u2, u1 = u1, u
    return e


def ramp_w(n: int = 400, start_error: float = 3.0, w0: float = 0.5, a: float = 0.02) -> np.ndarray:
    """An initial error, then a motion ramping at ``a`` px/period² (constant image acceleration)."""
    return np.concatenate([[start_error], w0 + a * np.arange(1, n)])


def test_kalman_gains_are_the_filters_own() -> None:
    """Closed form = python-control's Riccati solution = what ConstantVelocityKalman converges to."""
    for q, r in [(1.0, 0.5), (0.1, 2.0), (5.0, 0.5)]:
        closed = an.kalman_gains(q, r)
        np.testing.assert_allclose(closed, an.kalman_gains(q, r, method="riccati"), rtol=1e-9)
        kf = ConstantVelocityKalman(process_noise=q, measurement_noise=r)
        kf.update(np.zeros((1, 2)), None)
        for _ in range(300):
            kf.update(np.zeros((1, 2)), np.zeros((1, 2)))
        p00, p01, p11 = kf._P  # the filter's posterior covariance; its next gain from the prior
        q00, q01, _ = kf._Q
        prior00, prior01 = p00 + 2 * p01 + p11 + q00, p01 + p11 + q01
        np.testing.assert_allclose(closed, [prior00 / (prior00 + r * r), prior01 / (prior00 + r * r)], rtol=1e-9)
        assert closed.beta**2 / (1.0 - closed.alpha) == pytest.approx((q / r) ** 2)
    assert an.estimator_gains("finite_difference") == (1.0, 1.0) == an.estimator_gains(FiniteDifference())
    assert an.estimator_gains("kalman") == an.kalman_gains(1.0, 0.5)
    kf = ConstantVelocityKalman(process_noise=3.0, measurement_noise=0.7)
    assert an.estimator_gains(kf) == an.kalman_gains(3.0, 0.7)


@pytest.mark.parametrize("name", ESTIMATORS)
@pytest.mark.parametrize(("gain", "delta"), [(1.0, 0.0), (0.5, 0.2), (0.8, 0.3), (0.4, 0.6)])
def test_prediction_is_the_real_estimator_in_the_loop(name: str, gain: float, delta: float) -> None:
    """predicted_feedforward_error = the servo's arithmetic with the estimator objects themselves."""
    w = ramp_w()
    e = scalar_servo_loop(make_estimator(name), gain, delta, w)
    pred = an.predicted_feedforward_error(w, gain, DT, tau=delta * DT, estimator=name)
    np.testing.assert_allclose(pred.e, e, rtol=0, atol=1e-9)
    # the steady ramp error (α/β)·a/λ, reached by both
    e_ss = an.feedforward_steady_state_error(0.02, gain, DT, tau=delta * DT, estimator=name, units="px/period²")
    assert e[-1] == pytest.approx(float(e_ss), rel=1e-4)
    np.testing.assert_allclose(pred.e_ss[2:], e_ss)  # w[1] − w[0] includes the start error


@pytest.mark.parametrize("name", ESTIMATORS)
def test_ramp_error_formula(name: str) -> None:
    alpha, beta = an.estimator_gains(name)
    for gain, delta in [(1.0, 0.0), (0.3, 0.1), (0.7, 0.25)]:
        e_ss = an.feedforward_steady_state_error(
            [0.1, -0.2], gain, DT, tau=delta * DT, estimator=name, units="px/period²"
        )
        np.testing.assert_allclose(e_ss, np.array([0.1, -0.2]) * alpha / (beta * gain), rtol=1e-12)
    # px/s²: a = acceleration·ΔT²
    per_s = an.feedforward_steady_state_error(100.0, 1.0, DT, estimator=name)
    assert per_s == pytest.approx(100.0 * DT**2 * alpha / beta)
    # no steady state in an unstable loop
    assert np.isnan(an.feedforward_steady_state_error(1.0, 2.5, DT, estimator=name, units="px/period²"))
    assert np.isnan(an.predicted_feedforward_error(ramp_w(5), 2.5, DT, estimator=name).e_ss).all()
    if name == "finite_difference":
        assert an.feedforward_steady_state_error(1.0, 1.0, DT, estimator=name, units="px/period²") == 1.0


@pytest.mark.parametrize("name", ESTIMATORS)
@pytest.mark.parametrize("delta", [0.0, 0.15, 0.4])
def test_feedforward_system_agrees_with_python_control(name: str, delta: float) -> None:
    gain, tau = 0.6, delta * DT
    ss = an.feedforward_loop_system(gain, DT, tau=tau, estimator=name)
    tf = an.feedforward_loop_system(gain, DT, tau=tau, estimator=name, form="tf")
    assert ss.nstates == 5 and ss.dt == tf.dt == DT
    chi = an.feedforward_characteristic_polynomial(gain, DT, tau=tau, estimator=name)
    np.testing.assert_allclose(tf.den[0][0], chi)
    # the state matrix's eigenvalues: the roots of χ and j poles at 0
    eig = np.linalg.eigvals(ss.A)
    roots = np.roots(chi)
    extra = np.sort_complex(eig[np.argsort(np.abs(eig))][: 5 - roots.size])
    np.testing.assert_allclose(np.abs(extra), 0.0, atol=1e-6)
    np.testing.assert_allclose(np.sort(np.abs(eig))[5 - roots.size :], np.sort(np.abs(roots)), atol=1e-7)
    np.testing.assert_allclose(
        np.abs(an.feedforward_loop_poles(gain, DT, tau=tau, estimator=name)), -np.sort(-np.abs(roots)), atol=1e-9
    )
    # same transfer: frequency responses agree, and H(1) = 0 (a constant motion leaves no error)
    for z in [np.exp(0.3j), np.exp(2.0j), -0.5 + 0.1j]:
        assert complex(ss(z)) == pytest.approx(complex(tf(z)), abs=1e-9)
    assert abs(float(np.real(control.dcgain(ss)))) < 1e-9
    # forced response (warm filter, from rest) of a ramp without start error settles at (α/β)·a/λ
    w = 0.01 * np.arange(300.0)
    out = control.forced_response(ss, timepts=DT * np.arange(300), inputs=w).outputs
    e_ss = an.feedforward_steady_state_error(0.01, gain, DT, tau=tau, estimator=name, units="px/period²")
    assert float(np.ravel(out)[-1]) == pytest.approx(float(e_ss), rel=1e-6)
    # ... and equals the loop written out with constant gains
    alpha, beta = an.estimator_gains(name)
    e_prev = u1 = u2 = r = v = 0.0
    hand = []
    for wk in w:
        e_k = e_prev - (1 - delta) * u1 - delta * u2 + wk
        nu = wk + delta * (u1 - u2) - r - v
        r, v = -(1 - alpha) * nu, v + beta * nu
        hand.append(e_k)
        e_prev, u2, u1 = e_k, u1, gain * e_k + v
    np.testing.assert_allclose(np.ravel(out), hand, atol=1e-9)


def test_estimator_system() -> None:
    g = an.estimator_system(DT, estimator="kalman")
    assert float(np.real(control.dcgain(g))) == pytest.approx(1.0)
    fd = an.estimator_system(DT, estimator="finite_difference")
    assert complex(fd(np.exp(0.7j))) == pytest.approx(1.0)


def brute_force_max_gain(name: str, delta: float, step: float = 1e-3) -> float:
    """The last gain of a grid before the first whose χ has a root on or outside the unit circle."""
    for gain in np.arange(1, 10001) * step:
        chi = an.feedforward_characteristic_polynomial(gain, DT, tau=delta * DT, estimator=name)
        if np.abs(np.roots(chi)).max() >= 1.0:
            return float(gain - step)
    return float("inf")


@pytest.mark.parametrize("name", ESTIMATORS)
@pytest.mark.parametrize("delta", [0.0, 0.05, 0.135, 0.3, 0.6, 0.9])
def test_feedforward_max_stable_gain(name: str, delta: float) -> None:
    lam_max = an.feedforward_max_stable_gain(delta, estimator=name)
    tau = delta * DT

    def radius(gain: float) -> float:
        return float(np.abs(an.feedforward_loop_poles(gain, DT, tau=tau, estimator=name)).max())

    assert radius(lam_max * (1 - 1e-6)) < 1.0 < radius(lam_max * (1 + 1e-6))
    for gain in np.linspace(0.01, lam_max * 0.999, 12):
        assert radius(float(gain)) < 1.0
    if delta in (0.05, 0.3, 0.9):
        step = lam_max / 500
        assert lam_max - 2 * step <= brute_force_max_gain(name, delta, step=step) <= lam_max


def test_feedforward_max_stable_gain_closed_form() -> None:
    fd = "finite_difference"
    assert an.feedforward_max_stable_gain(0.0, estimator=fd) == 2.0
    assert an.feedforward_max_stable_gain(0.0, estimator="kalman") == 2.0
    assert an.feedforward_max_stable_gain(0.1, estimator=fd) == pytest.approx(2.4 / 0.8)
    assert an.feedforward_max_stable_gain(0.5, estimator=fd) == pytest.approx(0.5 / 0.75)
    # λ = 1 is marginal at δ = (3 − √5)/2
    assert an.feedforward_max_stable_gain((3 - 5**0.5) / 2, estimator=fd) == pytest.approx(1.0)
    # a fast filter (α/β < 1) has no stable gain once δ >= α/β
    fast = ConstantVelocityKalman(process_noise=5.0, measurement_noise=0.5)
    alpha, beta = an.estimator_gains(fast)
    assert alpha / beta < 0.7
    assert an.feedforward_max_stable_gain(0.95 * alpha / beta, estimator=fast) > 0.0
    assert an.feedforward_max_stable_gain(1.05 * alpha / beta, estimator=fast) == 0.0
    assert np.abs(an.feedforward_loop_poles(1e-3, DT, tau=1.05 * alpha / beta * DT, estimator=fast)).max() > 1.0
    _, with_ff = an.feedforward_stable_gain_table([0.0, 0.2, 0.5], estimator=fd)
    np.testing.assert_allclose(with_ff, [2.0, 0.8 / 0.36, 0.5 / 0.75])
    assert an.feedforward_stable_gain_table(num=4, estimator="kalman")[0].tolist() == [0.0, 0.25, 0.5, 0.75]


def test_feedforward_bad_arguments() -> None:
    cases = [
        (lambda: an.estimator_gains("alpha-beta"), RangeError, "estimator"),  # type: ignore[arg-type]
        (lambda: an.estimator_gains(object()), RangeError, "estimator"),  # type: ignore[arg-type]
        (lambda: an.kalman_gains(-1.0), RangeError, "process_noise"),
        (lambda: an.kalman_gains(1.0, 0.0), RangeError, "measurement_noise"),
        (lambda: an.kalman_gains(float("nan")), NonFiniteError, "process_noise"),
        (lambda: an.kalman_gains(method="exact"), RangeError, "method"),  # type: ignore[arg-type]
        (lambda: an.feedforward_loop_system(0.0, DT), RangeError, "gain"),
        (lambda: an.feedforward_loop_system(1.0, DT, tau=DT), TimingError, "dt"),
        (lambda: an.feedforward_loop_system(1.0, DT, form="zpk"), RangeError, "form"),  # type: ignore[arg-type]
        (lambda: an.feedforward_max_stable_gain(1.0), TimingError, "delta"),
        (lambda: an.feedforward_max_stable_gain(0.1, tol=0.0), RangeError, "tol"),
        (lambda: an.feedforward_stable_gain_table(num=0), RangeError, "num"),
        (lambda: an.feedforward_steady_state_error(1.0, 1.0, DT, units="px"), RangeError, "units"),  # type: ignore[arg-type]
        (lambda: an.feedforward_steady_state_error([np.inf], 1.0, DT), NonFiniteError, "image_acceleration"),
        (lambda: an.predicted_feedforward_error([], 1.0, DT), ShapeError, "w"),
        (lambda: an.predicted_feedforward_error(np.zeros((2, 2, 2)), 1.0, DT), ShapeError, "w"),
        (lambda: an.predicted_feedforward_error([1.0, np.nan], 1.0, DT), NonFiniteError, "w"),
        (lambda: an.predicted_feedforward_error([1.0], 1.0, DT, estimator="kf"), RangeError, "estimator"),  # type: ignore[arg-type]
    ]
    for call, error, name in cases:
        with pytest.raises(error, match=rf"^{name}\b"):
            call()


@pytest.mark.parametrize("index", [1e-300, 1e-6, 2.0, 1e3, 1e7, 3e8, 1e9, 1e160])
def test_kalman_gains_keep_their_digits_at_any_tracking_index(index: float) -> None:
    """The textbook formulas cancel catastrophically for large q/r (α = 1.002 at Λ = 1e7, NaN at 1e160):
    the gains stay in α ∈ (0, 1], β ∈ (0, 2] and keep β²/(1 − α) = Λ² where 1 − α is resolved."""
    alpha, beta = an.kalman_gains(index, 1.0)
    assert 0.0 < alpha <= 1.0 and 0.0 < beta <= 2.0
    if 1e-6 <= index <= 1e4:
        assert beta * beta / (1.0 - alpha) == pytest.approx(index * index, rel=1e-9)
    if 1e-3 <= index <= 1e3:
        ref = an.kalman_gains(index, 1.0, method="riccati")
        assert (alpha, beta) == pytest.approx(tuple(ref), rel=1e-7)


def test_a_large_process_noise_keeps_the_feedforward_analysis_right() -> None:
    fast = ConstantVelocityKalman(process_noise=1e6)  # the largest accepted noise: the gains → (1, 2)
    limit = an.feedforward_max_stable_gain(0.1, estimator=fast)
    assert limit == pytest.approx(
        an.feedforward_max_stable_gain(0.1, estimator=ConstantVelocityKalman(process_noise=1e4)), rel=1e-3
    )


def test_a_bisection_tolerance_below_an_ulp_still_ends_and_none_is_refused() -> None:
    assert an.max_stable_gain(0.3, method="numeric", tol=1e-300) == pytest.approx(an.max_stable_gain(0.3), rel=1e-12)
    assert an.feedforward_max_stable_gain(0.3, tol=1e-300) == pytest.approx(
        an.feedforward_max_stable_gain(0.3), rel=1e-9
    )
    for tol in (0.0, -1.0):
        with pytest.raises(RangeError, match="tol"):
            an.max_stable_gain(0.3, method="numeric", tol=tol)
        with pytest.raises(RangeError, match="tol"):
            an.feedforward_max_stable_gain(0.3, tol=tol)


def test_ragged_and_non_whole_inputs_are_named() -> None:
    ragged = [[1.0], [1.0, 2.0]]
    with pytest.raises(ShapeError, match="displacement"):
        an.constant_velocity_segments(ragged)
    with pytest.raises(ShapeError, match="w"):
        an.predicted_tracking_error(ragged, 1.0, 0.0)
    for bad in (float("nan"), float("inf"), None, True):
        with pytest.raises(RangeError, match="min_length"):
            an.constant_velocity_segments([0.0, 1.0], min_length=bad)
        with pytest.raises(RangeError, match="num"):
            an.stable_gain_table(num=bad)
    with pytest.raises(NonFiniteError, match="dt"):
        an.feedforward_steady_state_error(1.0, 1.0, 4e299)


def test_the_ramp_error_of_a_constant_motion_is_zero_from_the_start() -> None:
    # w[0] is an initial error, not a motion: the first change of motion is w[2] − w[1] (it read
    # w[1] − w[0] and gave −18 px at k = 1 for a 10 px initial error and a constant 1 px/period).
    w = np.r_[10.0, np.ones(5)]
    for estimator in ("finite_difference", "kalman"):
        pred = an.predicted_feedforward_error(w, 0.5, 1.0, estimator=estimator)
        np.testing.assert_array_equal(pred.e_ss, np.zeros(6))


@pytest.mark.parametrize("w", [np.zeros((2, 2, 2)), 3.0])
def test_a_motion_of_the_wrong_dimensions_says_which_are_allowed(w) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ShapeError, match=r"^w: expected \(N,\) or \(N, m\)"):
        an.predicted_tracking_error(w, 1.0, 1.0)


@pytest.mark.parametrize(
    "call",
    [
        lambda: an.steady_state_error(1e308, 1.0, 10.0),  # px/s × 10 s
        lambda: an.steady_state_error(1.0, 1e-320, 1.0, units="px/period"),
        lambda: an.feedforward_steady_state_error(1.0, 1e-320, 1.0, units="px/period²"),
    ],
    ids=["speed per period", "error, steady", "error, ramp"],
)
def test_a_figure_beyond_float_range_is_a_named_error_not_inf(call) -> None:  # type: ignore[no-untyped-def]
    # It returned inf with a RuntimeWarning (an error under this suite's warning filter).
    with pytest.raises(NonFiniteError, match=r"^(image_speed|image_acceleration)(, gain)?: "):
        call()


def test_kalman_gains_of_a_vanishing_noise_ratio_are_refused() -> None:
    # q/r = 1e-600 underflows to 0: α = β = 0, a filter that never corrects its estimate.
    with pytest.raises(RangeError, match="process_noise, measurement_noise"):
        an.kalman_gains(1e-300, 1e300)
    with pytest.raises(RangeError, match="process_noise, measurement_noise"):
        an.kalman_gains(1e-300, 1e300, method="riccati")
    alpha, beta = an.kalman_gains(1e-150, 1e150)  # q/r = 1e-300, still a (very slow) filter
    assert 0.0 < beta < alpha < 1e-100


def test_a_zero_motion_has_zero_error_at_any_stable_gain() -> None:
    # 0 × an infinite ramp factor (a gain of 1e-320) is 0 here, not NaN with a RuntimeWarning.
    assert an.feedforward_steady_state_error(0.0, 1e-320, 1.0, units="px/period²") == 0.0
    assert an.steady_state_error(0.0, 1e-320, 1.0, units="px/period") == 0.0
    np.testing.assert_array_equal(an.predicted_feedforward_error(np.r_[10.0, np.ones(5)], 1e-320, 1.0).e_ss, 0.0)
