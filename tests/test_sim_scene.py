"""Scene generator: valid (inside, apart, a free path), deterministic by seed."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aerohaptix.sim.scene import (
    DIRECTIONS,
    GeneratorConfig,
    Obstacle,
    Scene,
    SceneError,
    Tunnel,
    _inside_gap,
    _pair_gap,
    free_path_exists,
    generate_scene,
    shape_distance,
    validate_scene,
)


@pytest.mark.parametrize("direction", DIRECTIONS)
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_generated_scene_is_valid(direction, seed):
    cfg = GeneratorConfig()
    s = generate_scene(direction, seed, config=cfg)
    assert len(s.obstacles) == 15
    assert {o.kind for o in s.obstacles} <= {"cube", "sphere", "cylinder"}
    assert validate_scene(s, min_gap=cfg.min_gap, path_clearance=cfg.path_clearance) == []
    for o in s.obstacles:
        assert _inside_gap(o, s.tunnel) >= -1e-9
        along = s.along(o.center)
        assert cfg.along_range[0] <= along <= cfg.along_range[1]
        if o.kind == "cube":
            assert all(cfg.cube_half[0] <= h <= cfg.cube_half[1] for h in o.half_extents)
        if o.kind == "sphere":
            assert cfg.sphere_radius[0] <= o.radius <= cfg.sphere_radius[1]
        if o.kind == "cylinder":
            assert cfg.cylinder_radius[0] <= o.radius <= cfg.cylinder_radius[1]
            assert o.axis != s.tunnel.axis  # spans the cross-section
            assert o.half_extents[o.axis] == pytest.approx(2.5)


@pytest.mark.parametrize("direction", DIRECTIONS)
def test_generation_is_deterministic_by_seed(direction):
    a = generate_scene(direction, 5)
    b = generate_scene(direction, 5)
    c = generate_scene(direction, 6)
    assert a == b
    assert a != c


def test_directions_differ_for_one_seed():
    f = generate_scene("forward", 0)
    r = generate_scene("right", 0)
    assert [o.kind for o in f.obstacles] != [o.kind for o in r.obstacles] or any(
        abs(f.along(a.center) - r.along(b.center)) > 1e-6 for a, b in zip(f.obstacles, r.obstacles, strict=True)
    )


def test_tunnel_geometry():
    for d, axis, sign in (("forward", 0, 1), ("right", 1, -1), ("upward", 2, 1)):
        t = Tunnel(direction=d)
        assert (t.axis, t.sign) == (axis, sign)
        lo, hi = t.bounds
        assert hi[axis] - lo[axis] == pytest.approx(54.0)
        walls = t.walls()
        assert len(walls) == 4
        for w in walls:
            n = np.asarray(w.normal)
            assert abs(n[axis]) == 0
            # the normal points into the tunnel: the origin is on the safe side
            assert n @ (np.zeros(3) - np.asarray(w.point)) > 0


def test_free_path_detects_a_blocked_tunnel():
    t = Tunnel()
    wall = Obstacle(0, "cube", (20.0, 0.0, 0.0), (0.5, 2.5, 2.5))
    assert not free_path_exists(Scene(t, (wall,)))
    assert free_path_exists(Scene(t, ()))
    # a 1 m hole on one side: passable for a 0.4 m ball, not for a 0.6 m ball
    part = Obstacle(0, "cube", (20.0, 0.5, 0.0), (0.5, 2.0, 2.5))
    s = Scene(t, (part,))
    assert free_path_exists(s, clearance=0.4)
    assert not free_path_exists(s, clearance=0.6)
    assert "no free path" in " ".join(validate_scene(s, path_clearance=0.6))


def test_pair_gap_and_shape_distance():
    a = Obstacle(0, "sphere", (0, 0, 0), (1, 1, 1))
    b = Obstacle(1, "sphere", (3, 0, 0), (1, 1, 1))
    assert _pair_gap(a, b) == pytest.approx(1.0)
    box = Obstacle(2, "cube", (0, 3, 0), (0.5, 1.0, 0.5))
    assert _pair_gap(a, box) == pytest.approx(1.0)
    assert _pair_gap(box, Obstacle(3, "cube", (0, 3.5, 0), (0.2, 0.2, 0.2))) < 0
    cyl = Obstacle(4, "cylinder", (0, -3, 0), (0.5, 0.5, 2.5), axis=2)
    assert _pair_gap(a, cyl) == pytest.approx(1.5)
    cx = Obstacle(5, "cylinder", (0, 0, 10), (2.5, 0.5, 0.5), axis=0)
    cy = Obstacle(6, "cylinder", (0, 0, 11.5), (0.5, 2.5, 0.5), axis=1)
    assert _pair_gap(cx, cy) == pytest.approx(0.5)
    pts = np.array([[0, 0, 0], [2, 0, 0], [0, 0, 3]], dtype=float)
    np.testing.assert_allclose(shape_distance(a, pts), [0, 1, 2])


def test_bad_input_raises_scene_error():
    with pytest.raises(SceneError, match="kind"):
        Obstacle(0, "pyramid", (0, 0, 0), (1, 1, 1))
    with pytest.raises(SceneError, match="half_extents"):
        Obstacle(0, "sphere", (0, 0, 0), (1, 2, 1))
    with pytest.raises(SceneError, match="direction"):
        generate_scene("sideways", 0)
    with pytest.raises(SceneError, match="ids must be unique"):
        o = Obstacle(0, "cube", (10, 0, 0), (1, 1, 1))
        Scene(Tunnel(), (o, o))
    with pytest.raises(SceneError, match="no valid"):
        generate_scene("forward", 0, config=GeneratorConfig(n_obstacles=40, cube_half=(2.0, 2.4),
                                                             kinds=("cube",), max_attempts=2))


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), direction=st.sampled_from(DIRECTIONS))
def test_any_seed_gives_a_valid_scene(seed, direction):
    cfg = GeneratorConfig()
    s = generate_scene(direction, seed, config=cfg)
    assert validate_scene(s, min_gap=cfg.min_gap, path_clearance=cfg.path_clearance) == []
