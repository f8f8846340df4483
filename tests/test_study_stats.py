"""Statistics of the study: RM-ANOVA against a hand computation, SPSS-style Bonferroni, Friedman, Wilcoxon."""

import numpy as np
import pandas as pd
import pytest
from scipy import stats as st

from aerohaptix.study.stats import (
    StatsError,
    analyze_trials,
    format_f,
    format_p,
    friedman,
    pairwise_main,
    pairwise_simple,
    posthoc,
    rm_anova,
    stars,
    wilcoxon_pairwise,
)

CONDS = ["NA", "FSC", "VSC"]
DIRS = ["forward", "right", "upward"]


def _data(n=10, seed=0, effect=1.0, inter=0.0, hetero=False):
    rng = np.random.default_rng(seed)
    rows = []
    for s in range(n):
        subj = rng.normal(0, 1)
        for i, c in enumerate(CONDS):
            for j, d in enumerate(DIRS):
                scale = (1 + 3 * (i == 2) * (j == 2)) if hetero else 1.0
                y = subj + effect * (c == "NA") + 0.5 * j + inter * (i == 1) * (j == 1) + scale * rng.normal()
                rows.append((s + 1, c, d, y))
    return pd.DataFrame(rows, columns=["participant", "condition", "direction", "y"])


def _contrasts(k):
    """Orthonormal contrasts (k-1, k), orthogonal to the constant."""
    h = np.eye(k) - 1.0 / k
    u, _, _ = np.linalg.svd(h)
    return u[:, : k - 1].T


def _hand_anova(df):
    """Two-way within-subjects ANOVA and Greenhouse-Geisser epsilon by hand (numpy)."""
    y = np.stack([df.pivot_table(index="participant", columns=["condition", "direction"], values="y")
                  [[(c, d) for d in DIRS]].to_numpy() for c in CONDS], axis=1)  # (n, a, b)
    n, a, b = y.shape
    gm = y.mean()
    ms = y.mean(axis=(1, 2))
    ma = y.mean(axis=(0, 2))
    mb = y.mean(axis=(0, 1))
    msa = y.mean(axis=2)
    msb = y.mean(axis=1)
    mab = y.mean(axis=0)
    ss_a = n * b * ((ma - gm) ** 2).sum()
    ss_b = n * a * ((mb - gm) ** 2).sum()
    ss_as = b * ((msa - ma[None] - ms[:, None] + gm) ** 2).sum()
    ss_bs = a * ((msb - mb[None] - ms[:, None] + gm) ** 2).sum()
    ss_ab = n * ((mab - ma[:, None] - mb[None] + gm) ** 2).sum()
    resid = (y - mab[None] - msa[:, :, None] - msb[:, None, :] + ma[None, :, None] + mb[None, None, :]
             + ms[:, None, None] - gm)
    ss_abs = (resid ** 2).sum()
    out = {}
    for name, ss, sse, df1 in (("condition", ss_a, ss_as, a - 1), ("direction", ss_b, ss_bs, b - 1),
                               ("interaction", ss_ab, ss_abs, (a - 1) * (b - 1))):
        df2 = df1 * (n - 1)
        out[name] = {"F": (ss / df1) / (sse / df2), "df1": df1, "df2": df2}
    ca, cb = _contrasts(a), _contrasts(b)
    for name, z in (("condition", msa @ ca.T), ("direction", msb @ cb.T),
                    ("interaction", y.reshape(n, a * b) @ np.kron(ca, cb).T)):
        s = np.cov(z, rowvar=False)
        p = s.shape[0]
        out[name]["eps"] = np.trace(s) ** 2 / (p * np.trace(s @ s))
        out[name]["W"] = np.linalg.det(s) / (np.trace(s) / p) ** p
    return out


