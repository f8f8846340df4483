"""The paper's analysis, done the way SPSS does it (pure: DataFrames in, dataclasses and DataFrames out).

* Objective metrics: two-way repeated-measures ANOVA (condition x direction) with
  Mauchly's test and the Greenhouse-Geisser epsilon and corrected p for both main
  effects and the interaction (``pingouin.rm_anova``, >= 0.7).
* Post-hoc tests as SPSS's ``EMMEANS ... COMPARE ADJ(BONFERRONI)``: paired t-tests
  on the estimated marginal means, the p-values multiplied by the number of pairs
  in the family.  Main effects: pairs of levels of one factor, each participant's
  values averaged over the other factor.  Interaction (simple effects): pairs of
  levels of one factor within each level of the other, Bonferroni per level (x3
  for 3 levels), not over all the cells.
* Questionnaire items: Friedman tests, Wilcoxon signed-rank post-hoc tests with the
  normal approximation (``scipy.stats.wilcoxon(method="asymptotic")``, the
  p-value SPSS reports; zero differences dropped, tie-corrected, no continuity
  correction).
* Text in the paper's style: ``F(2,22) = 3.585, p < .05``.

pingouin is imported on first use, not at import time.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from itertools import combinations
from typing import Any

import numpy as np
import pandas as pd

__all__ = [
    "OBJECTIVE_METRICS",
    "AnovaResult",
    "Effect",
    "FriedmanResult",
    "MetricAnalysis",
    "StatsError",
    "analyze_trials",
    "format_df",
    "format_f",
    "format_number",
    "format_p",
    "friedman",
    "pairwise_main",
    "pairwise_simple",
    "posthoc",
    "rm_anova",
    "stars",
    "wilcoxon_pairwise",
]

#: the objective metrics of the paper's analysis (columns of a trials table), and their labels
OBJECTIVE_METRICS: dict[str, str] = {
    "distance_m": "Distance travelled (m)",
    "collision_events": "Number of collisions",
    "input_disagreement": "Input disagreement (m/s^2)",
}


class StatsError(ValueError):
    """Data unfit for an analysis (names the column, level or participant at fault)."""


# ---------------------------------------------------------------- formatting


def format_p(p: float) -> str:
    """The paper's style: ``p < .001``, ``p < .01``, ``p < .05``, else ``p = 0.168``."""
    if not np.isfinite(p):
        return "p = n/a"
    if p < 0.001:
        return "p < .001"
    if p < 0.01:
        return "p < .01"
    if p < 0.05:
        return "p < .05"
    return f"p = {p:.3f}"


def format_df(df: float) -> str:
    """Degrees of freedom: whole numbers plainly, corrected ones to three decimals (``1.957``); ``n/a`` if undefined."""
    if not np.isfinite(df):
        return "n/a"
    return str(int(round(df))) if abs(df - round(df)) < 1e-9 else f"{df:.3f}"


def format_f(df1: float, df2: float, f: float, p: float) -> str:
    """``F(2,22) = 3.585, p < .05``; ``F(2,22) undefined (no variance)`` when F is not a number."""
    if not np.isfinite(f):
        return f"F({format_df(df1)},{format_df(df2)}) undefined (no variance)"
    return f"F({format_df(df1)},{format_df(df2)}) = {f:.3f}, {format_p(p)}"


def format_number(x: float, spec: str = ".3f") -> str:
    """A table cell: ``x`` in ``spec``, or ``undefined`` when it is not a finite number (no F, no p)."""
    return format(x, spec) if np.isfinite(x) else "undefined"


def stars(p: float) -> str:
    """``***`` p < .001, ``**`` p < .01, ``*`` p < .05, else ``""`` (the paper's figure marks)."""
    if not np.isfinite(p):
        return ""
    return "***" if p < 0.001 else "**" if p < 0.01 else "*" if p < 0.05 else ""


# ---------------------------------------------------------------- data checks


def _levels(data: pd.DataFrame, col: str, order: Sequence[str] | None = None) -> list[str]:
    present = list(pd.unique(data[col]))
    if order is not None:
        known = [x for x in order if x in present]
        return known + [x for x in present if x not in known]
    from aerohaptix.study.design import CONDITIONS, DIRECTIONS

    for preferred in (CONDITIONS, DIRECTIONS):
        if set(present) <= set(preferred) and present:
            return [x for x in preferred if x in present]
    return present


