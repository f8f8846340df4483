"""Body surfaces, projection, distances, mesh files and the initial grid."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aerohaptix.layoutopt.body import (
    BodyError,
    ParametricBody,
    body_from_dict,
    geometric_direction,
    initial_grid,
    load_body_mesh,
)

BODY = ParametricBody()
coords = st.tuples(st.floats(-0.35, 0.35), st.floats(-0.35, 0.35), st.floats(-0.4, 0.4))


def _on_surface(body: ParametricBody, q: np.ndarray) -> np.ndarray:
    """Residual of the analytic surface equation rho = r(alpha, u), metres."""
    rho = np.hypot(q[:, 0], q[:, 1])
    r = body.radius(np.arctan2(q[:, 1], q[:, 0]), body._u(q[:, 2]))
    return np.abs(rho - r)


def test_mesh_is_watertight_and_encloses_reference():
    trimesh = pytest.importorskip("trimesh")
    v, f = BODY.mesh()
    m = trimesh.Trimesh(v, f, process=False)
    assert m.is_watertight and m.volume > 0.02
    assert BODY.contains(BODY.reference[None])[0]


@settings(max_examples=30, deadline=None)
@given(coords)
def test_projection_lies_on_surface_and_is_nearest(p):
    x = np.array([p])
    q = BODY.project(x)
    assert _on_surface(BODY, q)[0] < 1e-6
    tree, _, _ = BODY._tree
    d_dense, _ = tree.query(x)
    assert np.linalg.norm(x - q) <= d_dense[0] + 1e-9


@settings(max_examples=25, deadline=None)
@given(coords, st.floats(-0.004, 0.01))
def test_signed_distance_along_normal(p, t):
    q = BODY.project(np.array([p]))
    n = BODY.normals(q)
    assert np.linalg.norm(n) == pytest.approx(1.0)
    assert np.dot(n[0], q[0] - BODY.reference) > 0  # outward
    if abs(t) > 1e-4:
        assert BODY.distance(q + t * n)[0] == pytest.approx(t, abs=2e-4)


def test_raycast_hits_the_surface_once_from_the_reference():
    rng = np.random.default_rng(3)
    d = rng.normal(size=(50, 3))
    pts, hit = BODY.raycast(np.zeros((50, 3)), d)
    assert hit.all() and np.max(_on_surface(BODY, pts)) < 1e-6
    g = geometric_direction(BODY, pts)
    assert np.allclose(g, d / np.linalg.norm(d, axis=1, keepdims=True), atol=1e-4)


def test_parameters_drive_the_shape():
    big = ParametricBody(chest_circumference=1.2, waist_circumference=1.1, shoulder_width=0.5,
                         torso_height=0.7)
    for body, (c, w) in ((BODY, (0.96, 0.82)), (big, (1.2, 1.1))):
        for z, circ in ((body._z(0.55), c), (body.waist_z, w)):
            al = np.linspace(-math.pi, math.pi, 2001)
            r = body.radius(al, np.full_like(al, body._u(z)))
            perim = np.sum(np.hypot(np.diff(r * np.cos(al)), np.diff(r * np.sin(al))))
            assert perim == pytest.approx(circ, rel=1e-3)
    assert big.shoulder_half_width == pytest.approx(0.25)
    assert big.bounds[1, 2] - big.bounds[0, 2] == pytest.approx(0.7)
    assert body_from_dict(big.to_dict()).to_dict() == big.to_dict()


@pytest.mark.parametrize("kw", [{"chest_circumference": 5.0}, {"torso_height": -1},
                                {"shoulder_width": float("nan")}])
def test_bad_parameters(kw):
    with pytest.raises(BodyError, match=next(iter(kw))):
        ParametricBody(**kw)


def test_initial_grid_counts_spacing_and_surface():
    g = initial_grid(BODY)
    assert len(g) == 46 and g.positions.shape == (46, 3)
    regions = list(g.regions)
    assert [regions.count(r) for r in ("front", "back", "left", "right", "left-shoulder",
                                       "right-shoulder")] == [18, 18, 3, 3, 2, 2]
    assert np.max(_on_surface(BODY, g.positions)) < 1e-6
    pos = g.positions
    d = np.linalg.norm(pos[:, None] - pos[None], axis=2) + np.eye(46)
    nearest = d.min(axis=1)
    front = np.array([r == "front" for r in regions])
    # neighbours on the front and back are 8 cm apart (chord of an 8 cm arc)
    assert np.all(np.abs(nearest[front] - 0.08) < 0.006)
    sh = np.array(["shoulder" in r for r in regions])
    assert np.all(np.abs(nearest[sh] - 0.08) < 0.02)
    assert np.all(pos[[r == "front" for r in regions], 0] > 0)
    assert np.all(pos[[r == "left" for r in regions], 1] > 0)
    assert np.all(pos[sh, 2] > BODY.shoulder_z)


@pytest.mark.parametrize("suffix", [".stl", ".ply", ".obj"])
def test_mesh_files_load_and_project(tmp_path, suffix):
    trimesh = pytest.importorskip("trimesh")
    v, f = ParametricBody().mesh(30, 48)
    p = tmp_path / f"torso{suffix}"
    trimesh.Trimesh(v, f).export(p)
    body = load_body_mesh(p)
    x = np.array([[0.3, 0.0, 0.0], [0.0, 0.0, 0.0]])
    q = body.project(x)
    assert np.allclose(body.distance(q), 0.0, atol=1e-6)
    assert body.contains(x).tolist() == [False, True]
    assert body.distance(x)[0] > 0 > body.distance(x)[1]


def test_y_up_mesh_and_grid_on_mesh(tmp_path):
    trimesh = pytest.importorskip("trimesh")
    v, f = ParametricBody().mesh(30, 48)
    yup = v[:, [1, 2, 0]] * 10.0  # left -> x, up -> y, forward -> z, decimetres
    p = tmp_path / "yup.obj"
    trimesh.Trimesh(yup, f).export(p)
    body = load_body_mesh(p, scale=0.1, up="y", reference=(0, 0, 0),
                          waist_z=BODY.waist_z, shoulder_z=BODY.shoulder_z)
    assert np.allclose(body.bounds, BODY.bounds, atol=0.01)
    g = initial_grid(body)
    ref = initial_grid(BODY)
    assert np.max(np.linalg.norm(g.positions - ref.positions, axis=1)) < 0.015


def test_bad_mesh_paths(tmp_path):
    with pytest.raises(BodyError, match="format"):
        load_body_mesh(tmp_path / "a.fbx")
    with pytest.raises(BodyError, match="no such file"):
        load_body_mesh(tmp_path / "a.stl")


def test_initial_grid_back_sides_and_shoulders_are_8cm_apart():
    g = initial_grid(BODY)
    pos, regions = g.positions, np.array(g.regions)
    d = np.linalg.norm(pos[:, None] - pos[None], axis=2) + np.eye(46)
    back = regions == "back"
    assert np.all(np.abs(d.min(axis=1)[back] - 0.08) < 0.006)
    assert np.all(pos[back, 0] < 0)
    for side, sgn in (("left", 1), ("right", -1)):
        s = pos[regions == side]
        steps = np.linalg.norm(np.diff(s, axis=0), axis=1)
        assert np.all(np.abs(steps - 0.08) < 0.01), steps
        assert np.all(sgn * s[:, 1] > 0.1)  # on the side, not the front or back
        assert s[:, 2].min() < BODY.waist_z + 0.04  # the lowest one is at the waist
    for sh, sgn in (("left-shoulder", 1), ("right-shoulder", -1)):
        s = pos[regions == sh]
        assert abs(np.linalg.norm(s[0] - s[1]) - 0.08) < 0.02
        assert np.all(s[:, 2] > BODY.shoulder_z - 0.05) and np.all(sgn * s[:, 1] > 0)
    # mirror symmetric about the sagittal plane
    mirrored = pos * [1, -1, 1]
    assert np.max(np.min(np.linalg.norm(mirrored[:, None] - pos[None], axis=2), axis=1)) < 1e-6