@pytest.mark.parametrize("seed,hetero", [(0, False), (1, True), (2, True)])
def test_rm_anova_matches_hand_computation(seed, hetero):
    df = _data(n=10, seed=seed, hetero=hetero)
    hand = _hand_anova(df)
    res = rm_anova(df, "y", correction="none")
    for key, src in (("condition", "condition"), ("direction", "direction"), ("interaction", "condition * direction")):
        e = res.effect(src)
        h = hand[key]
        assert e.df1 == h["df1"] and e.df2 == h["df2"]
        assert e.F == pytest.approx(h["F"], rel=1e-9)
        assert e.eps == pytest.approx(h["eps"], rel=1e-9)
        assert e.p_unc == pytest.approx(st.f.sf(h["F"], h["df1"], h["df2"]), rel=1e-9)
        assert e.p_gg == pytest.approx(st.f.sf(h["F"], h["df1"] * h["eps"], h["df2"] * h["eps"]), rel=1e-9)
        if key != "interaction":
            assert e.sphericity_w == pytest.approx(h["W"], rel=1e-6)
    assert res.n == 10


def test_gg_reported_when_mauchly_rejects_and_text_style():
    df = _data(n=12, seed=3, hetero=True)
    auto = rm_anova(df, "y", correction="auto")
    gg = rm_anova(df, "y", correction="gg")
    none = rm_anova(df, "y", correction="none")
    for e_a, e_g, e_n in zip(auto.effects, gg.effects, none.effects, strict=True):
        assert e_g.corrected and not e_n.corrected
        assert e_a.corrected == (e_a.sphericity_p < 0.05)
        assert e_g.df_reported == pytest.approx((e_g.df1 * e_g.eps, e_g.df2 * e_g.eps))
        assert e_n.text() == format_f(e_n.df1, e_n.df2, e_n.F, e_n.p_unc)
    assert any(e.corrected for e in auto.effects)  # the heteroscedastic cell breaks sphericity
    assert "F(2,22) = " in none.effect("condition").text()


def test_format_in_the_papers_style():
    assert format_f(2, 22, 3.585, 0.03) == "F(2,22) = 3.585, p < .05"
    assert format_f(1.957, 21.527, 4.916, 0.004) == "F(1.957,21.527) = 4.916, p < .01"
    assert format_f(2, 22, 17.868, 0.0002) == "F(2,22) = 17.868, p < .001"
    assert format_p(0.168) == "p = 0.168"
    assert format_p(0.05) == "p = 0.050"
    assert [stars(p) for p in (0.0005, 0.005, 0.04, 0.06)] == ["***", "**", "*", ""]


def test_main_effect_posthoc_is_paired_t_on_marginal_means_times_three():
    df = _data(n=10, seed=4, effect=0.8)
    ph = pairwise_main(df, "y", "condition", other="direction")
    assert len(ph) == 3 and set(ph["n_pairs"]) == {3}
    means = df.groupby(["participant", "condition"])["y"].mean().unstack()
    for _, r in ph.iterrows():
        t = st.ttest_rel(means[r["a"]], means[r["b"]])
        assert r["t"] == pytest.approx(t.statistic, rel=1e-10)
        assert r["p_unc"] == pytest.approx(t.pvalue, rel=1e-10)
        assert r["p_bonf"] == pytest.approx(min(1.0, 3 * t.pvalue), rel=1e-10)
    assert list(zip(ph["a"], ph["b"], strict=True)) == [("NA", "FSC"), ("NA", "VSC"), ("FSC", "VSC")]


def test_simple_effects_bonferroni_per_level_of_the_other_factor():
    df = _data(n=10, seed=5, inter=2.0)
    ph = pairwise_simple(df, "y", "condition", "direction")
    assert len(ph) == 9  # 3 pairs at each of 3 directions
    assert set(ph["n_pairs"]) == {3}  # x3 per level, not x9 over all cells (pingouin's way)
    for _, r in ph.iterrows():
        cell = df[df["direction"] == r["at"]].pivot(index="participant", columns="condition", values="y")
        t = st.ttest_rel(cell[r["a"]], cell[r["b"]])
        assert r["p_unc"] == pytest.approx(t.pvalue, rel=1e-10)
        assert r["p_bonf"] == pytest.approx(min(1.0, 3 * t.pvalue), rel=1e-10)