def _py(x: Any) -> Any:
    """A numpy scalar as the plain Python value (for messages: ``2``, not ``np.int64(2)``)."""
    return x.item() if isinstance(x, np.generic) else x


def _complete(data: pd.DataFrame, dv: str, within: Sequence[str], subject: str) -> tuple[pd.DataFrame, list[Any]]:
    """Check the columns, one value per subject and cell; drop subjects with a missing cell (listwise, as SPSS)."""
    for col in (dv, subject, *within):
        if col not in data.columns:
            raise StatsError(f"column {col!r}: missing (columns: {', '.join(map(str, data.columns))})")
    d = data[[subject, *within, dv]].copy()
    try:
        d[dv] = pd.to_numeric(d[dv])
    except (TypeError, ValueError):
        raise StatsError(f"column {dv!r}: expected numbers") from None
    bad = d[np.isinf(d[dv].to_numpy(float))]
    if len(bad):
        row = bad.iloc[0]
        raise StatsError(f"column {dv!r}: value {_py(row[dv])!r} is not finite for {subject}={_py(row[subject])!r}, "
                         + ", ".join(f"{w}={_py(row[w])!r}" for w in within))
    dup = d.duplicated([subject, *within])
    if dup.any():
        row = d[dup].iloc[0]
        raise StatsError(f"column {dv!r}: more than one value for {subject}={_py(row[subject])!r}, "
                         + ", ".join(f"{w}={_py(row[w])!r}" for w in within))
    n_cells = int(np.prod([d[w].nunique() for w in within]))
    d = d.dropna(subset=[dv])
    counts = d.groupby(subject, sort=False)[dv].count()
    dropped = [s for s, c in counts.items() if c < n_cells]
    d = d[~d[subject].isin(dropped)]
    if d[subject].nunique() < 2:
        raise StatsError(f"column {dv!r}: fewer than 2 participants with every cell ({', '.join(within)})")
    return d, dropped


# ---------------------------------------------------------------- RM-ANOVA


@dataclass(frozen=True)
class Effect:
    """One ANOVA effect, uncorrected and Greenhouse-Geisser corrected.

    ``corrected``: whether the reported values (:attr:`df_reported`, :attr:`p`)
    are the GG ones (decided by the ANOVA's ``correction``).
    """

    source: str
    df1: float
    df2: float
    F: float
    p_unc: float
    eps: float
    p_gg: float
    sphericity_w: float
    sphericity_p: float
    np2: float
    corrected: bool

    @property
    def df1_gg(self) -> float:
        return self.df1 * self.eps

    @property
    def df2_gg(self) -> float:
        return self.df2 * self.eps

    @property
    def df_reported(self) -> tuple[float, float]:
        return (self.df1_gg, self.df2_gg) if self.corrected else (self.df1, self.df2)

    @property
    def p(self) -> float:
        """The reported p-value (GG corrected when :attr:`corrected`)."""
        return self.p_gg if self.corrected else self.p_unc

    def text(self) -> str:
        """``F(1.957,21.527) = 4.916, p < .01``."""
        return format_f(*self.df_reported, self.F, self.p)


@dataclass(frozen=True)
class AnovaResult:
    """A two-way (or one-way) repeated-measures ANOVA of ``dv``."""

    dv: str
    within: tuple[str, ...]
    subject: str
    n: int
    effects: tuple[Effect, ...]
    correction: str
    dropped: tuple[Any, ...] = ()
    notes: tuple[str, ...] = ()

    def effect(self, source: str) -> Effect:
        """The effect named ``condition``, ``direction`` or ``condition * direction``."""
        for e in self.effects:
            if e.source == source:
                return e
        raise KeyError(f"no effect {source!r}; effects: {[e.source for e in self.effects]}")

    @property
    def table(self) -> pd.DataFrame:
        """One row per effect: df, F, p (uncorrected), epsilon, GG df and p, Mauchly, partial eta squared."""
        return pd.DataFrame([
            {"effect": e.source, "df1": e.df1, "df2": e.df2, "F": e.F, "p_unc": e.p_unc, "eps_gg": e.eps,
             "df1_gg": e.df1_gg, "df2_gg": e.df2_gg, "p_gg": e.p_gg, "mauchly_w": e.sphericity_w,
             "mauchly_p": e.sphericity_p, "np2": e.np2, "gg_reported": e.corrected, "p": e.p}
            for e in self.effects
        ])

    def text(self) -> str:
        """One line per effect, in the paper's style."""
        return "\n".join(f"{e.source}: {e.text()}" for e in self.effects)


