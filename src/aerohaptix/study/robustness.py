"""Effect sizes over seeds: how large each simulated effect is, and how sure we are of it.

``study simulate --seeds N`` flies N independent simulated studies (each seed a
new plan, maps, operators and trials).  Each study gives, per hypothesis test
(:data:`aerohaptix.study.sensitivity.TESTS`), Cohen's dz of the paired
comparison (the participants' differences of marginal means, positive = the
predicted direction) and the partial eta squared of the factor's RM-ANOVA main
effect.  :func:`effect_table` summarises them over the seeds:

* ``effect_dz``: the mean over seeds of each study's dz (not bias-corrected: it
  is what a study of that many participants reports), with ``ci_low`` and
  ``ci_high`` its 95 % Student-t interval over seeds (df = seeds - 1; the seeds
  are independent replicates);
* ``holds``: in how many of ``n_seeds`` seeds the test holds (main effect and
  Bonferroni comparison significant at .05 in the predicted direction), with
  ``holds_low`` / ``holds_high`` the 95 % Wilson interval of that proportion;
* ``reversed``: seeds where the comparison is significant the other way;
* ``dz_p2_5`` / ``dz_p97_5``: the 2.5th and 97.5th percentiles of the
  seeds' dz: the spread one study of this size shows, not the uncertainty of
  the mean;
* ``np2`` with ``np2_low`` / ``np2_high``: the same t-interval for the partial
  eta squared of the main effect, clipped to [0, 1];
* ``diff`` with ``diff_low`` / ``diff_high``: the raw mean difference (higher -
  lower level, in the metric's units) and its t-interval.

Simulated operators are a model (docs/sim.md), not people.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from aerohaptix._durable import replace_text, replacing
from aerohaptix.study.effects import t_interval, wilson_interval

__all__ = ["EFFECT_COLUMNS", "effect_table", "effect_text", "hypothesis_table", "write_robustness_report"]

#: the leading columns of ``robustness.csv``, in order (more follow)
EFFECT_COLUMNS: tuple[str, ...] = ("test", "effect_dz", "ci_low", "ci_high", "holds", "n_seeds")


def effect_table(tests: pd.DataFrame, *, confidence: float = 0.95) -> pd.DataFrame:
    """One row per test: dz over seeds with its t-interval, holds k of n with its Wilson interval, and more.

    ``tests``: one row per seed and test, as :func:`~aerohaptix.study.sensitivity.hypothesis_tests`
    gives (with a ``seed`` column).  Untestable seeds count in ``n_seeds`` but
    not in the dz mean (``n_testable`` says how many did).
    """
    rows = []
    for test, g in tests.groupby("test", sort=False):
        n = int(g["seed"].nunique()) if "seed" in g else len(g)
        k = int((g["verdict"] == "holds").sum())
        dz = g["dz"].to_numpy(float) if "dz" in g else np.full(len(g), np.nan)
        m, lo, hi = t_interval(dz, confidence=confidence)
        hl, hh = wilson_interval(k, n, confidence=confidence)
        ok = dz[np.isfinite(dz)]
        np2, np2_lo, np2_hi = t_interval(g["np2"].to_numpy(float), confidence=confidence) if "np2" in g else (
            math.nan, math.nan, math.nan)
        diff, diff_lo, diff_hi = t_interval(g["diff"].to_numpy(float), confidence=confidence)
        first = g.iloc[0]
        rows.append({
            "test": test, "effect_dz": m, "ci_low": lo, "ci_high": hi, "holds": k, "n_seeds": n,
            "holds_low": hl, "holds_high": hh, "reversed": int((g["verdict"] == "reversed").sum()),
            "n_testable": len(ok),
            "dz_p2_5": float(np.percentile(ok, 2.5)) if len(ok) else math.nan,
            "dz_p97_5": float(np.percentile(ok, 97.5)) if len(ok) else math.nan,
            "np2": np2, "np2_low": max(0.0, np2_lo) if math.isfinite(np2_lo) else np2_lo,
            "np2_high": min(1.0, np2_hi) if math.isfinite(np2_hi) else np2_hi,
            "diff": diff, "diff_low": diff_lo, "diff_high": diff_hi,
            "hypothesis": first["hypothesis"], "metric": first["metric"], "factor": first["factor"],
            "lower": first["lower"], "higher": first["higher"],
        })
    return pd.DataFrame(rows)


def hypothesis_table(verdicts: pd.DataFrame, *, confidence: float = 0.95) -> pd.DataFrame:
    """Per hypothesis: seeds where it holds, partly, not significant, reversed, untestable; Wilson interval of holds."""
    cols = ["holds", "partly", "not significant", "reversed", "untestable"]
    rows = []
    for h in verdicts.columns:
        if h == "seed":
            continue
        v = verdicts[h]
        n = int(v.notna().sum())
        counts = {c: int((v == c).sum()) for c in cols}
        lo, hi = wilson_interval(counts["holds"], n, confidence=confidence)
        rows.append({"hypothesis": h, **counts, "n_seeds": n, "holds_low": lo, "holds_high": hi})
    return pd.DataFrame(rows)


def _num(x: float, fmt: str = ".2f") -> str:
    return format(x, fmt) if isinstance(x, int | float) and math.isfinite(x) else "n/a"


def effect_text(effects: pd.DataFrame) -> str:
    """One plain line per test: dz [interval], how often it holds [Wilson], eta squared."""
    lines = []
    for _, r in effects.iterrows():
        lines.append(
            f"{r['test']}: dz = {_num(r['effect_dz'])} [{_num(r['ci_low'])}, {_num(r['ci_high'])}] "
            f"(mean over {r['n_seeds']} seeds, 95 % t-interval; one study's dz spans "
            f"{_num(r['dz_p2_5'])} to {_num(r['dz_p97_5'])}); holds in {r['holds']} of {r['n_seeds']} "
            f"[{_num(r['holds_low'])}, {_num(r['holds_high'])}] (Wilson); partial eta squared of the "
            f"{r['factor']} effect {_num(r['np2'])} [{_num(r['np2_low'])}, {_num(r['np2_high'])}].")
    return "\n".join(lines)


def _md(df: pd.DataFrame, floatfmt: str = ".3g") -> str:
    cols = [str(c) for c in df.columns]
    out = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for _, r in df.iterrows():
        cells = [format(v, floatfmt) if isinstance(v, float) and math.isfinite(v) else str(v) for v in r]
        out.append("| " + " | ".join(cells) + " |")
    return "\n".join(out)


_CAVEAT = ("Simulated operators are a documented model (docs/sim.md), not people. These numbers say what "
           "the model's conclusions hinge on, not what a real study will find.")

_METHOD = (
    "How: each seed is an independent simulated study (new plan, maps, operators, trials). Per study and test, "
    "dz = t / sqrt(n) of the Bonferroni comparison of the marginal means (positive = as predicted); "
    "`effect_dz` is its mean over seeds with a 95 % Student-t interval over seeds (df = seeds - 1), and "
    "`dz_p2_5`..`dz_p97_5` the range one study shows. `holds` counts the seeds where the main effect and the "
    "comparison are significant at .05 in the predicted direction, with its 95 % Wilson interval "
    "(`holds_low`, `holds_high`). `np2` is the partial eta squared of the main effect (t-interval, clipped to "
    "[0, 1]); `diff` the raw mean difference (higher - lower level) with its t-interval.")


def write_robustness_report(result: Any, out: str | Path) -> dict[str, Path]:
    """``robustness.csv`` (per test: :data:`EFFECT_COLUMNS` first), ``robustness.md``,
    ``robustness_hypotheses.csv`` and ``robustness_seeds.csv`` (every test of every seed).

    ``result``: a :class:`~aerohaptix.study.sensitivity.SeedResult`.
    """
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    eff = effect_table(result.tests)
    hyp = hypothesis_table(result.verdicts.reset_index())
    paths = {"csv": out / "robustness.csv", "hypotheses": out / "robustness_hypotheses.csv",
             "seeds": out / "robustness_seeds.csv", "markdown": out / "robustness.md"}
    for key, table in (("csv", eff), ("hypotheses", hyp), ("seeds", result.tests)):
        with replacing(paths[key]) as tmp:
            table.to_csv(tmp, index=False)
    seeds = list(result.seeds)
    span = f"{seeds[0]} to {seeds[-1]}" if len(seeds) > 1 else f"{seeds[0]}"
    replace_text(
        paths["markdown"],
        f"# Simulated study: effect sizes over {len(seeds)} seeds ({span})\n\n"
        + effect_text(eff) + "\n\n"
        + _md(eff[list(EFFECT_COLUMNS) + ["holds_low", "holds_high", "reversed", "dz_p2_5", "dz_p97_5",
                                          "np2", "np2_low", "np2_high", "diff", "diff_low", "diff_high"]])
        + "\n\n## Hypotheses (k of n seeds, Wilson 95 % interval of holds)\n\n" + _md(hyp) + "\n\n"
        + _METHOD + "\n\n" + _CAVEAT + "\n")
    return paths
