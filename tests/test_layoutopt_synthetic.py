"""Synthetic participants: bias model, seeding and the paper's spreads."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aerohaptix.layoutopt.body import ParametricBody, geometric_direction, initial_grid
from aerohaptix.layoutopt.dataset import mean_spreads, validate
from aerohaptix.layoutopt.synthetic import (
    SyntheticParticipant,
    angles_of,
    make_participants,
    synthesize_dataset,
    unit_vectors,
)

BODY = ParametricBody()
GRID = initial_grid(BODY)


def test_unbiased_participant_perceives_the_geometric_direction():
    u = SyntheticParticipant.unbiased()
    th, ph = u.perceive(BODY, GRID.positions, rng=1)
    assert np.allclose(unit_vectors(th, ph), geometric_direction(BODY, GRID.positions))


def test_midline_attraction_and_elevation_compression():
    base = SyntheticParticipant.unbiased()
    biased = SyntheticParticipant(midline_attraction=0.4, elevation_compression=0.7)
    t0, p0 = angles_of(base.mean_direction(BODY, GRID.positions))
    t1, p1 = angles_of(biased.mean_direction(BODY, GRID.positions))
    # azimuth drawn towards the sagittal midline (0 or pi): |sin phi| shrinks
    # (fixed points: straight ahead, behind and the two sides)
    between = (np.abs(np.sin(p0)) > 0.05) & (np.abs(np.sin(p0)) < 0.99)
    assert between.sum() >= 24
    assert np.all(np.abs(np.sin(p1[between])) < np.abs(np.sin(p0[between])))
    assert np.allclose(np.sin(p1[~between]), np.sin(p0[~between]), atol=0.05)
    # elevations compressed towards the horizon
    assert np.all(np.abs(math.pi / 2 - t1) <= np.abs(math.pi / 2 - t0) + 1e-12)
    assert np.allclose(math.pi / 2 - t1, 0.7 * (math.pi / 2 - t0))


def test_noise_is_seeded_and_spread():
    p = SyntheticParticipant(noise_theta=0.2, noise_phi=0.2)
    a = p.perceive(BODY, np.repeat(GRID.positions[6:7], 400, axis=0), rng=5)
    b = p.perceive(BODY, np.repeat(GRID.positions[6:7], 400, axis=0), rng=5)
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    assert 0.15 < np.std(a[0]) < 0.25
    assert np.all((a[0] >= 0) & (a[0] <= math.pi)) and np.all(np.abs(a[1]) <= math.pi)


def test_dataset_follows_the_schema_and_protocol():
    people = make_participants(2, seed=3)
    df = synthesize_dataset(people, BODY, repetitions=5, seed=3)
    validate(df)
    assert len(df) == 2 * 46 * 5
    counts = df.groupby(["participant", "actuator"]).size()
    assert (counts == 5).all()
    assert df.groupby("participant")["time"].apply(lambda t: t.is_monotonic_increasing).all()
    again = synthesize_dataset(make_participants(2, seed=3), BODY, repetitions=5, seed=3)
    assert df.equals(again)


def test_defaults_reproduce_the_papers_spreads():
    df = synthesize_dataset(make_participants(10, seed=0), BODY, seed=0)
    sd_theta, sd_phi = mean_spreads(df)
    assert sd_theta == pytest.approx(0.18, abs=0.03)
    assert sd_phi == pytest.approx(0.53, abs=0.08)


@pytest.mark.parametrize("kw", [{"midline_attraction": 1.0}, {"elevation_compression": 0.0},
                                {"noise_theta": -0.1}, {"phi_offset": float("nan")}])
def test_bad_participant_parameters(kw):
    with pytest.raises(ValueError, match=next(iter(kw))):
        SyntheticParticipant(**kw)