_RESCALE_ABOVE = 1e100


def rm_anova(
    data: pd.DataFrame,
    dv: str,
    within: Sequence[str] = ("condition", "direction"),
    subject: str = "participant",
    *,
    correction: str = "auto",
) -> AnovaResult:
    """Repeated-measures ANOVA of ``dv`` over one or two within factors (pingouin.rm_anova).

    ``correction``: ``"auto"`` reports Greenhouse-Geisser df and p for an effect
    whose Mauchly test rejects sphericity (p < .05) or cannot be computed (fewer
    participants than the effect's df + 1), ``"gg"`` always, ``"none"``
    never; both sets of numbers are always in the result.  Participants missing a
    cell are left out (listwise, as SPSS does) and listed in ``dropped``.
    """
    import pingouin as pg

    if correction not in ("auto", "gg", "none"):
        raise StatsError(f"correction: expected 'auto', 'gg' or 'none', got {correction!r}")
    within = tuple(within)
    if len(within) not in (1, 2):
        raise StatsError(f"within: expected one or two factors, got {list(within)}")
    d, dropped = _complete(data, dv, within, subject)
    for w in within:
        if d[w].nunique() < 2:
            raise StatsError(f"column {w!r}: expected at least 2 levels, got {d[w].nunique()}")
    d = d.astype({w: str for w in within})
    if d[subject].nunique() < 2:
        raise StatsError(f"column {dv!r}: a repeated-measures ANOVA needs at least 2 participants with every cell, "
                         f"got {d[subject].nunique()}")
    vals = pd.to_numeric(d[dv], errors="coerce").to_numpy(dtype=float)
    if not np.isfinite(vals).all():
        raise StatsError(f"column {dv!r}: a value is missing or not finite")
    notes = _variance_notes(d, dv, within)
    n = int(d[subject].nunique())
    if d[dv].nunique() == 1:  # nothing varies: no F can be formed (pingouin would divide 0 by 0)
        return _undefined_anova(dv, within, subject, n, d, correction, tuple(dropped), notes)
    big = float(np.abs(vals).max())
    if big > _RESCALE_ABOVE or big < 1.0 / _RESCALE_ABOVE:
        # sums of squares of 1e200 overflow (F = inf/inf = nan: "no variance" for a column that varies);
        # F, p and epsilon do not change when every value is divided by the same number
        vals = vals / big
        d = d.assign(**{dv: vals})
    import warnings

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # 0/0 of a variance-free effect: reported in notes
            if len(within) == 1:
                aov = pg.rm_anova(d, dv=dv, within=within[0], subject=subject, detailed=True, correction=True)
                aov = aov[aov["Source"] == within[0]]
                dfcol = ("DF", None)
            else:
                aov = pg.rm_anova(d, dv=dv, within=list(within), subject=subject, detailed=True, correction=True)
                dfcol = ("ddof1", "ddof2")
    except (np.linalg.LinAlgError, ZeroDivisionError, ValueError):
        # pingouin divides by zero in its sphericity terms with few participants (2): the same univariate
        # F and Greenhouse-Geisser epsilon from orthonormal contrasts (Mauchly untestable, so GG under auto)
        aov = _contrast_anova(d, dv, within, subject)
        dfcol = ("ddof1", "ddof2")
    effects = []
    tol = 1e-10 * float(((vals - vals.mean()) ** 2).sum())  # sums of squares below this are rounding residue
    for _, r in aov.iterrows():
        if dfcol[1] is None:
            df1 = float(r[dfcol[0]])
            df2 = float(df1 * (n - 1))
        else:
            df1, df2 = float(r[dfcol[0]]), float(r[dfcol[1]])
        f = float(r["F"])
        # no error variance (F = x/0: pingouin gives inf and p = 0, or a rounding residue gives a huge or
        # negative F): undefined, no F and no p
        ss_eff = float(r["SS"]) if "SS" in r and pd.notna(r["SS"]) else math.nan
        ss_err = ss_eff / f * df2 / df1 if np.isfinite(f) and f > 0 and df1 > 0 else math.nan
        if not np.isfinite(f) or f < 0 or (np.isfinite(ss_err) and ss_err <= tol):
            f = math.nan
        k_eps = r.get("eps", np.nan)
        eps = 1.0 if df1 == 1 else float(k_eps) if pd.notna(k_eps) else np.nan
        p_unc = float(r["p_unc"])
        p_gg = float(r["p_GG_corr"]) if "p_GG_corr" in r and pd.notna(r["p_GG_corr"]) else p_unc
        w_s = float(r["W_spher"]) if "W_spher" in r and pd.notna(r.get("W_spher")) else 1.0
        p_s = float(r["p_spher"]) if "p_spher" in r and pd.notna(r.get("p_spher")) else 1.0
        if df1 == 1:
            w_s, p_s, p_gg = 1.0, 1.0, p_unc
        elif n - 1 < df1:  # too few participants: Mauchly's test is undefined (SPSS prints none)
            w_s, p_s = np.nan, np.nan
        # "auto": GG when Mauchly rejects sphericity, or when it cannot be tested (the conservative choice)
        corrected = correction == "gg" or (correction == "auto" and not (p_s >= 0.05))
        np2 = f * df1 / (f * df1 + df2) if np.isfinite(f) else np.nan
        source = str(r["Source"])
        if not np.isfinite(f):  # no correction of an effect that has no F (its epsilon is 0/0 too)
            p_unc = p_gg = math.nan
            corrected = False
            notes = (*notes, f"{source}: no error variance, so F is undefined; the other effects are reported")
        effects.append(Effect(source, df1, df2, f, p_unc, eps, p_gg, w_s, p_s, np2, corrected))
    return AnovaResult(dv, within, subject, n, tuple(effects), correction, tuple(dropped), notes)


