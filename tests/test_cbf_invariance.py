"""Forward invariance: with u_safe applied, a double integrator never enters an obstacle."""

from __future__ import annotations

import numpy as np
import pytest

from aerohaptix.cbf import Distances as DistanceBarriers
from aerohaptix.cbf import (
    DoubleIntegrator,
    GlobalCBF,
    MultiCBF,
    Obstacles,
    Planes,
    SolverStatus,
    State,
    Superellipsoids,
)

MARGIN = 0.3


def _scene(rng: np.random.Generator, form: str) -> tuple[Obstacles, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Well separated boxes/spheres and points inside a 6 m high slab; barriers inflated by MARGIN."""
    centers: list[np.ndarray] = []
    while len(centers) < 6:
        c = np.array([rng.uniform(-8, 8), rng.uniform(-8, 8), rng.uniform(-1.5, 1.5)])
        if all(np.linalg.norm(c - o) > 4.5 for o in centers):
            centers.append(c)
    cs = np.array(centers)
    half = rng.uniform(0.3, 0.8, (4, 3))
    exps = rng.choice([2, 4], 4)
    se = Superellipsoids(cs[:4], half, exps, margin=MARGIN, form=form)
    dmin = rng.uniform(0.3, 0.7, 2)
    dist = DistanceBarriers(cs[4:], dmin, margin=MARGIN)
    planes = Planes([[0, 0, 1.0], [0, 0, -1.0]], [[0, 0, -3.0], [0, 0, 3.0]], offset=MARGIN)
    return Obstacles(planes=planes, superellipsoids=se, distances=dist), cs, half, exps, dmin, np.array([-3.0, 3.0])


def _true_clearance(q: np.ndarray, cs, half, exps, dmin, slab) -> float:
    w = (q - cs[:4]) / half
    box = (np.abs(w) ** exps[:, None]).sum(1) - 1.0
    pts = np.linalg.norm(q - cs[4:], axis=1) - dmin
    return float(min(box.min(), pts.min(), q[2] - slab[0], slab[1] - q[2]))


def _start(rng: np.random.Generator, obs: Obstacles) -> np.ndarray:
    while True:
        q = np.array([rng.uniform(-9, 9), rng.uniform(-9, 9), rng.uniform(-1.5, 1.5)])
        if (obs.evaluate(q, np.zeros(3)).h > 0.2).all():
            return q


@pytest.mark.parametrize("form", ["power", "pnorm"])
def test_global_u_safe_keeps_every_obstacle_out(form: str) -> None:
    rng = np.random.default_rng(42 if form == "power" else 43)
    dyn = DoubleIntegrator(0.002)
    relaxed = frames = 0
    for _scene_no in range(12):
        obs, cs, half, exps, dmin, slab = _scene(rng, form)
        g = GlobalCBF("paper", sensing_range=100.0)
        st = State(_start(rng, obs), np.zeros(3))
        target = cs[int(rng.integers(len(cs)))]
        for _ in range(600):
            # the operator pushes straight into the obstacle, hard
            push = target - st.q
            u_ref = 15.0 * push / max(np.linalg.norm(push), 1e-9) - 0.5 * st.v
            res = g.solve(st, u_ref, obs)
            relaxed += res.status is SolverStatus.RELAXED
            frames += 1
            st = dyn.step(st, res.u_safe)
            assert _true_clearance(st.q, cs, half, exps, dmin, slab) > 0.0
        assert np.linalg.norm(st.q - target) > 0.2
    assert relaxed <= frames // 100


def test_local_u_safe_keeps_single_obstacle_out() -> None:
    rng = np.random.default_rng(5)
    dyn = DoubleIntegrator(0.002)
    dirs = np.eye(3)
    for _ in range(10):
        c = rng.uniform(-2, 2, 3)
        half = rng.uniform(0.3, 1.0, 3)
        obs = Obstacles(superellipsoids=Superellipsoids([c], [half], 4, margin=MARGIN))
        r = MultiCBF(np.vstack([dirs, -dirs]), "default", sensing_range=100.0)
        q = c + rng.normal(size=3) * 0 + np.array([5.0, 0, 0]) * rng.choice([-1, 1])
        st = State(q, rng.normal(size=3))
        for _ in range(800):
            u_ref = 20.0 * (c - st.q) / np.linalg.norm(c - st.q)
            fb = r.render(st, u_ref, obs)
            st = dyn.step(st, fb.u_safe_i[0])
            w = (st.q - c) / half
            assert (w**4).sum() > 1.0
