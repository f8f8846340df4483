"""Power analysis of the simulated study: how many participants a lab needs before recruiting.

The design (docs/study.md, "Power"):

* **A pool per seed, subsampled.**  For each of ``n_seeds`` seeds one study of
  ``P = max(ns)`` participants is flown (its own balanced plan, maps, operators
  and trials, :func:`aerohaptix.study.simulate.study_plan`).  A study of N is
  the first N participants of that pool taken in a seeded random order of the
  plan's groups (one group = one participant per condition order, 6 for
  Williams with three conditions; within the group that completes N the order
  is random too).  The simulated participants are i.i.d. draws
  (:func:`aerohaptix.sim.sample_operator`), and a whole group keeps the
  balance of orders and maps, so a study of N built this way is distributed
  as a fresh balanced study of N with the same maps.  Every N of a seed reuses
  the pool's flights: ``P x 9`` flights per seed instead of ``sum(ns) x 9``.
* **One study per N per seed.**  The studies of different N in a seed are
  nested (correlated with each other, which does not bias each N's power);
  studies of the same N are in different seeds, so independent: the power at
  each N is a binomial proportion over seeds, with a Wilson interval.
* **Significant in the predicted direction** means the test *holds*
  (:func:`aerohaptix.study.sensitivity.hypothesis_tests`): the RM-ANOVA main
  effect and the Bonferroni comparison of marginal means both at ``alpha`` in
  the predicted direction.
* **N for 80 % power**: linear interpolation of the power curve between the
  last N below 0.8 and the first N at or above it (``n80``), and that first N
  itself (``n80_first``); "not reached" when no N in the list reaches it.
* **Smallest detectable effect at N = 12** (``mde_dz``): the dz that the paired
  comparison (two-sided, Bonferroni over the 3 pairs: alpha / 3) detects with
  80 % power, from the noncentral t (df = 11), assuming normal paired
  differences and ignoring the omnibus ANOVA's gate (so it is a lower bound on
  what the full test needs).  ``mde_raw`` converts it to the metric's units with
  the SD of the participants' paired differences in the simulated pools
  (root mean square over seeds of each pool's SD).

Simulated operators are a model (docs/sim.md), not people.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from aerohaptix._durable import replace_text, replacing
from aerohaptix.study.effects import min_detectable_dz, paired_power, wilson_interval
from aerohaptix.study.simulate import STUDY_PRESET

__all__ = ["DEFAULT_NS", "POWER_COLUMNS", "PowerResult", "power_analysis", "power_figure", "subsample_order",
           "write_power_report"]

#: the study sizes of a default power analysis
DEFAULT_NS: tuple[int, ...] = (6, 12, 18, 24, 36, 48)
#: the columns of ``power.csv``, exactly
POWER_COLUMNS: tuple[str, ...] = ("n", "test", "power", "ci_low", "ci_high")


def subsample_order(plan: Any, seed: int) -> list[int]:
    """The pool's participant numbers in the order studies of growing N take them (whole design groups first).

    Groups are consecutive runs of ``len(plan.sequences)`` participants (each
    takes every condition order once, and the maps are balanced per group,
    :func:`aerohaptix.study.design.make_plan`); the groups are shuffled, and the
    participants within each group too, seeded by ``seed``.
    """
    size = max(1, len(plan.sequences))
    ids = [p.participant for p in plan.participants]
    groups = [ids[i:i + size] for i in range(0, len(ids), size)]
    rng = np.random.default_rng([int(seed), 0x90E5])
    out: list[int] = []
    for g in rng.permutation(len(groups)):
        out.extend(int(x) for x in rng.permutation(groups[int(g)]))
    return out


@dataclass
class PowerResult:
    """Every simulated study's tests, and the power per N and test."""

    studies: pd.DataFrame  # seed, n, test, hypothesis, t, dz, verdict, ...
    ns: tuple[int, ...]
    seeds: tuple[int, ...]
    alpha: float = 0.05
    pool_sd: pd.DataFrame = field(default_factory=pd.DataFrame)  # seed, test, sd_diff of the whole pool

    def table(self, *, confidence: float = 0.95) -> pd.DataFrame:
        """``n``, ``test``, ``power``, ``ci_low``, ``ci_high`` (Wilson), then ``k``, ``studies``, ``mean_dz``."""
        rows = []
        for (n, test), g in self.studies.groupby(["n", "test"], sort=False):
            k, m = int((g["verdict"] == "holds").sum()), len(g)
            lo, hi = wilson_interval(k, m, confidence=confidence)
            dz = g["dz"].to_numpy(float)
            rows.append({"n": int(n), "test": test, "power": k / m, "ci_low": lo, "ci_high": hi, "k": k,
                         "studies": m, "mean_dz": float(np.nanmean(dz)) if np.isfinite(dz).any() else math.nan})
        out = pd.DataFrame(rows)
        order = {t: i for i, t in enumerate(dict.fromkeys(self.studies["test"]))}  # the tests' own order
        return out.sort_values(["test", "n"], key=lambda c: c.map(order) if c.name == "test" else c,
                               kind="stable").reset_index(drop=True)

    def summary(self, *, target: float = 0.8, mde_n: int = 12) -> pd.DataFrame:
        """Per test: N for ``target`` power (interpolated and first N reaching it), the smallest detectable dz
        at ``mde_n`` (noncentral t, Bonferroni alpha / 3) and in the metric's units, the simulated dz."""
        tab = self.table()
        d = min_detectable_dz(mde_n, alpha=self.alpha / 3, power=target)
        rows = []
        for test, g in tab.groupby("test", sort=False):
            g = g.sort_values("n")
            n80, first = _n_for_power(g["n"].to_numpy(float), g["power"].to_numpy(float), target)
            sd = math.nan
            if len(self.pool_sd):
                s = self.pool_sd.loc[self.pool_sd["test"] == test, "sd_diff"].to_numpy(float)
                s = s[np.isfinite(s)]
                sd = float(np.sqrt(np.mean(s ** 2))) if len(s) else math.nan
            at = g[g["n"] == g["n"].max()]
            dz_big = float(at["mean_dz"].iloc[0]) if len(at) else math.nan
            rows.append({"test": test, "n80": n80, "n80_first": first,
                         "mde_n": mde_n, "mde_dz": d, "mde_raw": d * sd if math.isfinite(sd) else math.nan,
                         "sd_diff": sd, "dz_at_max_n": dz_big, "max_n": int(g["n"].max()),
                         "power_nct_at_mde_n": paired_power(dz_big, mde_n, alpha=self.alpha / 3)
                         if math.isfinite(dz_big) else math.nan})
        return pd.DataFrame(rows)

    def text(self) -> str:
        """Plain sentences: per test, the power at each N and the N for 80 %."""
        tab = self.table()
        summ = self.summary().set_index("test")
        lines = [f"{len(self.seeds)} seeds ({self.seeds[0]} to {self.seeds[-1]}), one study of each N per seed "
                 f"(subsampled from a pool of {max(self.ns)}); power = share of studies in which the test holds "
                 f"(alpha {self.alpha:g}), 95 % Wilson intervals."]
        for test, g in tab.groupby("test", sort=False):
            s = summ.loc[test]
            curve = ", ".join(f"N={int(r['n'])}: {r['power']:.2f} [{r['ci_low']:.2f}, {r['ci_high']:.2f}]"
                              for _, r in g.iterrows())
            n80 = "not reached" if not math.isfinite(s["n80"]) else f"N = {s['n80']:.1f} (first N reaching it: {int(s['n80_first'])})"
            lines.append(f"{test}: {curve}. 80 % power: {n80}. Smallest detectable at N = {int(s['mde_n'])}: "
                         f"dz = {s['mde_dz']:.2f}"
                         + (f" ({s['mde_raw']:.3g} in the metric's units)" if math.isfinite(s["mde_raw"]) else "")
                         + f"; the simulated dz at N = {int(s['max_n'])} is {s['dz_at_max_n']:.2f}.")
        return "\n".join(lines)