def _contrast_anova(d: pd.DataFrame, dv: str, within: tuple[str, ...], subject: str) -> pd.DataFrame:
    """The RM-ANOVA table (pingouin's columns) from orthonormal contrasts of the per-participant cell means."""
    from scipy import stats as st

    levels = [sorted(pd.unique(d[w]), key=str) for w in within]
    wide = d.groupby([subject, *within], sort=True)[dv].mean().unstack(list(within))
    wide = wide.reindex(columns=pd.MultiIndex.from_product(levels) if len(within) > 1 else levels[0])
    y = wide.to_numpy(dtype=float)  # (n, cells), cells in row-major order of the factors
    n = y.shape[0]

    def contrasts(k: int) -> np.ndarray:  # (k, k-1), orthonormal, orthogonal to the constant
        q, _ = np.linalg.qr(np.column_stack([np.ones(k), np.eye(k)[:, : k - 1]]))
        return q[:, 1:]

    def mean_of(k: int) -> np.ndarray:
        return np.full((k, 1), 1.0 / math.sqrt(k))

    ks = [len(lv) for lv in levels]
    if len(within) == 1:
        effects = [(within[0], contrasts(ks[0]))]
    else:
        ca, cb = contrasts(ks[0]), contrasts(ks[1])
        effects = [(within[0], np.kron(ca, mean_of(ks[1]))), (within[1], np.kron(mean_of(ks[0]), cb)),
                   (f"{within[0]} * {within[1]}", np.kron(ca, cb))]
    rows = []
    for source, m in effects:
        z = y @ m
        df1 = m.shape[1]
        df2 = df1 * (n - 1)
        zbar = z.mean(axis=0)
        ss_eff = float(n * zbar @ zbar)
        ss_err = float(((z - zbar) ** 2).sum())
        f = (ss_eff / df1) / (ss_err / df2) if ss_err > 0 else math.inf
        cov = np.atleast_2d(np.cov(z, rowvar=False, ddof=1))
        tr, tr2 = float(np.trace(cov)), float(np.trace(cov @ cov))
        eps = 1.0 if df1 == 1 else (tr * tr / (df1 * tr2) if tr2 > 0 else math.nan)
        p = float(st.f.sf(f, df1, df2)) if np.isfinite(f) else math.nan
        p_gg = float(st.f.sf(f, df1 * eps, df2 * eps)) if np.isfinite(f) and np.isfinite(eps) else p
        rows.append({"Source": source, "SS": ss_eff, "ddof1": df1, "ddof2": df2, "F": f, "p_unc": p,
                     "p_GG_corr": p_gg, "eps": eps, "W_spher": math.nan, "p_spher": math.nan})
    return pd.DataFrame(rows)