def test_posthoc_only_for_significant_effects():
    df = _data(n=12, seed=6, effect=2.0, inter=3.0)
    res = analyze_trials(df, ["y"], correction="none")["y"]
    fams = set(res.posthoc["family"])
    assert "main:condition" in fams
    assert any(f.startswith("simple:condition|direction=") for f in fams)
    assert any(f.startswith("simple:direction|condition=") for f in fams)
    null = _data(n=12, seed=7, effect=0.0)
    null["y"] = np.random.default_rng(0).normal(size=len(null))
    aov = rm_anova(null, "y")
    ph = posthoc(null, "y", aov)
    assert all(aov.effect(f.split(":")[1].split("|")[0]).p < 0.05 for f in ph["family"]) or ph.empty
    assert len(posthoc(null, "y", aov, only_significant=False)) == 3 + 3 + 9 + 9
    assert "post-hoc condition" in res.text()


def test_participant_with_a_missing_cell_is_left_out():
    df = _data(n=8, seed=8)
    df.loc[(df.participant == 3) & (df.condition == "VSC") & (df.direction == "right"), "y"] = np.nan
    res = rm_anova(df, "y")
    assert res.n == 7 and list(res.dropped) == [3]
    assert "(n = 7; left out for a missing cell: participant 3)" in analyze_trials(df, ["y"])["y"].text()
    full = rm_anova(df[df.participant != 3], "y")
    assert res.effect("condition").F == pytest.approx(full.effect("condition").F)


def test_bad_input_names_the_column():
    df = _data(n=4)
    with pytest.raises(StatsError, match="'nope'"):
        rm_anova(df, "nope")
    with pytest.raises(StatsError, match="more than one value"):
        rm_anova(pd.concat([df, df.iloc[:1]]), "y")
    with pytest.raises(StatsError, match="correction"):
        rm_anova(df, "y", correction="hf")
    with pytest.raises(ValueError):
        rm_anova(df.assign(y="x"), "y")
    inf = df.copy()
    inf.loc[5, "y"] = np.inf
    with pytest.raises(StatsError, match=r"value inf is not finite for participant=1, condition='FSC', direction='upward'"):
        rm_anova(inf, "y")


def _ratings(n=12, seed=0):
    rng = np.random.default_rng(seed)
    rows = []
    for s in range(n):
        for c, shift in zip(CONDS, (0, 2, 0), strict=True):
            rows.append((s, c, int(np.clip(round(rng.normal(3 + shift, 1)), 1, 7))))
    return pd.DataFrame(rows, columns=["participant", "condition", "value"])


def test_friedman_matches_scipy_and_kendalls_w():
    df = _ratings()
    res = friedman(df, "value")
    wide = df.pivot(index="participant", columns="condition", values="value")
    ref = st.friedmanchisquare(wide["NA"], wide["FSC"], wide["VSC"])
    assert res.chi2 == pytest.approx(ref.statistic) and res.p == pytest.approx(ref.pvalue)
    assert res.df == 2 and res.n == 12
    assert res.kendall_w == pytest.approx(ref.statistic / (12 * 2))
    assert res.text().startswith("\u03c72(2) = ")
    with pytest.raises(StatsError, match="3 or more"):
        friedman(df[df.condition != "VSC"], "value")


def _hand_friedman(wide):
    """Friedman's chi-squared with SPSS's tie correction, by hand."""
    n, k = wide.shape
    ranks = np.apply_along_axis(st.rankdata, 1, wide)
    r = ranks.sum(axis=0)
    chi = 12.0 / (n * k * (k + 1)) * (r ** 2).sum() - 3 * n * (k + 1)
    ties = sum((c ** 3 - c).sum() for c in (np.unique(row, return_counts=True)[1] for row in wide))
    return chi / (1 - ties / (n * (k ** 3 - k)))


