"""Effect sizes over seeds (robustness.csv) and the power analysis (`study power`): numbers and files."""

import json
import math

import numpy as np
import pandas as pd
import pytest
from scipy import stats
from typer.testing import CliRunner

from aerohaptix.study import power as pw
from aerohaptix.study import sensitivity as sens
from aerohaptix.study.cli import app
from aerohaptix.study.design import make_plan
from aerohaptix.study.robustness import EFFECT_COLUMNS, effect_table, hypothesis_table
from test_study_sensitivity import _table as _sens_table

runner = CliRunner()


def _table(n=12, seed=0, h1=1.0, h2=1.0, noise=0.6):
    """The sensitivity tests' synthetic trials table (VSC-NA effect h1, forward-other h2), noisier by default."""
    return _sens_table(n=n, seed=seed, h1=h1, h2=h2, noise=noise)


def _seed_tests(seeds, **kw):
    parts = []
    for s in seeds:
        t = sens.hypothesis_tests(_table(seed=s, **kw))
        t.insert(0, "seed", s)
        parts.append(t)
    return pd.concat(parts, ignore_index=True)


def test_effect_table_by_hand():
    from statsmodels.stats.proportion import proportion_confint

    tests = _seed_tests(range(100, 105), h1=0.3, h2=0.5)
    eff = effect_table(tests)
    assert list(eff.columns[:6]) == list(EFFECT_COLUMNS)
    assert len(eff) == len(sens.TESTS) and list(eff["test"]) == list(dict.fromkeys(tests["test"]))
    for _, r in eff.iterrows():
        g = tests[tests["test"] == r["test"]]
        dz = g["dz"].to_numpy()
        assert r["effect_dz"] == pytest.approx(dz.mean())
        lo, hi = stats.t.interval(0.95, len(dz) - 1, loc=dz.mean(), scale=stats.sem(dz))
        assert (r["ci_low"], r["ci_high"]) == pytest.approx((lo, hi))
        k = int((g["verdict"] == "holds").sum())
        assert r["holds"] == k and r["n_seeds"] == 5
        assert (r["holds_low"], r["holds_high"]) == pytest.approx(proportion_confint(k, 5, method="wilson"))
        assert r["ci_low"] <= r["effect_dz"] <= r["ci_high"]
        assert 0.0 <= r["np2_low"] <= r["np2"] <= r["np2_high"] <= 1.0
        assert r["dz_p2_5"] <= r["effect_dz"] <= r["dz_p97_5"]
    verdicts = pd.DataFrame([{"seed": s, **sens.hypothesis_verdicts(g)} for s, g in tests.groupby("seed")])
    hyp = hypothesis_table(verdicts)
    assert set(hyp["hypothesis"]) == set(sens.HYPOTHESES)
    assert (hyp[["holds", "partly", "not significant", "reversed", "untestable"]].sum(axis=1) == 5).all()


