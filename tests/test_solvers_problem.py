"""The step problem's helpers (`qpservo.solvers.problem`): how far a step breaks rows, slack bounds."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from qpservo.errors import RangeError, ShapeError
from qpservo.solvers.problem import LinearInequality, check_constraints, row_excess, slack_upper_bounds

FLOATS = st.floats(-1e6, 1e6)


def test_row_excess_of_a_step() -> None:
    """``max(G dq − h)``, 0 when every row holds or there are none, inf for NaN."""
    G = np.array([[1.0, 0.0], [0.0, 2.0]])
    rows = (LinearInequality(G, np.array([1.0, 1.0])), LinearInequality(np.zeros((0, 2)), np.zeros(0)))
    assert row_excess(rows, np.array([0.5, 0.25])) == 0.0
    assert row_excess(rows, np.array([1.5, 0.25])) == 0.5
    assert row_excess(rows, np.array([0.0, 1.0])) == 1.0
    assert row_excess((), np.array([9.0, 9.0])) == 0.0
    assert row_excess(rows, np.array([np.nan, 0.0])) == np.inf


@settings(max_examples=200, deadline=None)
@given(
    st.integers(1, 7).flatmap(
        lambda n: st.tuples(
            arrays(np.float64, (n,), elements=FLOATS),
            st.lists(
                st.integers(0, 5).flatmap(
                    lambda m: st.tuples(
                        arrays(np.float64, (m, n), elements=FLOATS), arrays(np.float64, (m,), elements=FLOATS)
                    )
                ),
                max_size=3,
            ),
        )
    )
)
def test_row_excess_is_the_largest_row_gap_and_never_negative(case: tuple) -> None:
    """For any step and rows: finite, >= 0, and the numpy ``max(G dq − h, 0)`` over every row."""
    dq, sets = case
    rows = [LinearInequality(G, h) for G, h in sets]
    got = row_excess(rows, dq)
    gaps = [float((G @ dq - h).max()) for G, h in sets if h.shape[0]]
    assert math.isfinite(got) and got >= 0.0
    assert got == max([0.0, *gaps])


@given(st.integers(1, 5), st.integers(0, 4))
def test_row_excess_names_a_misshapen_argument(n: int, m: int) -> None:
    rows = [LinearInequality(np.zeros((m, n + 1)), np.zeros(m))]
    with pytest.raises(ShapeError, match=r"rows\[0\]"):
        row_excess(rows, np.zeros(n))
    with pytest.raises(ShapeError, match="rows"):
        row_excess([LinearInequality(np.zeros((m, n)), np.zeros(m + 1))], np.zeros(n))
    with pytest.raises(ShapeError, match="dq"):
        row_excess(rows, np.zeros((n, 1)))


@given(st.integers(0, 40))
def test_slack_upper_bounds_are_count_infinities(count: int) -> None:
    bounds = slack_upper_bounds(count)
    assert bounds.shape == (count,) and bool(np.isposinf(bounds).all())


@pytest.mark.parametrize("bad", [-1, 1.5, True, "2", None])
def test_slack_upper_bounds_refuse_a_count_that_is_not_a_whole_number(bad: object) -> None:
    with pytest.raises(RangeError, match="count"):
        slack_upper_bounds(bad)  # type: ignore[arg-type]


def test_a_rows_soft_flag_is_a_bool() -> None:
    """A row set with ``soft="no"`` was truthy, so its rows were made soft (a slack could break
    them); now the flag must be a bool, named with the set's index."""
    rows = LinearInequality(np.ones((1, 7)), np.ones(1))
    assert check_constraints([rows], 7)[0].soft is False
    with pytest.raises(ShapeError, match=r"constraints\[1\].soft: expected True or False"):
        check_constraints([rows, rows._replace(soft="no")], 7)  # type: ignore[arg-type]
