"""The numpy path equals the compiled kernel on every input, also with nothing to avoid (issue 23, item 4).

The numpy path is what runs on a fresh machine while the kernel compiles in the
background, so "no obstacles", an empty point cloud, a single point and a single
distance are ordinary frames there (``bridge mavlink`` when the map goes empty).
Hypothesis draws the scene (from empty to a random mix), the state and the
preset; both paths must give the same feedback, field by field.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st_

from aerohaptix.cbf import Distances, GlobalCBF, MultiCBF, Obstacles, PointCloud, State, _kernels
from test_cbf_kernels import BOUNDS, DIRS, _close, _numpy_twin, _same_feedback, random_scene

pytestmark = pytest.mark.skipif(_kernels.kernel() is None, reason="numba not available")

_finite = st_.floats(-6.0, 6.0, allow_nan=False)
_point = st_.tuples(_finite, _finite, _finite)


@st_.composite
def scenes(draw) -> Obstacles:
    """Nothing, an empty cloud, a single point or distance, or a random mix (plus an empty cloud)."""
    kind = draw(st_.sampled_from(["none", "empty_cloud", "empty_distances", "point", "distance", "mix"]))
    if kind == "none":
        return Obstacles()
    if kind == "empty_cloud":
        return Obstacles(clouds=PointCloud(np.zeros((0, 3)), 0.5))
    if kind == "empty_distances":
        return Obstacles(distances=Distances(np.zeros((0, 3)), np.zeros(0)))
    if kind == "point":
        return Obstacles(clouds=PointCloud(np.array([draw(_point)]), draw(st_.floats(0.05, 1.5))))
    if kind == "distance":
        return Obstacles(distances=Distances(np.array([draw(_point)]), np.array([draw(st_.floats(0.1, 1.0))])))
    return random_scene(np.random.default_rng(draw(st_.integers(0, 2**32 - 1))))


states = st_.builds(
    lambda q, v, yaw: State(np.array(q), np.array(v) * 0.5, yaw),
    _point, _point, st_.one_of(st_.just(0.0), st_.floats(-math.pi, math.pi)),
)
inputs = st_.builds(np.array, _point)


@settings(max_examples=150, deadline=None)
@given(scene=scenes(), state=states, u_ref=inputs, preset=st_.sampled_from(["paper", "default"]),
       bounds=st_.sampled_from(range(len(BOUNDS))), force=st_.booleans())
def test_render_numpy_equals_kernel(scene, state, u_ref, preset, bounds, force) -> None:
    ker = MultiCBF(DIRS, preset, bounds=BOUNDS[bounds])
    ref = _numpy_twin(MultiCBF(DIRS, preset, bounds=BOUNDS[bounds]))
    assert ker._kern is not None and ref._kern is None
    _same_feedback(ker.render(state, u_ref, scene, force=force), ref.render(state, u_ref, scene, force=force))


@settings(max_examples=150, deadline=None)
@given(scene=scenes(), state=states, u_ref=inputs, bounds=st_.sampled_from(range(len(BOUNDS))))
def test_global_numpy_equals_kernel(scene, state, u_ref, bounds) -> None:
    ker = GlobalCBF("default", bounds=BOUNDS[bounds])
    ref = _numpy_twin(GlobalCBF("default", bounds=BOUNDS[bounds]))
    a, b = ker.solve(state, u_ref, scene, force=True), ref.solve(state, u_ref, scene, force=True)
    assert a.status == b.status
    _close(a.u_safe, b.u_safe, "u_safe")
    _close(a.force, b.force, "force")
    np.testing.assert_array_equal(np.sort(a.active), np.sort(b.active))


@pytest.mark.parametrize("scene", [Obstacles(), Obstacles(clouds=PointCloud(np.zeros((0, 3)), 0.5))],
                         ids=["no obstacles", "empty cloud"])
def test_nothing_to_avoid_renders_nothing_on_both_paths(scene) -> None:
    for obj in (MultiCBF(DIRS, "default"), _numpy_twin(MultiCBF(DIRS, "default"))):
        fb = obj.render(State(np.zeros(3), np.array([2.0, 0.0, 0.0])), [1.0, 0.0, 0.0], scene)
        assert not fb.levels.any() and fb.magnitude.shape == (0,)
        np.testing.assert_array_equal(fb.u_safe, [1.0, 0.0, 0.0])
