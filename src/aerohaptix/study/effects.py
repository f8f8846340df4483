"""Effect sizes and intervals for simulated studies: Cohen's dz, t-intervals over seeds, Wilson, power.

Pure functions of numbers (numpy and scipy only), used by the robustness table
(:mod:`aerohaptix.study.robustness`), the power analysis
(:mod:`aerohaptix.study.power`) and the sensitivity analysis over seeds
(:mod:`aerohaptix.study.sensitivity`):

* :func:`cohens_dz`: the standardised mean of paired differences, mean / SD
  (Cohen 1988; Lakens 2013, eq. 6), equal to t / sqrt(n) of the paired t-test;
* :func:`t_interval`: the mean of independent replicates (one value per seed)
  with its Student-t confidence interval;
* :func:`paired_contrast`: a paired comparison over seeds (common random
  numbers): the mean difference, its t-interval, t and p;
* :func:`wilson_interval`: the Wilson score interval of a proportion k of n
  (Wilson 1927; Newcombe 1998, method 3), never outside [0, 1], sensible at k = 0 or n;
* :func:`paired_power` and :func:`min_detectable_dz`: the power of a two-sided
  paired t-test in the predicted direction from the noncentral t distribution,
  and the smallest dz it detects with a given power.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = ["Contrast", "cohens_dz", "min_detectable_dz", "paired_contrast", "paired_power", "t_interval",
           "wilson_interval"]


def _finite(values: Sequence[float] | np.ndarray) -> np.ndarray:
    x = np.asarray(values, dtype=float).ravel()
    return x[np.isfinite(x)]


def cohens_dz(differences: Sequence[float] | np.ndarray) -> float:
    """Cohen's dz of paired differences: mean / SD (ddof 1); NaN with fewer than 2 or no spread.

    A constant non-zero difference has no finite dz (infinite standardised
    effect); it is returned as +-inf so that it cannot pass for a small effect.
    """
    d = np.asarray(differences, dtype=float).ravel()
    if len(d) < 2 or not np.isfinite(d).all():
        return math.nan
    sd = float(d.std(ddof=1))
    m = float(d.mean())
    if sd == 0:
        return math.nan if m == 0 else math.copysign(math.inf, m)
    return m / sd


def t_interval(values: Sequence[float] | np.ndarray, *, confidence: float = 0.95) -> tuple[float, float, float]:
    """(mean, low, high): the mean of independent replicates and its Student-t interval (df = n - 1).

    Non-finite values are left out; with one value the interval is (NaN, NaN);
    with none, everything is NaN.
    """
    from scipy import stats as st

    x = _finite(values)
    if not len(x):
        return math.nan, math.nan, math.nan
    m = float(x.mean())
    if len(x) < 2:
        return m, math.nan, math.nan
    half = float(st.t.ppf(0.5 + confidence / 2, len(x) - 1) * x.std(ddof=1) / math.sqrt(len(x)))
    return m, m - half, m + half


def wilson_interval(k: int | np.ndarray, n: int | np.ndarray, *, confidence: float = 0.95) -> tuple:
    """The Wilson score interval (low, high) of the proportion k / n; (NaN, NaN) for n = 0.

    Works element-wise on arrays.  Unlike the Wald interval it stays inside
    [0, 1] and is not empty at k = 0 or k = n.
    """
    from scipy import stats as st

    k_arr = np.asarray(k, dtype=float)
    n_arr = np.asarray(n, dtype=float)
    if np.any(k_arr < 0) or np.any(k_arr > n_arr):
        raise ValueError(f"wilson_interval: expected 0 <= k <= n, got k={k!r}, n={n!r}")
    z = float(st.norm.ppf(0.5 + confidence / 2))
    with np.errstate(invalid="ignore", divide="ignore"):
        p = k_arr / n_arr
        denom = 1 + z * z / n_arr
        centre = (p + z * z / (2 * n_arr)) / denom
        half = z * np.sqrt(p * (1 - p) / n_arr + z * z / (4 * n_arr * n_arr)) / denom
        low = np.clip(centre - half, 0.0, 1.0)
        high = np.clip(centre + half, 0.0, 1.0)
    low = np.where(k_arr == 0, 0.0, low)  # exact at the ends (rounding can leave 1e-17)
    high = np.where(k_arr == n_arr, 1.0, high)
    low = np.where(n_arr > 0, low, np.nan)
    high = np.where(n_arr > 0, high, np.nan)
    if low.ndim == 0:
        return float(low), float(high)
    return low, high


@dataclass(frozen=True)
class Contrast:
    """A paired comparison over seeds: mean difference (varied - baseline), its t-interval, t and p."""

    n: int
    mean_diff: float
    ci_low: float
    ci_high: float
    t: float
    p: float


def paired_contrast(varied: Sequence[float], baseline: Sequence[float], *, confidence: float = 0.95) -> Contrast:
    """Paired t over seeds of ``varied - baseline`` (pairs with a non-finite member are left out)."""
    from scipy import stats as st

    a = np.asarray(varied, dtype=float).ravel()
    b = np.asarray(baseline, dtype=float).ravel()
    if a.shape != b.shape:
        raise ValueError(f"paired_contrast: expected as many varied as baseline values, got {len(a)} and {len(b)}")
    d = (a - b)[np.isfinite(a) & np.isfinite(b)]
    m, lo, hi = t_interval(d, confidence=confidence)
    n = len(d)
    if n < 2:
        return Contrast(n, m, lo, hi, math.nan, math.nan)
    se = float(d.std(ddof=1) / math.sqrt(n))
    if se == 0:
        t = 0.0 if m == 0 else math.copysign(math.inf, m)
        return Contrast(n, m, m, m, t, 1.0 if m == 0 else 0.0)
    t = m / se
    return Contrast(n, m, lo, hi, t, float(2 * st.t.sf(abs(t), n - 1)))


def paired_power(dz: float, n: int, *, alpha: float = 0.05) -> float:
    """Power of a two-sided paired t-test at ``alpha`` to be significant in the direction of ``dz`` > 0.

    P(T' > t_crit) with T' noncentral t (df = n - 1, noncentrality dz sqrt(n));
    the chance of significance the wrong way is not counted.
    """
    from scipy import stats as st

    if n < 2:
        raise ValueError(f"paired_power: expected n >= 2, got {n}")
    crit = float(st.t.ppf(1 - alpha / 2, n - 1))
    return float(st.nct.sf(crit, n - 1, dz * math.sqrt(n)))


def min_detectable_dz(n: int, *, alpha: float = 0.05, power: float = 0.8) -> float:
    """The smallest dz that a two-sided paired t-test of ``n`` pairs at ``alpha`` detects with ``power``."""
    from scipy.optimize import brentq

    if not 0 < power < 1:
        raise ValueError(f"min_detectable_dz: expected 0 < power < 1, got {power}")
    if paired_power(0.0, n, alpha=alpha) >= power:
        return 0.0
    hi = 1.0
    while paired_power(hi, n, alpha=alpha) < power:
        hi *= 2
    return float(brentq(lambda d: paired_power(d, n, alpha=alpha) - power, 0.0, hi, xtol=1e-10))
