"""Synthetic participants: bias model, seeding and the paper's spreads."""

from __future__ import annotations

import math

import numpy as np
import pytest

from aerohaptix.layoutopt.body import ParametricBody, geometric_direction, initial_grid
from aerohaptix.layoutopt.dataset import mean_spreads, validate
from aerohaptix.layoutopt.synthetic import (
    PopulationModel,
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


def _spreads(population=None, seeds=range(6)):
    """Mean (theta SD, phi circular SD) of 10-participant x 46 x 5 studies over seeds."""
    r = [mean_spreads(synthesize_dataset(make_participants(10, seed=s, population=population),
                                         BODY, GRID.positions, seed=s)) for s in seeds]
    return tuple(np.mean(r, axis=0))


def _near_paper(sd_theta, sd_phi):
    # one seed varies by SD 0.012 / 0.036 rad; the mean of six by about 0.005 / 0.015
    return abs(sd_theta - 0.18) < 0.015 and abs(sd_phi - 0.53) < 0.04


def test_defaults_reproduce_the_papers_spreads():
    sd_theta, sd_phi = _spreads()
    assert _near_paper(sd_theta, sd_phi), (sd_theta, sd_phi)
    one = mean_spreads(synthesize_dataset(make_participants(10, seed=0), BODY, seed=0))
    assert one == pytest.approx((0.18, 0.53), abs=0.05)


@pytest.mark.parametrize("kw", [{"noise_theta": 0.24}, {"noise_phi": 0.63},
                                {"noise_theta": 0.11, "noise_phi": 0.3}])
def test_the_spread_check_fails_for_other_noise(kw):
    """The check above is not vacuous: 1.5x (or 0.7x) the trial noise leaves its band."""
    assert not _near_paper(*_spreads(PopulationModel(**kw)))


@pytest.mark.parametrize("kw", [{"midline_attraction": 1.0}, {"elevation_compression": 0.0},
                                {"noise_theta": -0.1}, {"phi_offset": float("nan")}])
def test_bad_participant_parameters(kw):
    with pytest.raises(ValueError, match=next(iter(kw))):
        SyntheticParticipant(**kw)
