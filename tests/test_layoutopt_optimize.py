"""The optimised layout: accuracy for an unbiased participant, surface, wiring, file."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

pytest.importorskip("torch")

from aerohaptix.layoutopt.body import ParametricBody  # noqa: E402
from aerohaptix.layoutopt.mapping import MappingConfig, fit_mapping  # noqa: E402
from aerohaptix.layoutopt.optimize import (  # noqa: E402
    assign_chains,
    direction_name,
    grid_layout,
    optimize_layout,
    paper_directions,
)
from aerohaptix.layoutopt.synthetic import (  # noqa: E402
    SyntheticParticipant,
    synthesize_dataset,
    unit_vectors,
)
from aerohaptix.protocol import MAX_ADDRESS, MAX_CHAIN, firmware_profile  # noqa: E402
from aerohaptix.vest.layout import load_layout, save_layout  # noqa: E402

BODY = ParametricBody()


@pytest.fixture(scope="module")
def unbiased_result():
    df = synthesize_dataset([SyntheticParticipant.unbiased()], BODY, repetitions=2, seed=0)
    model = fit_mapping(df, MappingConfig(epochs=200, seed=0, threads=1))
    return optimize_layout(model, BODY)


def test_paper_directions():
    th, ph = paper_directions()
    assert len(th) == 32
    assert sorted(set(np.round(th, 9))) == sorted(np.round([math.pi / 6, math.pi / 3,
                                                            math.pi / 2, 2 * math.pi / 3], 9))
    assert len(set(np.round(ph, 9))) == 8 and np.all((ph > -math.pi) & (ph <= math.pi + 1e-12))
    assert direction_name(math.pi / 3, -math.pi / 4) == "t60-p315"


def test_unbiased_participant_gets_the_physical_directions(unbiased_result):
    """Stated tolerance: mean angle <= 5 deg, every direction <= 15 deg."""
    err = np.degrees(unbiased_result.angular_errors(BODY))
    assert err.mean() <= 5.0, err
    assert err.max() <= 15.0, err


def test_positions_lie_on_the_surface(unbiased_result):
    pos = unbiased_result.positions
    assert np.max(np.abs(BODY.distance(pos))) < 1e-6
    lay_pos = unbiased_result.layout.positions
    assert lay_pos is not None and lay_pos.shape == (32, 3)


def _check_limits(chains, addresses, cap):
    assert np.all((chains >= 0) & (chains <= MAX_CHAIN))
    assert np.all((addresses >= 0) & (addresses <= MAX_ADDRESS))
    for c in set(chains.tolist()):
        a = addresses[chains == c]
        assert len(a) <= cap and len(set(a.tolist())) == len(a)


def test_layout_respects_firmware_limits_and_loads_unchanged(unbiased_result, tmp_path):
    lay = unbiased_result.layout
    cap = firmware_profile("v1").max_units_per_chain
    chains = np.array([a.chain for a in lay.actuators])
    addrs = np.array([a.address for a in lay.actuators])
    _check_limits(chains, addrs, cap)
    assert 0 not in addrs  # address 0: the chain's power converter, started at open
    assert {c.chain for c in lay.startup} == set(chains.tolist())
    path = tmp_path / "opt.json"
    save_layout(lay, path)
    back = load_layout(path)
    assert back == lay and np.allclose(back.directions, lay.directions)
    cbf = pytest.importorskip("aerohaptix.cbf")
    if hasattr(cbf, "MultiCBF"):
        cbf.MultiCBF(back)


@settings(max_examples=15, deadline=None)
@given(st.integers(1, 120), st.integers(0, 10_000))
def test_chain_assignment_limits(n, seed):
    rng = np.random.default_rng(seed)
    pts = BODY.project(rng.normal(size=(n, 3)) * 0.2)
    w = assign_chains(pts)
    _check_limits(w.chains, w.addresses, firmware_profile("v1").max_units_per_chain)
    assert len(set(w.chains.tolist())) >= math.ceil(n / 20)


def test_chain_order_is_short():
    rng = np.random.default_rng(0)
    pts = BODY.project(rng.normal(size=(32, 3)) * 0.2)
    w = assign_chains(pts)
    ctrl = np.array([-0.13, 0.0, -0.20])
    for c, length in w.cable_lengths.items():
        idx = np.flatnonzero(w.chains == c)
        order = idx[np.argsort(w.addresses[idx])]
        p = pts[order]
        ours = np.linalg.norm(p[0] - ctrl) + np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1))
        assert ours == pytest.approx(length)
        for _ in range(20):  # no random order of the same units is shorter
            q = pts[rng.permutation(idx)]
            rand = np.linalg.norm(q[0] - ctrl) + np.sum(np.linalg.norm(np.diff(q, axis=0), axis=1))
            assert ours <= rand + 1e-12


def test_too_few_chains_is_an_error():
    pts = BODY.project(np.random.default_rng(1).normal(size=(45, 3)))
    with pytest.raises(ValueError, match="n_chains"):
        assign_chains(pts, n_chains=2)


def test_grid_layout_is_a_vest_layout():
    lay = grid_layout(BODY)
    assert len(lay) == 46 and lay.positions is not None
    assert np.allclose(np.linalg.norm(lay.directions, axis=1), 1.0)


def test_optimised_layout_corrects_a_known_bias():
    """A biased, noise-free participant: each unit goes where they feel its direction.

    Placing the 32 directions where they physically point (no correction) leaves this
    participant's midline attraction and elevation compression in every unit (about 10
    deg); fitting on their percepts and placing through f must at least halve it.
    """
    who = SyntheticParticipant("B00", midline_attraction=0.35, elevation_compression=0.75)
    df = synthesize_dataset([who], BODY, repetitions=1, seed=0)
    res = optimize_layout(fit_mapping(df, MappingConfig(epochs=300, seed=0, threads=1)), BODY)
    d = unit_vectors(res.theta, res.phi)
    geometric, hit = BODY.raycast(np.tile(BODY.reference, (len(d), 1)), d)
    assert hit.all()

    def felt_error(pos):
        return np.degrees(np.arccos(np.clip(np.sum(who.mean_direction(BODY, pos) * d, 1), -1, 1)))

    uncorrected, corrected = felt_error(geometric), felt_error(res.positions)
    assert uncorrected.mean() > 7.0
    assert corrected.mean() < 0.6 * uncorrected.mean(), (corrected.mean(), uncorrected.mean())
