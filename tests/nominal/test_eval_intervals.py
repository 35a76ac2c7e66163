"""95 % Wilson intervals of closed-loop rates: hand-computed values, properties, and where dcbf eval shows them."""

import math

import pytest
from hypothesis import given, strategies as st

from dcbf.evaluation.closed_loop import EvalResult, markdown_table
from dcbf.evaluation.metrics import Z_95, rate_intervals, wilson_interval

# By hand, n = 10, z = 1.959964 (z^2 = 3.841459): at 0 successes the upper end is z^2 / (n + z^2)
# = 3.841459 / 13.841459; at n successes the lower end is n / (n + z^2) = 10 / 13.841459; at 5 the
# interval is symmetric about 0.5 with half width z / (2 sqrt(n + z^2)) = 1.959964 / (2 * 3.720411).
HAND = {0: (0.0, 0.277533), 5: (0.236593, 0.763407), 10: (0.722467, 1.0)}


@pytest.mark.parametrize("k", sorted(HAND))
def test_wilson_interval_by_hand_at_0_5_10_of_10(k):
    lower, upper = wilson_interval(k, 10)
    assert lower == pytest.approx(HAND[k][0], abs=1e-6)
    assert upper == pytest.approx(HAND[k][1], abs=1e-6)


def test_wilson_interval_z_is_the_95_percent_quantile():
    assert 0.5 * math.erfc(-Z_95 / math.sqrt(2.0)) == pytest.approx(0.975, abs=1e-12)


@given(n=st.integers(1, 500), data=st.data())
def test_wilson_interval_holds_the_rate_and_mirrors(n, data):
    k = data.draw(st.integers(0, n))
    lower, upper = wilson_interval(k, n)
    assert 0.0 <= lower <= k / n <= upper <= 1.0
    mirrored = wilson_interval(n - k, n)
    assert mirrored == pytest.approx((1.0 - upper, 1.0 - lower), abs=1e-12)


def test_wilson_interval_rejects_bad_counts():
    for bad in ((3, 0), (-1, 10), (11, 10), (2.5, 10)):
        with pytest.raises(ValueError):
            wilson_interval(*bad)
    with pytest.raises(ValueError, match="not a count"):
        rate_intervals({"SR": 0.55}, 10)


def test_eval_json_and_table_carry_the_intervals():
    metrics = {"SR": 0.5, "CFR": 1.0, "margin_m": 0.2, "T_s": 30.0, "S": 0.0, "D": 0.0, "TO": 0.5}
    result = EvalResult("lobby", "expert", "teacher", 10, 0, metrics, [])
    ci = result.to_json()["ci95"]
    assert set(ci) == {"SR", "CFR", "S", "D", "TO"}
    assert ci["SR"] == pytest.approx(HAND[5], abs=1e-6) and ci["TO"] == pytest.approx(HAND[5], abs=1e-6)
    assert ci["CFR"] == pytest.approx(HAND[10], abs=1e-6) and ci["D"] == pytest.approx(HAND[0], abs=1e-6)
    row = markdown_table([result]).splitlines()[2]
    assert row == "| lobby | expert | teacher | 10 | 50.0 [23.7, 76.3] | 100.0 [72.2, 100.0] | 0.20 | 30.0 | 0.0 [0.0, 27.8] | 0.0 [0.0, 27.8] | 50.0 [23.7, 76.3] |"


def test_pooled_interval_is_the_interval_of_the_pooled_count():
    from dcbf.evaluation.metrics import pooled_interval

    assert pooled_interval([(0.5, 10), (0.0, 10)]) == wilson_interval(5, 20)
    assert pooled_interval([(1.0, 10)]) == pytest.approx(HAND[10], abs=1e-6)
    with pytest.raises(ValueError, match="not a count"):
        pooled_interval([(0.55, 10)])
