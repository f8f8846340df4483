"""Effect sizes, intervals and power against textbook values, scipy and statsmodels."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy import stats

from aerohaptix.study.effects import (
    cohens_dz,
    min_detectable_dz,
    paired_contrast,
    paired_power,
    t_interval,
    wilson_interval,
)


@pytest.mark.parametrize(("k", "n", "low", "high"), [
    # Newcombe (1998), Statistics in Medicine 17:857, Table I, method 3 (Wilson score, no continuity correction)
    (81, 263, 0.2553, 0.3662),
    (15, 148, 0.0624, 0.1605),
    (0, 20, 0.0, 0.1611),
    (1, 29, 0.0061, 0.1718),
])
def test_wilson_matches_newcombe(k, n, low, high):
    lo, hi = wilson_interval(k, n)
    assert lo == pytest.approx(low, abs=5e-5) and hi == pytest.approx(high, abs=5e-5)


def test_wilson_matches_statsmodels_and_works_on_arrays():
    from statsmodels.stats.proportion import proportion_confint

    k = np.array([0, 1, 5, 9, 10, 37])
    n = np.array([10, 10, 10, 10, 10, 50])
    lo, hi = wilson_interval(k, n)
    ref_lo, ref_hi = proportion_confint(k, n, alpha=0.05, method="wilson")
    np.testing.assert_allclose(lo, ref_lo, atol=1e-12)
    np.testing.assert_allclose(hi, ref_hi, atol=1e-12)
    lo90, hi90 = wilson_interval(7, 20, confidence=0.90)
    assert (lo90, hi90) == pytest.approx(proportion_confint(7, 20, alpha=0.10, method="wilson"))
    assert all(math.isnan(x) for x in wilson_interval(0, 0))
    with pytest.raises(ValueError, match="0 <= k <= n"):
        wilson_interval(11, 10)


@given(st.integers(1, 2000).flatmap(lambda n: st.tuples(st.integers(0, n), st.just(n))))
def test_wilson_bounds_lie_in_0_1_and_contain_the_proportion(kn):
    k, n = kn
    lo, hi = wilson_interval(k, n)
    assert 0.0 <= lo <= k / n <= hi <= 1.0
    assert hi > lo  # never empty, also at k = 0 and k = n


def test_dz_of_lakens_2013_example():
    """Lakens (2013), Frontiers in Psychology 4:863: two movies rated by 10 people, t(9) = 4.74, dz = 1.50."""
    movie1 = np.array([9, 7, 8, 9, 8, 9, 9, 10, 9, 9])
    movie2 = np.array([9, 6, 7, 8, 7, 9, 8, 8, 8, 7])
    assert cohens_dz(movie1 - movie2) == pytest.approx(1.50, abs=0.005)
    t = stats.ttest_rel(movie1, movie2).statistic
    assert t == pytest.approx(4.74, abs=0.005)
    assert cohens_dz(movie1 - movie2) == pytest.approx(t / math.sqrt(10))


@settings(max_examples=50)
@given(st.lists(st.floats(-100, 100, allow_nan=False), min_size=3, max_size=40))
def test_dz_is_t_over_root_n(d):
    d = np.asarray(d)
    if d.std(ddof=1) < 1e-6:
        return
    t = stats.ttest_1samp(d, 0.0).statistic
    assert cohens_dz(d) == pytest.approx(t / math.sqrt(len(d)), rel=1e-9, abs=1e-12)


def test_dz_edge_cases():
    assert math.isnan(cohens_dz([1.0]))
    assert math.isnan(cohens_dz([0.0, 0.0, 0.0]))
    assert cohens_dz([2.0, 2.0, 2.0]) == math.inf  # a constant non-zero difference is no small effect
    assert math.isnan(cohens_dz([1.0, np.nan, 2.0]))


@settings(max_examples=50)
@given(st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=2, max_size=30),
       st.sampled_from([0.8, 0.9, 0.95, 0.99]))
def test_t_interval_is_scipys_and_contains_the_mean(x, conf):
    x = np.asarray(x)
    m, lo, hi = t_interval(x, confidence=conf)
    assert lo <= m <= hi
    if x.std(ddof=1) > 0:
        ref = stats.t.interval(conf, len(x) - 1, loc=x.mean(), scale=stats.sem(x))
        assert (lo, hi) == pytest.approx(ref, rel=1e-9, abs=1e-9)


def test_t_interval_leaves_out_non_finite_values_and_needs_two():
    m, lo, hi = t_interval([1.0, np.nan, 3.0, np.inf])
    assert m == 2.0 and (lo, hi) == pytest.approx(stats.t.interval(0.95, 1, loc=2.0, scale=1.0))
    m, lo, hi = t_interval([4.0])
    assert m == 4.0 and math.isnan(lo) and math.isnan(hi)


def test_paired_contrast_is_the_paired_t_test():
    rng = np.random.default_rng(3)
    base = rng.normal(2.0, 1.0, 12)
    varied = base + rng.normal(0.5, 0.3, 12)
    c = paired_contrast(varied, base)
    ref = stats.ttest_rel(varied, base)
    assert c.t == pytest.approx(ref.statistic) and c.p == pytest.approx(ref.pvalue)
    assert c.n == 12 and c.ci_low < c.mean_diff < c.ci_high
    assert (c.ci_low, c.ci_high) == pytest.approx(tuple(ref.confidence_interval(0.95)))
    with pytest.raises(ValueError, match="as many"):
        paired_contrast([1.0, 2.0], [1.0])


def test_paired_power_matches_gpower_and_statsmodels():
    from statsmodels.stats.power import TTestPower

    # G*Power 3.1, "Means: difference between two dependent means (matched pairs)", two tails,
    # dz = 0.5, alpha = .05, power .80: total sample size 34, actual power 0.8078
    assert paired_power(0.5, 34) == pytest.approx(0.8078, abs=5e-4)
    assert paired_power(0.5, 33) < 0.8 <= paired_power(0.5, 34)
    # statsmodels' one-sided ("larger") power at alpha / 2 is the same quantity
    for dz, n, alpha in ((0.3, 12, 0.05), (1.1, 6, 0.05 / 3), (0.8, 24, 0.01)):
        ref = TTestPower().power(effect_size=dz, nobs=n, alpha=alpha / 2, alternative="larger")
        assert paired_power(dz, n, alpha=alpha) == pytest.approx(ref, rel=1e-6)


def test_min_detectable_dz_inverts_the_power():
    from statsmodels.stats.power import TTestPower

    for n, alpha in ((12, 0.05), (12, 0.05 / 3), (34, 0.05)):
        d = min_detectable_dz(n, alpha=alpha)
        assert paired_power(d, n, alpha=alpha) == pytest.approx(0.8, abs=1e-6)
        ref = TTestPower().solve_power(nobs=n, alpha=alpha / 2, power=0.8, alternative="larger")
        assert d == pytest.approx(ref, rel=1e-4)
    assert min_detectable_dz(34) < 0.5 < min_detectable_dz(33)  # G*Power: dz 0.5 needs 34 pairs
    with pytest.raises(ValueError, match="power"):
        min_detectable_dz(12, power=1.0)
