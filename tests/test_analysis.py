"""Tests of qpservo.analysis: the linearised discrete-time servo loop."""

from __future__ import annotations

import control
import numpy as np
import pytest

from qpservo import analysis as an
from qpservo.errors import NonFiniteError, QpservoError, RangeError, ShapeError, TimingError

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