def _n_for_power(ns: np.ndarray, power: np.ndarray, target: float) -> tuple[float, float]:
    """(interpolated N, first N) where the power curve first reaches ``target``; NaN when it never does."""
    hit = np.nonzero(power >= target)[0]
    if not len(hit):
        return math.nan, math.nan
    i = int(hit[0])
    if i == 0:
        return float(ns[0]), float(ns[0])
    n0, n1, p0, p1 = ns[i - 1], ns[i], power[i - 1], power[i]
    return float(n0 + (target - p0) * (n1 - n0) / (p1 - p0)), float(n1)


def _check_ns(ns: Sequence[int]) -> tuple[int, ...]:
    out = []
    for n in ns:
        if isinstance(n, bool) or not isinstance(n, int | np.integer) or n < 3:
            raise ValueError(f"participants: expected whole numbers >= 3 (an RM-ANOVA needs 3), got {n!r}")
        out.append(int(n))
    if not out:
        raise ValueError("participants: expected at least one study size")
    if len(set(out)) != len(out):
        raise ValueError(f"participants: each study size once, got {list(ns)}")
    return tuple(sorted(out))


def power_analysis(
    ns: Sequence[int] = DEFAULT_NS,
    n_seeds: int = 100,
    *,
    seed: int = 0,
    preset: str = STUDY_PRESET,
    band: Any = None,
    quick: bool = False,
    max_time: float | None = None,
    alpha: float = 0.05,
    engine: str = "process",
    workers: int = 1,
    address: str | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> PowerResult:
    """Fly one pool of ``max(ns)`` participants per seed (``seed``, ``seed + 1``, ...), test studies of every N.

    See the module's docstring for the design and what each number means.
    """
    from aerohaptix.study.sensitivity import (
        _run_studies,
        _seed_plans,
        _Study,
        _study_kw,
        hypothesis_tests,
    )

    ns = _check_ns(ns)
    if isinstance(n_seeds, bool) or not isinstance(n_seeds, int) or n_seeds < 1:
        raise ValueError(f"seeds: expected an integer >= 1, got {n_seeds!r}")
    kw = _study_kw(quick, max_time)
    seeds = tuple(int(seed) + i for i in range(n_seeds))
    pool = max(ns)
    plans = _seed_plans(pool, seeds, band, kw, engine=engine, workers=workers, address=address)
    trials = _run_studies([_Study(s, {}, p) for s, p in zip(seeds, plans, strict=True)], preset=preset,
                          study_kw=kw, engine=engine, workers=workers, address=address, progress=progress)
    parts, sds = [], []
    for s, plan, tr in zip(seeds, plans, trials, strict=True):
        order = subsample_order(plan, s)
        for n in ns:
            t = hypothesis_tests(tr[tr["participant"].isin(order[:n])], alpha=alpha)
            t.insert(0, "n", n)
            t.insert(0, "seed", s)
            parts.append(t)
            if n == pool:
                sds.append(t[["seed", "test", "sd_diff"]])
    return PowerResult(pd.concat(parts, ignore_index=True), ns, seeds, alpha, pd.concat(sds, ignore_index=True))


_COLORS = ("#4C72B0", "#DD8452", "#55A868", "#C44E52", "#8172B3")


def power_figure(result: PowerResult, path: str | Path | None = None, *, target: float = 0.8) -> Any:
    """Power against N per test (Wilson 95 % whiskers, the target dashed); SVG or PNG by the suffix of ``path``."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    tab = result.table()
    fig = Figure(figsize=(7.5, 5.0), layout="constrained")
    ax = fig.subplots()
    for i, (test, g) in enumerate(tab.groupby("test", sort=False)):
        g = g.sort_values("n")
        x = g["n"].to_numpy(float) + (i - 2) * 0.012 * max(result.ns)  # a dodge keeps the whiskers apart
        y = g["power"].to_numpy(float)
        ax.errorbar(x, y, yerr=[y - g["ci_low"].to_numpy(float), g["ci_high"].to_numpy(float) - y],
                    marker="o", ms=4, lw=1.2, capsize=2, color=_COLORS[i % len(_COLORS)], label=test)
    ax.axhline(target, color="grey", ls="--", lw=0.8)
    ax.set_xticks(list(result.ns))
    ax.set_ylim(-0.02, 1.02)
    ax.set_xlabel("participants (N)")
    ax.set_ylabel(f"power (test holds at alpha {result.alpha:g})")
    fig.legend(fontsize=7, loc="outside lower center", ncol=2)
    fig.suptitle(f"Simulated power, {len(result.seeds)} studies per N (95 % Wilson); simulated operators, not people",
                 fontsize=9)
    if path is not None:
        with replacing(Path(path)) as tmp:
            fig.savefig(tmp)
    return fig


def write_power_report(result: PowerResult, out: str | Path) -> dict[str, Path]:
    """``power.csv`` (:data:`POWER_COLUMNS`), ``power_summary.csv``, ``power_studies.csv``, ``power.md``, ``power.svg``."""
    from aerohaptix.study.robustness import _CAVEAT, _md

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    tab = result.table()
    summ = result.summary()
    paths = {"csv": out / "power.csv", "summary": out / "power_summary.csv", "studies": out / "power_studies.csv",
             "markdown": out / "power.md", "figure": out / "power.svg"}
    for key, table in (("csv", tab[list(POWER_COLUMNS)]), ("summary", summ), ("studies", result.studies)):
        with replacing(paths[key]) as tmp:
            table.to_csv(tmp, index=False)
    power_figure(result, paths["figure"])
    shown = summ.assign(n80=[f"{x:.1f}" if math.isfinite(x) else "not reached" for x in summ["n80"]],
                        n80_first=[f"{int(x)}" if math.isfinite(x) else "not reached" for x in summ["n80_first"]])
    replace_text(
        paths["markdown"],
        "# Simulated study: power against the number of participants\n\n" + result.text() + "\n\n"
        "## Power (k of studies; Wilson 95 %)\n\n" + _md(tab) + "\n\n"
        "## N for 80 % power and the smallest detectable effect\n\n" + _md(shown) + "\n\n"
        "`n80`: linear interpolation of the power curve between the last N below 80 % and the first at or above it; "
        "`n80_first`: that first N. `mde_dz`: the dz a two-sided paired t-test at alpha / 3 (Bonferroni over 3 "
        "pairs) detects with 80 % power at `mde_n` participants (noncentral t; normal differences assumed; the "
        "omnibus ANOVA's gate ignored, so a lower bound); `mde_raw` = `mde_dz` x `sd_diff`, the SD of the "
        "participants' paired differences in the simulated pools (RMS over seeds). `power_nct_at_mde_n`: the "
        "noncentral-t power at `mde_n` of the simulated dz at the largest N (a check on the simulated curve).\n\n"
        "Design: one pool of the largest N per seed; a study of N is the first N participants of the pool in a "
        "seeded random order of whole design groups (each group takes every condition order once and balances "
        "the maps), so each N reuses the pool's flights; each N has one study per seed.\n\n"
        "![power](power.svg)\n\n" + _CAVEAT + "\n")
    return paths