def test_friedman_matches_a_hand_computation_with_ties():
    df = _ratings(n=11, seed=5)
    wide = df.pivot(index="participant", columns="condition", values="value")[CONDS].to_numpy(float)
    res = friedman(df, "value")
    chi = _hand_friedman(wide)
    assert res.chi2 == pytest.approx(chi, rel=1e-12)
    assert res.p == pytest.approx(st.chi2.sf(chi, 2), rel=1e-12)


def _hand_wilcoxon(x, y):
    """SPSS's Wilcoxon: zeros dropped, average ranks, tie-corrected variance, no continuity correction."""
    d = np.asarray(x, float) - np.asarray(y, float)
    d = d[d != 0]
    n = len(d)
    rk = st.rankdata(np.abs(d))
    t_plus = rk[d > 0].sum()
    _, counts = np.unique(np.abs(d), return_counts=True)
    var = n * (n + 1) * (2 * n + 1) / 24 - (counts ** 3 - counts).sum() / 48
    z = (t_plus - n * (n + 1) / 4) / np.sqrt(var)
    return n, min(t_plus, n * (n + 1) / 2 - t_plus), abs(z), 2 * st.norm.sf(abs(z))


def test_wilcoxon_is_asymptotic_like_spss():
    df = _ratings(n=10, seed=2)
    df.loc[(df.participant == 0) & (df.condition == "VSC"), "value"] = float(
        df.loc[(df.participant == 0) & (df.condition == "NA"), "value"].iloc[0])  # a zero difference
    ph = wilcoxon_pairwise(df, "value")
    wide = df.pivot(index="participant", columns="condition", values="value")
    checked = 0
    for _, r in ph.iterrows():
        x, y = wide[r["a"]], wide[r["b"]]
        if (x != y).sum() == 0:
            continue
        n, w, z, p = _hand_wilcoxon(x, y)
        assert r["n"] == n and r["W"] == pytest.approx(w) and abs(r["z"]) == pytest.approx(z, rel=1e-12)
        assert r["p_unc"] == pytest.approx(p, rel=1e-12)
        assert r["p_adj"] == pytest.approx(min(1.0, 3 * p), rel=1e-12)
        checked += 1
    assert checked == 3
    none = wilcoxon_pairwise(df, "value", adjust="none")
    assert (none["p_adj"] == none["p_unc"]).all()
    with pytest.raises(StatsError, match="adjust"):
        wilcoxon_pairwise(df, "value", adjust="holm")


def test_too_few_participants():
    small = _data(n=4, seed=9)
    res = rm_anova(small, "y")
    inter = res.effect("condition * direction")  # 4 df, 3 residual df: Mauchly undefined
    assert np.isnan(inter.sphericity_p) and inter.corrected
    assert not np.isnan(res.effect("condition").sphericity_p)
    with pytest.raises(StatsError, match="fewer than 2 participants"):
        rm_anova(_data(n=2).query("participant == 1"), "y")


def _no_error_variance(exact: bool) -> pd.DataFrame:
    """y = a[condition] + b[participant, direction]: the condition's error term (condition x participant) is zero."""
    rng = np.random.default_rng(3)
    a = {"NA": 3.0, "FSC": 1.0, "VSC": 0.0} if not exact else {"NA": 3, "FSC": 1, "VSC": 0}
    b = {(p, d): (rng.normal() if not exact else int(rng.integers(0, 4))) for p in range(1, 6) for d in DIRS}
    return pd.DataFrame([(p, c, d, a[c] + b[p, d]) for p in range(1, 6) for c in CONDS for d in DIRS],
                        columns=["participant", "condition", "direction", "y"])


