"""The inverse-mapping MLP: fitting, seeding, the model file, personalisation."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

pytest.importorskip("torch")

from aerohaptix.layoutopt.body import ParametricBody, initial_grid  # noqa: E402
from aerohaptix.layoutopt.mapping import (  # noqa: E402
    MappingConfig,
    MappingError,
    dataset_hash,
    fit_mapping,
    load_model,
    total_variation,
)
from aerohaptix.layoutopt.synthetic import (  # noqa: E402
    SyntheticParticipant,
    make_participants,
    synthesize_dataset,
)

BODY = ParametricBody()
GRID = initial_grid(BODY)
DATA = synthesize_dataset(make_participants(2, seed=4), BODY, repetitions=2, seed=4)
CFG = MappingConfig(epochs=60, seed=7, aggregate="trials", threads=1)


def test_fit_is_seeded_and_reduces_the_loss():
    a = fit_mapping(DATA, CFG)
    b = fit_mapping(DATA, CFG)
    th, ph = np.array([0.5, 1.5, 2.0]), np.array([0.0, 2.0, -3.0])
    assert np.array_equal(a.predict(th, ph), b.predict(th, ph))
    assert a.history[-1]["loss"] < a.history[0]["loss"]
    c = fit_mapping(DATA, MappingConfig(epochs=60, seed=8, aggregate="trials", threads=1))
    assert not np.allclose(a.predict(th, ph), c.predict(th, ph))


def test_total_variation_term_smooths():
    plain = fit_mapping(DATA, MappingConfig(epochs=150, lam=0.0, aggregate="trials", threads=1))
    smooth = fit_mapping(DATA, MappingConfig(epochs=150, lam=0.5, aggregate="trials", threads=1))
    th, ph = DATA["theta"].to_numpy(), DATA["phi"].to_numpy()
    assert total_variation(smooth, th, ph) < 0.8 * total_variation(plain, th, ph)
    assert plain.history[-1]["tv"] == 0.0 and smooth.history[-1]["tv"] > 0


def test_sincos_encoding_has_no_seam():
    m = fit_mapping(DATA, CFG)
    eps = 1e-6
    p = m.predict([1.2, 1.2], [math.pi - eps, -math.pi + eps])
    assert np.linalg.norm(p[0] - p[1]) < 1e-4


def test_model_file_round_trip(tmp_path):
    m = fit_mapping(DATA, CFG, body=BODY.to_dict())
    pt, side = m.save(tmp_path / "f.pt")
    meta = json.loads(side.read_text())
    assert meta["format"] == "aerohaptix-layout-mlp" and meta["architecture"]["hidden"] == [64] * 5
    assert meta["encoding"] == "sincos" and meta["lambda"] == CFG.lam
    assert meta["config"]["seed"] == 7 and meta["body"] == BODY.to_dict()
    assert meta["data"]["sha256"] == dataset_hash(DATA) and meta["data"]["rows"] == len(DATA)
    back = load_model(pt)
    th, ph = np.array([0.7, 2.2]), np.array([1.0, -2.5])
    assert np.allclose(back.predict(th, ph), m.predict(th, ph), atol=1e-6)
    meta["format"] = "other"
    side.write_text(json.dumps(meta))
    with pytest.raises(MappingError, match="format"):
        load_model(pt)


def test_personalised_fit_uses_only_that_participant():
    m = fit_mapping(DATA, CFG, participants=["S01"])
    assert m.data["participants"] == ["S01"] and m.data["rows"] == 46 * 2
    with pytest.raises(MappingError, match="S09"):
        fit_mapping(DATA, CFG, participants=["S09"])
    held = fit_mapping(DATA, CFG, exclude=["S01"])
    assert held.data["participants"] == ["S00"]
    with pytest.raises(MappingError, match="S07"):
        fit_mapping(DATA, CFG, exclude=["S07"])


def test_means_aggregate_trains_on_one_row_per_actuator():
    m = fit_mapping(DATA, MappingConfig(epochs=20, threads=1))
    assert m.data["aggregate"] == "means" and m.data["actuators"] == 46
    assert m.data["rows"] == len(DATA) and m.data["training_rows"] == 46
    t = fit_mapping(DATA, MappingConfig(epochs=20, aggregate="trials", threads=1))
    assert t.data["training_rows"] == len(DATA)


@pytest.mark.parametrize("kw", [{"epochs": 0}, {"encoding": "polar"}, {"lam": -1.0},
                                {"aggregate": "median"}, {"hidden": 2.5}])
def test_bad_config(kw):
    with pytest.raises(MappingError, match=next(iter(kw))):
        MappingConfig(**kw)


def test_unbiased_fit_inverts_the_grid():
    df = synthesize_dataset([SyntheticParticipant.unbiased()], BODY, repetitions=1, seed=0)
    m = fit_mapping(df, MappingConfig(epochs=200, seed=0, threads=1))
    pred = m.predict(df["theta"].to_numpy(), df["phi"].to_numpy())
    err = np.linalg.norm(pred - df[["x", "y", "z"]].to_numpy(), axis=1)
    assert np.median(err) < 0.02


def test_the_network_is_five_hidden_layers_of_64_relu_and_reports_progress():
    import torch

    seen = []
    m = fit_mapping(DATA, MappingConfig(epochs=20, threads=1),
                    progress=lambda e, rec: seen.append((e, set(rec))), progress_every=5)
    linear = [x for x in m.net if isinstance(x, torch.nn.Linear)]
    relu = [x for x in m.net if isinstance(x, torch.nn.ReLU)]
    assert [lay.out_features for lay in linear] == [64] * 5 + [3] and len(relu) == 5
    assert linear[0].in_features == 3  # (theta - pi/2, sin phi, cos phi)
    assert [e for e, _ in seen] == [5, 10, 15, 20]
    assert seen[0][1] >= {"loss", "mse", "tv"}


def test_total_variation_is_the_jacobian_norm_wrt_theta_and_phi():
    """|grad f| from autograd equals finite differences of predict in (theta, phi), metres/rad."""
    m = fit_mapping(DATA, MappingConfig(epochs=30, seed=3, threads=1))
    rng = np.random.default_rng(0)
    th, ph = rng.uniform(0.4, 2.6, 12), rng.uniform(-3.0, 3.0, 12)
    h = 1e-3
    jt = (m.predict(th + h, ph) - m.predict(th - h, ph)) / (2 * h)
    jp = (m.predict(th, ph + h) - m.predict(th, ph - h)) / (2 * h)
    fd = np.sqrt(np.sum(jt**2 + jp**2, axis=1))
    each = [total_variation(m, [t], [p]) for t, p in zip(th, ph, strict=True)]
    assert np.allclose(each, fd, rtol=0.05, atol=1e-4)
    assert total_variation(m, th, ph) == pytest.approx(fd.mean(), rel=0.05)


@pytest.mark.parametrize("encoding", ["sincos", "raw"])
def test_training_jacobian_equals_autograd(encoding: str) -> None:
    """The Jacobian carried forward in training equals reverse-mode autograd's."""
    import torch

    from aerohaptix.layoutopt.mapping import MappingConfig, _build, _encode, _forward_with_jacobian

    torch.manual_seed(3)
    net = _build(MappingConfig(encoding=encoding))
    gen = torch.Generator().manual_seed(4)
    th = (torch.rand(200, generator=gen) * 2.5).requires_grad_(True)
    ph = ((torch.rand(200, generator=gen) * 2 - 1) * 3.14).requires_grad_(True)
    y, jac = _forward_with_jacobian(net, th, ph, encoding)
    y_ref = net(_encode(th, ph, encoding))
    eye = torch.eye(3).unsqueeze(1).expand(3, len(th), 3)
    gt, gp = torch.autograd.grad(y_ref, (th, ph), grad_outputs=eye, is_grads_batched=True)
    assert torch.allclose(y, y_ref, atol=1e-6)
    assert torch.allclose(jac[0], gt.T, atol=1e-5)
    assert torch.allclose(jac[1], gp.T, atol=1e-5)
    assert float(jac.detach().abs().max()) > 1e-3  # a real, non-zero Jacobian was compared
