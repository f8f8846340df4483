"""Barrier kinds: values, gradients and curvature against finite differences; input checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from aerohaptix.cbf import (
    CBFError,
    Cylinders,
    Distances,
    Obstacles,
    Planes,
    PointCloud,
    State,
    Superellipsoids,
)

SETTINGS = settings(max_examples=40, deadline=None)
seeds = st.integers(min_value=0, max_value=2**32 - 1)


def _rotations(rng: np.random.Generator, m: int) -> np.ndarray:
    return Rotation.random(m, random_state=int(rng.integers(2**31))).as_matrix()


def _check_derivatives(obs: Obstacles, q: np.ndarray, v: np.ndarray, rtol: float = 1e-5) -> None:
    """grad h by central differences of h, v^T H v by the second difference along v."""
    vals = obs.evaluate(q, v)
    h = vals.h
    scale = 1.0 + np.abs(h)
    eps = 1e-5
    fd_grad = np.empty((len(obs), 3))
    for k in range(3):
        e = np.zeros(3)
        e[k] = eps
        fd_grad[:, k] = (obs.evaluate(q + e, v).h - obs.evaluate(q - e, v).h) / (2 * eps)
    gscale = 1.0 + np.abs(vals.grad).max(axis=1, keepdims=True)
    np.testing.assert_allclose(vals.grad / gscale, fd_grad / gscale, atol=rtol * 10, rtol=0)
    vn = float(np.linalg.norm(v))
    epsv = 1e-4 / max(vn, 1e-9)
    hp = obs.evaluate(q + epsv * v, v).h
    hm = obs.evaluate(q - epsv * v, v).h
    fd_curv = (hp - 2 * h + hm) / epsv**2
    cscale = scale * (1.0 + vn * vn) + np.abs(vals.curv)
    np.testing.assert_allclose(vals.curv / cscale, fd_curv / cscale, atol=5e-4, rtol=0)


def _point(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    return rng.uniform(-3, 3, 3), rng.uniform(-2, 2, 3)


@SETTINGS
@given(seeds)
def test_plane_derivatives_and_extent(seed: int) -> None:
    rng = np.random.default_rng(seed)
    m = 5
    n = rng.normal(size=(m, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    t0 = np.cross(n, rng.normal(size=(m, 3)))
    t0 /= np.linalg.norm(t0, axis=1, keepdims=True)
    t1 = np.cross(n, t0)
    pts = rng.uniform(-2, 2, (m, 3))
    planes = Planes(n, pts, offset=rng.uniform(0, 1, m), tangents=np.stack([t0, t1], 1), half_extents=rng.uniform(0.5, 3, (m, 2)))
    q, v = _point(rng)
    obs = Obstacles(planes=planes)
    _check_derivatives(obs, q, v)
    vals = obs.evaluate(q, v)
    np.testing.assert_allclose(vals.h, np.einsum("mi,mi->m", n, q - planes.p0))
    np.testing.assert_array_equal(vals.curv, 0.0)
    proj = np.stack([np.einsum("mi,mi->m", t0, q - pts), np.einsum("mi,mi->m", t1, q - pts)], 1)
    np.testing.assert_array_equal(vals.in_range, (np.abs(proj) <= planes.half_extents).all(1))
    np.testing.assert_allclose(vals.direction, -n)


@SETTINGS
@given(seeds, st.sampled_from(["power", "pnorm"]), st.booleans())
def test_superellipsoid_derivatives(seed: int, form: str, rotated: bool) -> None:
    rng = np.random.default_rng(seed)
    m = 6
    centers = rng.uniform(-2, 2, (m, 3))
    axes = rng.uniform(0.3, 2.0, (m, 3))
    axes[0, 2] = math.inf  # infinite along one axis
    exps = rng.choice([2, 4, 6], m)
    rot = _rotations(rng, m) if rotated else None
    se = Superellipsoids(centers, axes, exps, rotations=rot, form=form)
    q, v = _point(rng)
    _check_derivatives(Obstacles(superellipsoids=se), q, v)


def test_superellipsoid_values_match_formula() -> None:
    rng = np.random.default_rng(3)
    c = rng.normal(size=(4, 3))
    a = rng.uniform(0.5, 2, (4, 3))
    q = rng.normal(size=3)
    w = (q - c) / a
    se = Superellipsoids(c, a, 4)
    np.testing.assert_allclose(Obstacles(superellipsoids=se).evaluate(q, np.zeros(3)).h, (w**4).sum(1) - 1)
    sp = Superellipsoids(c, a, 4, form="pnorm")
    np.testing.assert_allclose(Obstacles(superellipsoids=sp).evaluate(q, np.zeros(3)).h, ((w**4).sum(1)) ** 0.25 - 1)
    # margin adds to the semi-axes (the authors' +0.717 m)
    boxes = Superellipsoids.from_boxes(c, a, margin=0.717)
    np.testing.assert_allclose(boxes.semi_axes, a + 0.717)
    cover = Superellipsoids.from_boxes(c, a, cover_corners=True)
    corner = c[0] + a[0]
    assert Obstacles(superellipsoids=cover).evaluate(corner, np.zeros(3)).h[0] <= 1e-12


def test_pnorm_gradient_bounded_far_away() -> None:
    se_p = Superellipsoids([[0, 0, 0]], [[1, 1, 1]], 4, form="pnorm")
    se_w = Superellipsoids([[0, 0, 0]], [[1, 1, 1]], 4, form="power")
    for dist in (2.0, 10.0, 1000.0):
        q = np.array([dist, 0.3 * dist, -0.2 * dist])
        gp = Obstacles(superellipsoids=se_p).evaluate(q, np.zeros(3)).grad
        gw = Obstacles(superellipsoids=se_w).evaluate(q, np.zeros(3)).grad
        assert np.linalg.norm(gp) <= 1.0 + 1e-12
        assert np.linalg.norm(gw) > 3 * dist**3 * 0.9


@SETTINGS
@given(seeds, st.booleans(), st.booleans())
def test_cylinder_derivatives(seed: int, finite: bool, tilted: bool) -> None:
    rng = np.random.default_rng(seed)
    m = 5
    centers = rng.uniform(-2, 2, (m, 3))
    radii = rng.uniform(0.3, 1.5, (m, 2))
    hh = rng.uniform(0.5, 2, m) if finite else math.inf
    axes = None
    if tilted:
        axes = rng.normal(size=(m, 3))
        axes /= np.linalg.norm(axes, axis=1, keepdims=True)
    cyl = Cylinders(centers, radii, hh, axes=axes, exponent=rng.choice([2, 4], m))
    q, v = _point(rng)
    _check_derivatives(Obstacles(cylinders=cyl), q, v)


def test_authors_cylinder_is_fused_and_identical() -> None:
    rng = np.random.default_rng(5)
    c = rng.uniform(-3, 3, (6, 3))
    cyl = Cylinders.vertical(c, rng.uniform(0.2, 1, 6), margin=0.717)
    se = Superellipsoids(rng.uniform(-3, 3, (3, 3)), np.full((3, 3), 0.6), 4)
    fused = Obstacles(superellipsoids=se, cylinders=cyl)
    assert len(fused._parts) == 1
    q = np.array([0.3, -0.2, 5.0])
    v = np.array([1.0, 0.5, -2.0])
    vals = fused.evaluate(q, v, sensing_range=2.0)
    alone = Obstacles(cylinders=Cylinders(c, cyl.radii[:, 0] - 0.717, math.inf, exponent=[2] * 6, margin=0.717,
                                          axes=np.tile([0.0, 0.0, 1.0], (6, 1))))
    ref = Obstacles(superellipsoids=se).evaluate(q, v, sensing_range=2.0)
    ref_c = alone.evaluate(q, v, sensing_range=2.0)
    for f in ("h", "grad", "curv", "offset", "in_range"):
        np.testing.assert_allclose(getattr(vals, f)[3:], getattr(ref_c, f), atol=1e-12)
        np.testing.assert_allclose(getattr(vals, f)[:3], getattr(ref, f), atol=1e-12)
    # the authors' 2-D form: h from the horizontal offset only, direction horizontal
    w = (q[:2] - c[:, :2]) / cyl.radii
    np.testing.assert_allclose(vals.h[3:], (w**2).sum(1) - 1)
    np.testing.assert_allclose(vals.direction[3:, 2], 0.0)


@SETTINGS
@given(seeds)
def test_distance_and_cloud_derivatives(seed: int) -> None:
    rng = np.random.default_rng(seed)
    d = Distances(rng.uniform(-2, 2, (4, 3)), rng.uniform(0.1, 1, 4))
    pc = PointCloud(rng.uniform(-2, 2, (50, 3)), 0.3, margin=0.1)
    q, v = _point(rng)
    obs = Obstacles(distances=d, clouds=pc)
    _check_derivatives(obs, q, v)
    vals = obs.evaluate(q, v, sensing_range=1.0)
    r = np.linalg.norm(q - pc.points, axis=1)
    np.testing.assert_allclose(vals.h[4:], r - 0.4)
    np.testing.assert_array_equal(vals.in_range[4:], r - 0.4 < 1.0)


def test_in_range_authors_rule() -> None:
    se = Superellipsoids([[10.0, 0, 0]], [[1.0, 2.0, 3.0]], 4)
    obs = Obstacles(superellipsoids=se)
    # mean(a) = 2 m, range 5 m: in range below 7 m from the centre
    assert obs.evaluate([3.01, 0, 0], [0, 0, 0], sensing_range=5.0).in_range[0]
    assert not obs.evaluate([2.99, 0, 0], [0, 0, 0], sensing_range=5.0).in_range[0]
    cyl = Cylinders.vertical([[0.0, 0, 0]], 1.0)
    ob2 = Obstacles(cylinders=cyl)
    assert ob2.evaluate([5.9, 0, 100.0], [0, 0, 0], sensing_range=5.0).in_range[0]  # horizontal distance only
    assert not ob2.evaluate([6.1, 0, 0.0], [0, 0, 0], sensing_range=5.0).in_range[0]


def test_degenerate_states_are_finite() -> None:
    obs = Obstacles(
        superellipsoids=Superellipsoids([[0.0, 0, 0], [0.0, 0, 0]], [[1, 1, 1], [1, 1, math.inf]], [4, 2]),
        distances=Distances([[0.0, 0, 0]], 0.5),
        clouds=PointCloud([[0.0, 0, 0]], 0.5),
    )
    pn = Obstacles(superellipsoids=Superellipsoids([[0.0, 0, 0]], [[1, 1, 1]], 4, form="pnorm"))
    for o in (obs, pn):
        vals = o.evaluate([0, 0, 0], [1.0, 2.0, 3.0])
        for f in ("h", "grad", "curv", "offset"):
            assert np.isfinite(getattr(vals, f)).all()
        assert (vals.h < 0).all()
    vals = obs.evaluate([0, 0, 0], [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(vals.grad[2:], 0.0)


@pytest.mark.parametrize(
    "make, field",
    [
        (lambda: Planes([[0, 0, 2.0]], [[0, 0, 0]]), "planes.normals"),
        (lambda: Planes([[0, 0, 0.0]], [[0, 0, 0]], normalize=True), "planes.normals"),
        (lambda: Planes([[0, 0, 1.0]], [[0, math.nan, 0]]), "planes.points"),
        (lambda: Superellipsoids([[0, 0, 0]], [[1, 0, 1]], 2), "superellipsoids.semi_axes"),
        (lambda: Superellipsoids([[0, 0, 0]], [[1, 1, 1]], 3), "superellipsoids.exponent"),
        (lambda: Superellipsoids([[0, 0, 0]], [[1, 1, 1]], 2, rotations=[np.diag([1.0, 1, -1])]), "superellipsoids.rotations[0]"),
        (lambda: Superellipsoids([[0, 0, 0]], [[1, 1, 1]], 2, form="cube"), "superellipsoids.form"),
        (lambda: Superellipsoids([[0, 0, 0]], [[math.inf] * 3], 2), "superellipsoids.semi_axes"),
        (lambda: Cylinders([[0, 0, 0]], -1.0), "cylinders.radii"),
        (lambda: Distances([[0, 0, 0]], 0.0), "distances.d_min + margin"),
        (lambda: PointCloud([[0, 0, math.inf]], 0.5), "cloud.points"),
        (lambda: Obstacles(planes=Distances([[0, 0, 0]], 1.0)), "planes"),
    ],
)
def test_bad_geometry_raises(make, field: str) -> None:
    with pytest.raises(CBFError) as info:
        make()
    assert info.value.field == field
    assert isinstance(info.value, ValueError)


def test_non_unit_normals_normalized_on_request() -> None:
    p = Planes([[0, 0, 2.0]], [[0, 0, 0]], normalize=True)
    np.testing.assert_allclose(p.normals, [[0, 0, 1.0]])


@pytest.mark.parametrize("bad", [[math.nan, 0, 0], [0, math.inf, 0], [1, 2], "abc"])
def test_bad_state_raises(bad) -> None:
    obs = Obstacles(distances=Distances([[0.0, 0, 0]], 1.0))
    with pytest.raises(CBFError):
        obs.evaluate(bad, [0, 0, 0])
    with pytest.raises(CBFError):
        State(bad, [0, 0, 0])
    with pytest.raises(CBFError):
        State([0, 0, 0], [0, 0, 0], yaw=math.nan)


def test_container_bookkeeping() -> None:
    obs = Obstacles(
        planes=Planes([[0, 0, 1.0]] * 2, [[0, 0, 0]] * 2),
        distances=Distances([[1.0, 0, 0]] * 3, 0.5),
        names=["floor", "ceiling", "a", "b", "c"],
    )
    assert len(obs) == 5
    assert obs.slices["planes"] == slice(0, 2)
    assert obs.slices["distances"] == slice(2, 5)
    np.testing.assert_array_equal(obs.kinds, [0, 0, 3, 3, 3])
    np.testing.assert_array_equal(obs.index, [0, 1, 0, 1, 2])
    assert len(obs.evaluate([0, 0, 1.0], [0, 0, 0]).h) == 5
    empty = Obstacles()
    assert len(empty.evaluate([0, 0, 0], [0, 0, 0]).h) == 0
    with pytest.raises(CBFError):
        Obstacles(planes=Planes([[0, 0, 1.0]], [[0, 0, 0]]), names=["a", "b"])


@pytest.mark.parametrize("aligned", [True, False])
@pytest.mark.parametrize("exps", [[4, 4, 4], [2, 2, 2], [2, 4, 4], [2, 4, 6]])
def test_packed_block_equals_separate_kinds(aligned: bool, exps: list[int]) -> None:
    """Planes + superellipsoids (+ authors' cylinders) are fused into one block: same values."""
    rng = np.random.default_rng(sum(exps) + aligned)
    if aligned:
        normals = np.array([[0, 1.0, 0], [0, -1.0, 0], [0, 0, 1.0], [0, 0, -1.0]])
        tangents = np.array([[[1.0, 0, 0], [0, 0, 1.0]], [[1.0, 0, 0], [0, 0, 1.0]], [[1.0, 0, 0], [0, 1.0, 0]], [[1.0, 0, 0], [0, 1.0, 0]]])
    else:
        rot = Rotation.random(4, random_state=1).as_matrix()
        normals, tangents = rot[:, :, 2], np.stack([rot[:, :, 0], rot[:, :, 1]], 1)
    planes = Planes(normals, rng.uniform(-2, 2, (4, 3)), offset=1.0, tangents=tangents, half_extents=rng.uniform(1, 4, (4, 2)))
    se = Superellipsoids(rng.uniform(-3, 3, (3, 3)), rng.uniform(0.3, 1, (3, 3)), exps, margin=0.717)
    cyl = Cylinders.vertical(rng.uniform(-3, 3, (2, 3)), rng.uniform(0.2, 0.5, 2), margin=0.717)
    packed = Obstacles(planes=planes, superellipsoids=se, cylinders=cyl)
    assert len(packed._parts) == 1
    separate = [Obstacles(planes=planes), Obstacles(superellipsoids=se), Obstacles(cylinders=cyl)]
    for _ in range(20):
        q, v = rng.uniform(-4, 4, 3), rng.normal(size=3)
        got = packed.evaluate(q, v, sensing_range=2.0)
        parts = [o.evaluate(q, v, sensing_range=2.0) for o in separate]
        for f in ("h", "grad", "curv", "offset", "in_range"):
            want = np.concatenate([getattr(p, f) for p in parts])
            np.testing.assert_allclose(getattr(got, f), want, rtol=1e-12, atol=1e-12, err_msg=f)