@pytest.mark.parametrize("exact", [True, False])
def test_an_effect_without_error_variance_has_no_f_and_no_p(exact: bool) -> None:
    """Exactly zero (pingouin: F = inf, p = 0) or a rounding residue (F ~ 1e16, or negative): undefined."""
    res = rm_anova(_no_error_variance(exact), "y")
    cond = res.effect("condition")
    assert np.isnan(cond.F) and np.isnan(cond.p_unc) and np.isnan(cond.p_gg) and np.isnan(cond.p)
    assert cond.text() == "F(2,8) undefined (no variance)"
    assert np.isfinite(res.effect("direction").F)  # the effect that varies is still tested
    assert "no error variance" in " ".join(res.notes)
    # nothing significant is claimed, so no post-hoc family is run for it
    ph = posthoc(_no_error_variance(exact), "y", res)
    assert ph.empty or not (ph["factor"] == "condition").any()


def test_analyze_prints_undefined_not_inf(tmp_path) -> None:
    """`study analyze`: the table and the summary say undefined, never F = inf or p = 0.0000 for such an effect."""
    from typer.testing import CliRunner

    from aerohaptix.cli import app

    d = _no_error_variance(True).rename(columns={"y": "collision_events"})
    d["participant"] = [f"P{p:02d}" for p in d["participant"]]
    d.to_csv(tmp_path / "trials.csv", index=False)
    res = CliRunner().invoke(app, ["study", "analyze", str(tmp_path / "trials.csv"), "--metrics",
                                   "collision_events", "--out", str(tmp_path / "a")])
    assert res.exit_code == 0, res.output
    row = next(line for line in res.output.splitlines() if line.strip().startswith("│ condition ")
               or line.lstrip("│ ").startswith("condition "))
    assert "undefined" in row and "inf" not in row and "0.0000" not in row, row
    assert "condition: F(2,8) undefined (no variance)" in res.output
    summary = (tmp_path / "a" / "summary.md").read_text()
    assert "inf" not in summary and "undefined" in summary
    import json

    res = CliRunner().invoke(app, ["study", "analyze", str(tmp_path / "trials.csv"), "--metrics", "collision_events",
                                   "--json"])
    def no_nan(const: str):
        raise AssertionError(f"{const} in the JSON output")

    effects = json.loads(res.output, parse_constant=no_nan)["metrics"]["collision_events"]["effects"]
    cond = next(e for e in effects if e["source"] == "condition")
    assert cond["F"] is None and cond["p_unc"] is None


def test_the_contrast_anova_matches_pingouin_and_runs_with_two_participants() -> None:
    """The fallback for few participants gives pingouin's F, p and GG epsilon where pingouin runs (n = 6)."""
    import pingouin as pg

    from aerohaptix.study.stats import _contrast_anova

    d = _data(n=6, seed=2, inter=0.8)
    ref = pg.rm_anova(d, dv="y", within=["condition", "direction"], subject="participant", detailed=True)
    mine = _contrast_anova(d, "y", ("condition", "direction"), "participant").set_index("Source")
    for _, r in ref.iterrows():
        m = mine.loc[r["Source"]]
        assert m["F"] == pytest.approx(r["F"], rel=1e-9) and m["p_unc"] == pytest.approx(r["p_unc"], rel=1e-9)
        assert m["SS"] == pytest.approx(r["SS"], rel=1e-9)
        if np.isfinite(r["eps"]):
            assert m["eps"] == pytest.approx(r["eps"], rel=1e-9)
    one = pg.rm_anova(d[d["direction"] == "right"], dv="y", within="condition", subject="participant", detailed=True)
    m1 = _contrast_anova(d[d["direction"] == "right"], "y", ("condition",), "participant").iloc[0]
    assert m1["F"] == pytest.approx(one["F"].iloc[0], rel=1e-9) and m1["eps"] == pytest.approx(one["eps"].iloc[0])
    # two participants: pingouin fails; the ANOVA is still defined (error df 2, 2, 4), GG since Mauchly cannot run
    res = rm_anova(_data(n=2, seed=3), "y")
    cond = res.effect("condition")
    assert res.n == 2 and (cond.df1, cond.df2) == (2.0, 2.0) and np.isfinite(cond.F) and cond.corrected
    assert cond.eps == pytest.approx(0.5)  # rank-one covariance: the lower bound 1 / df1