def test_subsamples_of_whole_groups_keep_the_design_balanced():
    plan = make_plan(24, seed=5)
    order = pw.subsample_order(plan, 17)
    assert sorted(order) == list(range(1, 25)) and order != list(range(1, 25))
    assert order == pw.subsample_order(plan, 17) and order != pw.subsample_order(plan, 18)
    by_id = {p.participant: p for p in plan.participants}
    for n in (6, 12, 18):
        chosen = [by_id[i] for i in order[:n]]
        seq = pd.Series([p.sequence for p in chosen]).value_counts()
        assert len(seq) == 6 and (seq == n // 6).all()  # every condition order equally often
        for d in plan.directions:  # every condition flies every map of a direction equally often
            cm = pd.crosstab(pd.Series([s.condition for p in chosen for s in p.trials if s.direction == d]),
                             pd.Series([s.map for p in chosen for s in p.trials if s.direction == d]))
            assert (cm.to_numpy() == n // 3).all(), (n, d, cm)


def test_n_for_power_interpolates_or_says_not_reached():
    ns = np.array([6.0, 12.0, 18.0, 24.0])
    assert pw._n_for_power(ns, np.array([0.2, 0.6, 0.9, 1.0]), 0.8) == (pytest.approx(16.0), 18.0)
    assert pw._n_for_power(ns, np.array([0.85, 0.9, 0.9, 1.0]), 0.8) == (6.0, 6.0)
    n80, first = pw._n_for_power(ns, np.array([0.1, 0.2, 0.3, 0.79]), 0.8)
    assert math.isnan(n80) and math.isnan(first)
    with pytest.raises(ValueError, match="participants"):
        pw._check_ns([6, 2])
    with pytest.raises(ValueError, match="once"):
        pw._check_ns([6, 6])


def test_power_analysis_subsamples_one_pool_per_seed(monkeypatch, tmp_path):
    """Flights replaced by tables with a known effect: power grows with N, each study uses N participants."""
    calls = []

    def fake_run(studies, **kw):
        calls.append([(s.seed, len(s.plan.participants)) for s in studies])
        return [_table(n=len(s.plan.participants), seed=s.seed, h1=0.35, h2=0.8, noise=0.8) for s in studies]

    monkeypatch.setattr(sens, "_run_studies", fake_run)
    res = pw.power_analysis((4, 8, 16), 6, seed=500, quick=True)
    assert calls == [[(500 + i, 16) for i in range(6)]]  # one pool of the largest N per seed, one sweep
    st_ = res.studies
    assert set(st_["n"]) == {4, 8, 16} and len(st_) == 3 * 6 * len(sens.TESTS)
    assert (st_["participants"] == st_["n"]).all()
    tab = res.table()
    assert list(tab.columns[:5]) == list(pw.POWER_COLUMNS)
    for _, r in tab.iterrows():
        g = st_[(st_["n"] == r["n"]) & (st_["test"] == r["test"])]
        k = int((g["verdict"] == "holds").sum())
        assert r["power"] == k / 6 and r["ci_low"] <= r["power"] <= r["ci_high"]
    curve = tab[tab["test"] == "H2: collision_events forward < upward"].sort_values("n")["power"].to_numpy()
    assert curve[0] < curve[-1] and curve[-1] > 0.8
    summ = res.summary().set_index("test")
    from aerohaptix.study.effects import min_detectable_dz

    np.testing.assert_allclose(summ["mde_dz"], min_detectable_dz(12, alpha=0.05 / 3))
    np.testing.assert_allclose(summ["mde_raw"], summ["mde_dz"] * summ["sd_diff"])
    sd = res.studies[res.studies["n"] == 16].groupby("test", sort=False)["sd_diff"].apply(
        lambda s: np.sqrt(np.mean(s ** 2)))
    np.testing.assert_allclose(summ.loc[sd.index, "sd_diff"], sd)
    written = pw.write_power_report(res, tmp_path)
    assert list(pd.read_csv(written["csv"]).columns) == list(pw.POWER_COLUMNS)
    assert written["figure"].read_text().lstrip().startswith("<?xml") and "<svg" in written["figure"].read_text()
    md = written["markdown"].read_text()
    assert "Wilson" in md and "not people" in md and "n80" in md


def test_power_command_writes_its_table_and_figure(tmp_path, capsys):
    out = tmp_path / "pw"
    res = runner.invoke(app, ["power", "--out", str(out), "-n", "3,4", "--seeds", "2", "--seed", "31",
                              "--quick", "--max-time", "8", "--json"])
    assert res.exit_code == 0, res.output
    data = json.loads(res.stdout[res.stdout.index("{"):])
    assert {r["n"] for r in data["power"]} == {3, 4}
    tab = pd.read_csv(out / "power.csv", keep_default_na=False)
    assert list(tab.columns) == ["n", "test", "power", "ci_low", "ci_high"]
    assert len(tab) == 2 * len(sens.TESTS) and tab["power"].between(0, 1).all()
    assert ((tab["ci_low"] <= tab["power"]) & (tab["power"] <= tab["ci_high"])).all()
    assert "<svg" in (out / "power.svg").read_text()
    studies = pd.read_csv(out / "power_studies.csv", keep_default_na=False)
    assert sorted(set(studies["seed"])) == [31, 32]
    from aerohaptix.cli import main

    assert main(["study", "power", "--out", str(out), "-n", "3,4", "--seeds", "2", "--quick"]) == 2
    assert "exists; give --force" in capsys.readouterr().err
    for args, msg in ((["-n", "2,6"], "--participants"), (["-n", "6,x"], "--participants"),
                      (["--seeds", "0"], "--seeds")):
        bad = runner.invoke(app, ["power", "--out", str(tmp_path / "b"), "--quick", *args])
        assert bad.exit_code == 2 and msg in bad.output.strip().splitlines()[-1], (args, bad.output)
