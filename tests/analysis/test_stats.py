"""Wilson score interval: scipy's, closed-form values and its basic properties."""

import math

import pytest
from scipy.stats import binomtest

from quadrecover.analysis.stats import proportion, summary, wilson_interval

Z95 = 1.959963984540054


@pytest.mark.parametrize("confidence", [0.95, 0.9])
def test_wilson_is_scipys_binomtest_interval(confidence):
    for n in (1, 2, 7, 30, 499, 500):
        for k in sorted({0, 1, n // 3, n // 2, n - 1, n}):
            ci = binomtest(k, n).proportion_ci(confidence_level=confidence, method="wilson")
            assert wilson_interval(k, n, confidence) == pytest.approx((ci.low, ci.high), abs=1e-15)


def test_wilson_zero_successes_upper_is_z2_over_n_plus_z2():
    lo, hi = wilson_interval(0, 10)
    assert lo == 0.0
    assert hi == pytest.approx(Z95**2 / (10 + Z95**2), abs=1e-12)  # 0.2775


def test_wilson_all_successes_lower_is_n_over_n_plus_z2():
    lo, hi = wilson_interval(10, 10)
    assert hi == 1.0
    assert lo == pytest.approx(10 / (10 + Z95**2), abs=1e-12)  # 0.7225


def test_wilson_half_is_symmetric_and_matches_tables():
    lo, hi = wilson_interval(5, 10)
    assert lo == pytest.approx(0.2366, abs=1e-4) and hi == pytest.approx(0.7634, abs=1e-4)
    assert lo + hi == pytest.approx(1.0, abs=1e-12)


def test_wilson_85_of_100():
    # centre (p + z²/2n)/(1 + z²/n), half-width z/(1 + z²/n) sqrt(p(1-p)/n + z²/4n²)
    n, p = 100, 0.85
    c = (p + Z95**2 / (2 * n)) / (1 + Z95**2 / n)
    h = Z95 / (1 + Z95**2 / n) * math.sqrt(p * (1 - p) / n + Z95**2 / (4 * n * n))
    assert wilson_interval(85, 100) == pytest.approx((c - h, c + h), abs=1e-12)
    assert wilson_interval(85, 100) == pytest.approx((0.7672, 0.9069), abs=1e-4)


def test_wilson_shrinks_with_n_and_contains_rate():
    widths = []
    for n in (10, 100, 1000):
        lo, hi = wilson_interval(int(0.8 * n), n)
        assert lo < 0.8 < hi
        widths.append(hi - lo)
    assert widths[0] > widths[1] > widths[2]


def test_wilson_rejects_impossible_counts():
    with pytest.raises(ValueError):
        wilson_interval(11, 10)
    assert wilson_interval(0, 0) == (0.0, 1.0)


def test_proportion_against_the_papers_85_percent():
    assert proportion(990, 1000).excludes(0.85) == "above"
    assert proportion(60, 100).excludes(0.85) == "below"
    assert proportion(85, 100).excludes(0.85) == "consistent"


def test_summary_ignores_nan():
    s = summary([1.0, math.nan, 3.0, 2.0])
    assert s["n"] == 3 and s["median"] == 2.0 and s["max"] == 3.0
    assert summary([])["n"] == 0