def _variance_notes(d: pd.DataFrame, dv: str, within: tuple[str, ...]) -> tuple[str, ...]:
    """A note per cell in which every participant has the same value (e.g. no collisions at all under VSC)."""
    out = []
    for key, g in d.groupby(list(within), sort=False):
        key = key if isinstance(key, tuple) else (key,)
        if g[dv].nunique() == 1:
            where = " x ".join(str(k) for k in key)
            out.append(f"cell {where}: every participant has {dv} = {_py(g[dv].iloc[0]):g} (no variance); "
                       "tests comparing two such cells are undefined and left out")
    return tuple(out)


def _undefined_anova(dv: str, within: tuple[str, ...], subject: str, n: int, d: pd.DataFrame, correction: str,
                     dropped: tuple[Any, ...], notes: tuple[str, ...]) -> AnovaResult:
    """The ANOVA of a variable that does not vary: the df, no F, and a note saying so."""
    k = [d[w].nunique() for w in within]
    nan = math.nan
    if len(within) == 1:
        shapes = [(within[0], k[0] - 1)]
    else:
        shapes = [(within[0], k[0] - 1), (within[1], k[1] - 1), (f"{within[0]} * {within[1]}", (k[0] - 1) * (k[1] - 1))]
    effects = tuple(Effect(src, float(df1), float(df1 * (n - 1)), nan, nan, nan, nan, nan, nan, nan, False)
                    for src, df1 in shapes)
    if d[dv].nunique() == 1:
        notes = (f"{dv}: every value is {_py(d[dv].iloc[0]):g} in every cell: nothing varies, so no test can run",)
    return AnovaResult(dv, within, subject, n, effects, correction, dropped, notes)


# ---------------------------------------------------------------- post-hoc (SPSS EMMEANS)


def _paired(a: np.ndarray, b: np.ndarray) -> tuple[float, float, float, float]:
    """Mean difference, its standard error, t and the two-sided p of a paired t-test."""
    from scipy import stats as st

    diff = a - b
    n = len(diff)
    md = float(diff.mean())
    se = float(diff.std(ddof=1) / math.sqrt(n))
    if se == 0:
        return md, 0.0, (0.0 if md == 0 else math.copysign(math.inf, md)), (1.0 if md == 0 else 0.0)
    t = md / se
    return md, se, t, float(2 * st.t.sf(abs(t), n - 1))


def _pairs_table(wide: pd.DataFrame, levels: list[str], factor: str, family: str, by: dict[str, str]) -> list[dict]:
    m = len(levels) * (len(levels) - 1) // 2
    rows = []
    for a, b in combinations(levels, 2):
        x, y = wide[a].to_numpy(float), wide[b].to_numpy(float)
        md, se, t, p = _paired(x, y)
        if se == 0:  # both cells constant (or identical differences): the t-test is undefined
            t, p = math.nan, math.nan
        rows.append({"family": family, "factor": factor, **by, "a": a, "b": b,
                     "mean_a": float(x.mean()), "mean_b": float(y.mean()), "mean_diff": md, "se": se,
                     "t": t, "df": len(x) - 1, "p_unc": p, "n_pairs": m,
                     "p_bonf": min(1.0, p * m) if np.isfinite(p) else math.nan})
    return rows


