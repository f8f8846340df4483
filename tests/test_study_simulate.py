"""A simulated study: one row per participant x condition x direction, Latin-square order, deterministic by seed."""

import pandas as pd
import pytest

from aerohaptix.study.design import make_plan
from aerohaptix.study.simulate import (
    TRIAL_COLUMNS,
    TrialsError,
    load_trials,
    save_trials,
    simulate_study,
)

SHORT = {"max_time": 20.0, "tunnel_length": 10.0, "scene_config": {"n_obstacles": 3, "along_range": (3.0, 8.0)}}


@pytest.fixture(scope="module")
def study():
    calls = []
    df = simulate_study(3, seed=11, progress=lambda d, t: calls.append((d, t)), **SHORT)
    return df, calls


def test_rows_follow_the_plan(study):
    df, calls = study
    assert list(df.columns) == list(TRIAL_COLUMNS)
    assert len(df) == 27 and calls[-1] == (27, 27) and len(calls) == 27
    assert not df.duplicated(["participant", "condition", "direction"]).any()
    plan = make_plan(3, seed=11)
    for p in plan.participants:
        rows = df[df.participant == p.participant].sort_values("index")
        assert list(rows["condition"]) == [s.condition for s in p.trials]
        assert list(rows["map_seed"]) == [s.map_seed for s in p.trials]
        assert rows["operator_seed"].nunique() == 1
    assert df.groupby("participant")["operator_seed"].first().nunique() == 3
    assert df["trial_seed"].nunique() == 27
    assert (df["distance_m"] > 0).all() and (df["frames"] > 0).all()
    assert df["collision_events"].dtype.kind == "i"


def test_deterministic_by_seed_whatever_the_workers(study):
    df, _ = study
    again = simulate_study(3, seed=11, workers=2, **SHORT)
    pd.testing.assert_frame_equal(df, again)
    other = simulate_study(3, seed=12, **SHORT)
    assert not df[["distance_m", "input_disagreement"]].equals(other[["distance_m", "input_disagreement"]])


def test_save_and_load(study, tmp_path):
    df, _ = study
    for name in ("t.csv", "t.parquet"):
        back = load_trials(save_trials(df, tmp_path / name))
        assert set(back["condition"]) == {"NA", "FSC", "VSC"}  # "NA" is not a missing value
        pd.testing.assert_frame_equal(back[["distance_m", "collision_events"]], df[["distance_m", "collision_events"]])
    df.drop(columns="direction").to_csv(tmp_path / "bad.csv", index=False)
    with pytest.raises(TrialsError, match="bad.csv: column 'direction': missing"):
        load_trials(tmp_path / "bad.csv")
    bad = df.copy().astype({"distance_m": object})
    bad.loc[4, "distance_m"] = "far"
    bad.to_csv(tmp_path / "bad2.csv", index=False)
    with pytest.raises(TrialsError, match=r"bad2.csv: row 6: field 'distance_m': expected a number, got 'far'"):
        load_trials(tmp_path / "bad2.csv")


def test_bad_arguments():
    with pytest.raises(TrialsError, match="workers"):
        simulate_study(1, seed=0, workers=0, **SHORT)
    with pytest.raises(TrialsError, match="conditions"):
        simulate_study(1, seed=0, conditions=("NA", "XX", "VSC"), **SHORT)
    with pytest.raises(ValueError, match="preset"):
        simulate_study(1, seed=0, preset="nope", **SHORT)
    with pytest.raises(TrialsError, match="plan"):
        simulate_study(2, seed=0, plan=make_plan(3, seed=0), **SHORT)


@pytest.mark.slow
def test_paper_sized_study_is_the_same_on_two_workers_and_analyses():
    from aerohaptix.study.stats import analyze_trials

    one = simulate_study(12, seed=1)
    two = simulate_study(12, seed=1, workers=2)
    pd.testing.assert_frame_equal(one, two)
    res = analyze_trials(one)
    assert {e.source for e in res["collision_events"].anova.effects} == {
        "condition", "direction", "condition * direction"}
    assert res["distance_m"].anova.n == 12
