"""Questionnaires: verbatim texts, TLX scoring, the long-format schema and its errors, Friedman analysis."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from scipy import stats as st

from aerohaptix.study.questionnaires import (
    LIKERT_QUESTIONS,
    TLX_SUBSCALES,
    QuestionnaireError,
    analyze_questionnaires,
    load_responses,
    raw_tlx,
    tlx_scores,
    validate_responses,
    weighted_tlx,
)

PAPER = Path("/work/shared/reference/aerohaptix-paper.tex")


def _responses(n=8, seed=0, weights=False):
    rng = np.random.default_rng(seed)
    rows = []
    for p in range(1, n + 1):
        for c, shift in (("NA", 0), ("FSC", 25), ("VSC", 5)):
            for s in TLX_SUBSCALES:
                rows.append((p, c, "", f"tlx_{s}", int(np.clip(5 * round((30 + shift + rng.normal(0, 12)) / 5), 0, 100))))
            if weights:
                for s, w in zip(TLX_SUBSCALES, (5, 4, 3, 2, 1, 0), strict=True):
                    rows.append((p, c, "", f"tlx_weight_{s}", w))
            for q in LIKERT_QUESTIONS:
                rows.append((p, c, "", q, int(np.clip(round(4 + (c == "VSC") * 1.5 + rng.normal()), 1, 7))))
            for d in ("forward", "right", "upward"):
                rows.append((p, c, d, "sa_haptic", int(rng.integers(0, 4))))
    return pd.DataFrame(rows, columns=["participant", "condition", "direction", "item", "value"])


@pytest.mark.skipif(not PAPER.exists(), reason="paper source not available")
def test_likert_texts_are_verbatim_from_the_paper():
    tex = PAPER.read_text()
    for text in LIKERT_QUESTIONS.values():
        assert f"\\item {text}" in tex


def test_tlx_scoring():
    assert raw_tlx([10, 20, 30, 40, 50, 60]) == 35.0
    assert weighted_tlx([10, 20, 30, 40, 50, 60], [5, 4, 3, 2, 1, 0]) == pytest.approx(
        (50 + 80 + 90 + 80 + 50) / 15)
    with pytest.raises(QuestionnaireError, match="sum"):
        weighted_tlx([0] * 6, [1] * 6)
    d = validate_responses(_responses(n=3, weights=True))
    scores = tlx_scores(d)
    assert len(scores) == 9
    r = scores.iloc[0]
    ratings = [r[f"tlx_{s}"] for s in TLX_SUBSCALES]
    assert r["raw_tlx"] == pytest.approx(raw_tlx(ratings))
    assert r["weighted_tlx"] == pytest.approx(weighted_tlx(ratings, [5, 4, 3, 2, 1, 0]))


def _error(df, **kw):
    with pytest.raises(QuestionnaireError) as info:
        validate_responses(df, source="answers.csv", **kw)
    return str(info.value)


def test_schema_errors_name_row_and_field():
    good = _responses(n=2)
    assert len(validate_responses(good)) == len(good)
    bad = good.copy()
    bad.loc[1, "value"] = 42
    msg = _error(bad)
    assert msg.startswith("answers.csv: row 3: field 'value': tlx_physical expects 0..100 in steps of 5, got 42")
    bad = good.copy()
    bad.loc[6, "value"] = 8
    assert "row 8: field 'value': control_q1 expects an integer 1..7, got 8" in _error(bad)
    bad = good.copy()
    bad.loc[0, "item"] = "tlx_fun"
    assert "row 2: field 'item': unknown item 'tlx_fun'" in _error(bad)
    bad = good.copy()
    bad.loc[0, "condition"] = "XYZ"
    assert "row 2: field 'condition'" in _error(bad)
    bad = good.copy()
    bad.loc[10, "direction"] = ""
    assert "row 12: field 'direction': item sa_haptic needs" in _error(bad)
    bad = good.copy()
    bad.loc[0, "direction"] = "right"
    assert "row 2: field 'direction'" in _error(bad)
    dup = pd.concat([good, good.iloc[[4]]], ignore_index=True)
    assert f"row {len(dup) + 1}: field 'item': tlx_effort answered twice" in _error(dup)
    assert "column 'value': missing" in _error(good.drop(columns="value"))
    w = _responses(n=1, weights=True)
    w.loc[w["item"] == "tlx_weight_mental", "value"] = 4
    assert "sum to 15" in _error(w)


def test_csv_round_trip_keeps_condition_na(tmp_path):
    df = _responses(n=2)
    path = tmp_path / "answers.csv"
    df.to_csv(path, index=False)
    back = load_responses(path)
    assert set(back["condition"]) == {"NA", "FSC", "VSC"}
    assert (back["value"].to_numpy() == df["value"].to_numpy()).all()
    text = path.read_text().splitlines()
    text[3] = text[3].rsplit(",", 1)[0] + ",abc"
    path.write_text("\n".join(text))
    with pytest.raises(QuestionnaireError, match=r"answers.csv: row 4: field 'value'"):
        load_responses(path)


def test_friedman_and_wilcoxon_of_the_items():
    d = validate_responses(_responses(n=12, seed=3))
    res = analyze_questionnaires(d)
    assert set(res) >= {f"tlx_{s}" for s in TLX_SUBSCALES} | {"raw_tlx"} | set(LIKERT_QUESTIONS)
    scores = tlx_scores(d).pivot(index="participant", columns="condition", values="tlx_physical")
    ref = st.friedmanchisquare(scores["NA"], scores["FSC"], scores["VSC"])
    assert res["tlx_physical"].friedman.chi2 == pytest.approx(ref.statistic)
    assert res["tlx_physical"].friedman.p == pytest.approx(ref.pvalue)
    # FSC was made clearly more demanding: Friedman significant, Wilcoxon post-hoc computed
    assert res["raw_tlx"].friedman.p < 0.05 and len(res["raw_tlx"].posthoc) == 3
    assert "Wilcoxon" in res["raw_tlx"].text()
    ns = [r for r in res.values() if r.friedman.p >= 0.05]
    assert all(r.posthoc.empty for r in ns)
    with pytest.raises(QuestionnaireError, match="adjust.*'holm'"):  # refused even with nothing significant
        analyze_questionnaires(d, adjust="holm", alpha=0.0)


def test_situational_awareness_anova_over_haptic_conditions():
    from aerohaptix.study.questionnaires import analyze_sa

    d = _responses(n=12, seed=4)
    vsc = (d["item"] == "sa_haptic") & (d["condition"] == "VSC")
    d.loc[vsc, "value"] = d.loc[vsc, "value"] + 3
    res = analyze_sa(validate_responses(d))
    cond = res.anova.effect("condition")
    assert (cond.df1, cond.df2) == (1, 11)  # FSC vs VSC, as the paper's F(1,11)
    assert cond.p < 0.05 and cond.text().startswith("F(1,11) = ")
    with pytest.raises(QuestionnaireError, match="item"):
        analyze_sa(d, item="tlx_mental")


def test_cli_analyzes_questionnaires(tmp_path):
    from typer.testing import CliRunner

    from aerohaptix.study.cli import app

    answers = tmp_path / "answers.csv"
    _responses(n=12, seed=5).to_csv(answers, index=False)
    trials = tmp_path / "trials.csv"
    rng = np.random.default_rng(0)
    pd.DataFrame([{"participant": p, "condition": c, "direction": d, "distance_m": 50 + rng.normal(),
                   "collision_events": int(rng.poisson(2)), "input_disagreement": 1 + rng.normal(0, 0.1)}
                  for p in range(12) for c in ("NA", "FSC", "VSC") for d in ("forward", "right", "upward")]
                 ).to_csv(trials, index=False)
    res = CliRunner().invoke(app, ["analyze", str(trials), "--questionnaires", str(answers)])
    assert res.exit_code == 0, res.output
    assert "raw_tlx: \u03c72(2) = " in res.output and "situational awareness" in res.output
    bad = pd.read_csv(answers, keep_default_na=False)
    bad.loc[0, "value"] = 3
    bad.to_csv(answers, index=False)
    res = CliRunner().invoke(app, ["analyze", str(trials), "--questionnaires", str(answers)])
    assert res.exit_code == 2 and "row 2: field 'value'" in res.output