def pairwise_main(
    data: pd.DataFrame,
    dv: str,
    factor: str,
    *,
    other: str | None = "direction",
    subject: str = "participant",
    levels: Sequence[str] | None = None,
) -> pd.DataFrame:
    """Pairwise comparisons of a main effect, as SPSS: per participant, average over ``other``, paired t, Bonferroni over the pairs."""
    within = (factor,) if other is None else (factor, other)
    d, _ = _complete(data, dv, within, subject)
    lv = _levels(d, factor, levels)
    wide = d.groupby([subject, factor], sort=False)[dv].mean().unstack(factor)
    return pd.DataFrame(_pairs_table(wide, lv, factor, f"main:{factor}", {}))


def pairwise_simple(
    data: pd.DataFrame,
    dv: str,
    factor: str,
    by: str,
    *,
    subject: str = "participant",
    levels: Sequence[str] | None = None,
) -> pd.DataFrame:
    """Simple-effect comparisons: pairs of ``factor`` levels within each level of ``by``, Bonferroni per level of ``by``."""
    d, _ = _complete(data, dv, (factor, by), subject)
    lv = _levels(d, factor, levels)
    rows: list[dict] = []
    for g in _levels(d, by):
        sub = d[d[by] == g]
        wide = sub.pivot(index=subject, columns=factor, values=dv)
        rows += _pairs_table(wide, lv, factor, f"simple:{factor}|{by}={g}", {"by": by, "at": g})
    return pd.DataFrame(rows)


def posthoc(
    data: pd.DataFrame,
    dv: str,
    anova: AnovaResult | None = None,
    *,
    within: Sequence[str] = ("condition", "direction"),
    subject: str = "participant",
    alpha: float = 0.05,
    only_significant: bool = True,
) -> pd.DataFrame:
    """Every post-hoc family the paper ran: main-effect pairs for each significant main effect, simple effects (both ways) for a significant interaction.

    With ``only_significant=False`` (or no ``anova``) every family is computed.
    """
    within = tuple(within)
    frames = []

    def sig(src: str) -> bool:
        if anova is None or not only_significant:
            return True
        p = anova.effect(src).p
        return bool(np.isfinite(p) and p < alpha)

    if len(within) == 1:
        if sig(within[0]):
            frames.append(pairwise_main(data, dv, within[0], other=None, subject=subject))
    else:
        a, b = within
        for f, o in ((a, b), (b, a)):
            if sig(f):
                frames.append(pairwise_main(data, dv, f, other=o, subject=subject))
        if sig(f"{a} * {b}"):
            frames.append(pairwise_simple(data, dv, a, b, subject=subject))
            frames.append(pairwise_simple(data, dv, b, a, subject=subject))
    cols = ["family", "factor", "by", "at", "a", "b", "mean_a", "mean_b", "mean_diff", "se", "t", "df",
            "p_unc", "n_pairs", "p_bonf"]
    if not frames:
        return pd.DataFrame(columns=cols)
    out = pd.concat(frames, ignore_index=True)
    for c in cols:
        if c not in out:
            out[c] = None
    out["dv"] = dv
    out["stars"] = [stars(p) for p in out["p_bonf"]]
    return out[["dv", *cols, "stars"]]


@dataclass
class MetricAnalysis:
    """The ANOVA and post-hoc tests of one metric."""

    dv: str
    anova: AnovaResult
    posthoc: pd.DataFrame = field(repr=False)

    def text(self, label: str | None = None) -> str:
        """A paragraph in the paper's style."""
        left = (f"; left out for a missing cell: {self.anova.subject} {', '.join(map(str, self.anova.dropped))}"
                if self.anova.dropped else "")
        lines = [f"{label or self.dv} (n = {self.anova.n}{left}):"]
        for e in self.anova.effects:
            lines.append(f"  {e.source}: {e.text()}" + (" (Greenhouse-Geisser)" if e.corrected else ""))
        lines += [f"  note: {n}" for n in self.anova.notes]
        sig = self.posthoc[self.posthoc["p_bonf"] < 0.05] if len(self.posthoc) else self.posthoc
        for _, r in sig.iterrows():
            where = f" at {r['by']}={r['at']}" if isinstance(r["by"], str) else ""
            rel = ">" if r["mean_diff"] > 0 else "<"
            lines.append(f"  post-hoc {r['factor']}{where}: {r['a']} {rel} {r['b']} ({format_p(r['p_bonf'])}, Bonferroni)")
        return "\n".join(lines)


