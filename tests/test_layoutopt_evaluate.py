"""Coverage evaluation and the figures."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aerohaptix.layoutopt.body import ParametricBody, geometric_direction, initial_grid
from aerohaptix.layoutopt.evaluate import coverage, data_perceivers, sphere_directions
from aerohaptix.layoutopt.optimize import grid_layout
from aerohaptix.layoutopt.synthetic import (
    SyntheticParticipant,
    make_participants,
    synthesize_dataset,
)

BODY = ParametricBody()


def test_sphere_directions_are_unit_and_capped():
    d = sphere_directions(500, theta_max=3 * math.pi / 4)
    assert np.allclose(np.linalg.norm(d, axis=1), 1.0)
    assert np.all(d[:, 2] >= math.cos(3 * math.pi / 4) - 1e-9)
    assert 450 <= len(d) <= 550
    full = sphere_directions(400, theta_max=math.pi)
    assert abs(full.mean(axis=0)).max() < 0.01


def test_unbiased_participant_has_zero_error_at_actuator_directions():
    lay = grid_layout(BODY)
    res = coverage({"uniform": lay}, BODY, [SyntheticParticipant.unbiased()],
                   directions=lay.directions)
    assert np.allclose(res.errors["uniform"], 0.0, atol=1e-6)
    biased = SyntheticParticipant(midline_attraction=0.5, elevation_compression=0.7)
    res2 = coverage({"uniform": lay}, BODY, [biased], directions=lay.directions)
    assert res2.errors["uniform"].mean() > math.radians(5)
    t = res2.table()
    assert list(t.columns) == ["layout", "mean_deg", "median_deg", "p90_deg", "max_deg"]


def test_data_perception_is_exact_at_the_study_positions():
    people = make_participants(2, seed=2)
    df = synthesize_dataset(people, BODY, repetitions=3, seed=2)
    per = data_perceivers(df)
    assert [p.participant for p in per] == ["S00", "S01"]
    g = initial_grid(BODY).positions
    got = per[0].mean_direction(BODY, g)
    sub = df[df["participant"] == "S00"]
    for act in (0, 20, 45):
        rows = sub[sub["actuator"] == act]
        th, ph = rows["theta"].to_numpy(), rows["phi"].to_numpy()
        v = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], 1).mean(0)
        assert np.allclose(got[act], v / np.linalg.norm(v), atol=1e-3)
    assert np.all(np.sum(got * geometric_direction(BODY, g), axis=1) > 0.3)


def test_coverage_needs_positions_and_participants():
    lay = grid_layout(BODY)
    with pytest.raises(ValueError, match="held-out"):
        coverage({"u": lay}, BODY, [])


def test_figures_are_written(tmp_path):
    from aerohaptix.layoutopt.plot import plot_coverage, plot_layout, plot_perceived

    lay = grid_layout(BODY)
    df = synthesize_dataset(make_participants(1, seed=0), BODY, repetitions=2, seed=0)
    res = coverage({"uniform": lay}, BODY, make_participants(2, seed=5),
                   sphere_directions(300))
    paths = [tmp_path / "layout.png", tmp_path / "cov.png", tmp_path / "per.png"]
    plot_layout(BODY, initial_grid(BODY), lay, paths[0])
    plot_coverage(res, {"uniform": lay}, paths[1])
    plot_perceived(df, paths[2])
    for p in paths:
        assert p.stat().st_size > 10_000 and p.read_bytes()[:4] == b"\x89PNG"