def analyze_trials(
    trials: pd.DataFrame,
    metrics: Sequence[str] = tuple(OBJECTIVE_METRICS),
    *,
    within: Sequence[str] = ("condition", "direction"),
    subject: str = "participant",
    correction: str = "auto",
    alpha: float = 0.05,
) -> dict[str, MetricAnalysis]:
    """RM-ANOVA and Bonferroni post-hoc tests of each metric of a trials table (real or simulated)."""
    out = {}
    for m in metrics:
        aov = rm_anova(trials, m, within, subject, correction=correction)
        out[m] = MetricAnalysis(m, aov, posthoc(trials, m, aov, within=within, subject=subject, alpha=alpha))
    return out


# ---------------------------------------------------------------- non-parametric


@dataclass(frozen=True)
class FriedmanResult:
    """Friedman's test over the levels of ``within`` (chi-squared, df, p, n, Kendall's W)."""

    dv: str
    chi2: float
    df: int
    p: float
    n: int
    kendall_w: float

    def text(self) -> str:
        """``χ2(2) = 12.950, p < .01`` (``undefined`` when every participant answered the same throughout)."""
        if not np.isfinite(self.chi2):
            return f"\u03c72({self.df}) undefined (every participant gave the same answer in every condition)"
        return f"\u03c72({self.df}) = {self.chi2:.3f}, {format_p(self.p)}"


def friedman(
    data: pd.DataFrame, dv: str, within: str = "condition", subject: str = "participant"
) -> FriedmanResult:
    """Friedman test (scipy.stats.friedmanchisquare, tie-corrected) over three or more levels."""
    from scipy import stats as st

    d, _ = _complete(data, dv, (within,), subject)
    lv = _levels(d, within)
    if len(lv) < 3:
        raise StatsError(f"column {within!r}: Friedman needs 3 or more levels, got {lv}; use wilcoxon_pairwise")
    wide = d.pivot(index=subject, columns=within, values=dv)[lv]
    n, k = len(wide), len(lv)
    if (wide.nunique(axis=1) == 1).all():  # every participant gave one answer throughout: all ranks tie
        return FriedmanResult(dv, math.nan, k - 1, math.nan, n, math.nan)
    res = st.friedmanchisquare(*(wide[c].to_numpy(float) for c in lv))
    chi2 = float(res.statistic)
    return FriedmanResult(dv, chi2, k - 1, float(res.pvalue), n, chi2 / (n * (k - 1)))


def wilcoxon_pairwise(
    data: pd.DataFrame,
    dv: str,
    within: str = "condition",
    subject: str = "participant",
    *,
    adjust: str = "bonferroni",
) -> pd.DataFrame:
    """Wilcoxon signed-rank tests of every pair of levels, normal approximation as SPSS reports.

    ``adjust``: ``"bonferroni"`` (p times the number of pairs) or ``"none"``; the
    paper does not say which it used.  Columns: a, b, n (non-zero differences),
    W (the smaller rank sum), z, p_unc, p_adj, stars.
    """
    from scipy import stats as st

    if adjust not in ("bonferroni", "none"):
        raise StatsError(f"adjust: expected 'bonferroni' or 'none', got {adjust!r}")
    d, _ = _complete(data, dv, (within,), subject)
    lv = _levels(d, within)
    wide = d.pivot(index=subject, columns=within, values=dv)
    m = len(lv) * (len(lv) - 1) // 2
    rows = []
    for a, b in combinations(lv, 2):
        x, y = wide[a].to_numpy(float), wide[b].to_numpy(float)
        nz = int(np.count_nonzero(x - y))
        if nz == 0:
            w, z, p = np.nan, 0.0, 1.0
        else:
            r = st.wilcoxon(x, y, method="asymptotic")
            w, p = float(r.statistic), float(r.pvalue)
            z = float(getattr(r, "zstatistic", np.nan))
        p_adj = min(1.0, p * m) if adjust == "bonferroni" else p
        rows.append({"dv": dv, "a": a, "b": b, "median_a": float(np.median(x)), "median_b": float(np.median(y)),
                     "n": nz, "W": w, "z": z, "p_unc": p, "n_pairs": m, "p_adj": p_adj, "stars": stars(p_adj)})
    return pd.DataFrame(rows)
