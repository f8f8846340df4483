"""Local closed forms and the global QP against quadprog (an independent general QP solver)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import quadprog

from aerohaptix.cbf import (
    Bounds,
    CBFError,
    Distances,
    GlobalCBF,
    Obstacles,
    Planes,
    SolverStatus,
    State,
    Superellipsoids,
    force_feedback,
    project_halfspaces,
    solve_qp,
)


def _quadprog(u_ref: np.ndarray, a: np.ndarray, b: np.ndarray, bounds: Bounds | None) -> np.ndarray | None:
    """min 1/2 |u - u_ref|^2 s.t. a u >= b (and bounds); None when quadprog finds it infeasible."""
    cols = [a.T]
    rhs = [b]
    if bounds is not None:
        for k in range(3):
            e = np.zeros((3, 1))
            e[k] = 1.0
            if np.isfinite(bounds.lower[k]):
                cols.append(e)
                rhs.append([bounds.lower[k]])
            if np.isfinite(bounds.upper[k]):
                cols.append(-e)
                rhs.append([-bounds.upper[k]])
    c = np.hstack(cols)
    bb = np.concatenate([np.asarray(r, dtype=float) for r in rhs])
    try:
        return quadprog.solve_qp(np.eye(3), u_ref, c, bb, 0)[0]
    except ValueError:
        return None


def _random_bounds(rng: np.random.Generator) -> Bounds:
    lo = -rng.uniform(0.2, 3.0, 3)
    hi = rng.uniform(0.2, 3.0, 3)
    lo[rng.random(3) < 0.2] = -math.inf
    hi[rng.random(3) < 0.2] = math.inf
    return Bounds(lo, hi)


def test_halfspace_projection_matches_quadprog_unbounded() -> None:
    rng = np.random.default_rng(0)
    m = 4000
    a = rng.normal(size=(m, 3)) * rng.uniform(0.01, 10, (m, 1))
    b = rng.normal(size=m) * 3
    u_ref = rng.normal(size=3)
    u, viol, infeas = project_halfspaces(a, b, u_ref)
    assert not infeas.any()
    np.testing.assert_array_equal(viol, a @ u_ref < b)
    for i in range(m):
        ref = _quadprog(u_ref, a[i : i + 1], b[i : i + 1], None)
        np.testing.assert_allclose(u[i], ref, atol=1e-8)
    assert (np.einsum("ij,ij->i", a, u) >= b - 1e-9).all()


def test_bounded_one_constraint_qp_matches_quadprog() -> None:
    rng = np.random.default_rng(1)
    n_feasible = n_infeasible = 0
    for trial in range(3000):
        bounds = _random_bounds(rng)
        a = rng.normal(size=(1, 3))
        a[0, rng.random(3) < 0.15] = 0.0
        if not a.any():
            a[0, 0] = 1.0
        b = rng.normal(size=1) * 4
        u_ref = rng.normal(size=3) * 3
        u, viol, infeas = project_halfspaces(a, b, u_ref, bounds)
        ref = _quadprog(u_ref, a, b, bounds)
        if ref is None:
            assert infeas[0], f"trial {trial}: quadprog infeasible, closed form not"
            n_infeasible += 1
            # the box point that maximises a.u, closest to u_ref
            assert (u[0] >= bounds.lower - 1e-12).all() and (u[0] <= bounds.upper + 1e-12).all()
        else:
            assert not infeas[0], f"trial {trial}: closed form infeasible, quadprog not"
            np.testing.assert_allclose(u[0], ref, atol=1e-8, err_msg=f"trial {trial}")
            assert a[0] @ u[0] >= b[0] - 1e-9
            n_feasible += 1
        assert viol[0] == (a[0] @ u_ref < b[0])
    assert n_feasible > 1000 and n_infeasible > 50


def test_bounded_clipping_afterwards_would_be_wrong() -> None:
    # The exact bounded solution differs from clipping the unbounded projection.
    a = np.array([[1.0, 1.0, 0.0]])
    b = np.array([2.0])
    bounds = Bounds([-10, -10, -10], [0.5, 10, 10])
    u, _, _ = project_halfspaces(a, b, np.zeros(3), bounds)
    np.testing.assert_allclose(u[0], [0.5, 1.5, 0.0])
    clipped = np.minimum(np.array([1.0, 1.0, 0.0]), bounds.upper)
    assert a[0] @ clipped < b[0]


def test_zero_gradient_row_is_infeasible_not_nan() -> None:
    u, viol, infeas = project_halfspaces(np.zeros((2, 3)), np.array([1.0, -1.0]), np.ones(3))
    assert viol.tolist() == [True, False]
    assert infeas.tolist() == [True, False]
    np.testing.assert_array_equal(u, np.ones((2, 3)))


@pytest.mark.parametrize("with_bounds", [False, True])
def test_global_qp_matches_quadprog(with_bounds: bool) -> None:
    rng = np.random.default_rng(2 + with_bounds)
    agree_feasible = agree_infeasible = 0
    for trial in range(1500):
        m = int(rng.integers(1, 30))
        a = rng.normal(size=(m, 3))
        s = rng.choice([0.5, 2.0, 5.0])
        b = (rng.normal(size=m) - rng.choice([0.0, 1.0, 2.0])) * s
        u_ref = rng.normal(size=3) * 2
        bounds = _random_bounds(rng) if with_bounds else None
        res = solve_qp(a, b, u_ref, bounds)
        ref = _quadprog(u_ref, a, b, bounds)
        if ref is None:
            assert res.status is SolverStatus.RELAXED, f"trial {trial}: {res.status}"
            assert np.isfinite(res.u_safe).all() and res.slack > 0
            agree_infeasible += 1
            continue
        assert res.status.ok, f"trial {trial}: {res.status}"
        np.testing.assert_allclose(res.u_safe, ref, atol=1e-8, err_msg=f"trial {trial}")
        assert (a @ res.u_safe >= b - 1e-8).all()
        if bounds is not None:
            assert (res.u_safe >= bounds.lower - 1e-9).all() and (res.u_safe <= bounds.upper + 1e-9).all()
        if res.status is SolverStatus.UNCONSTRAINED:
            np.testing.assert_array_equal(res.u_safe, u_ref)
        agree_feasible += 1
    assert agree_feasible > 500 and agree_infeasible > 50


def test_global_qp_exact_paths_and_warm_start() -> None:
    rng = np.random.default_rng(7)
    for _ in range(500):
        m = int(rng.integers(2, 12))
        a = rng.normal(size=(m, 3))
        b = rng.normal(size=m)
        u_ref = rng.normal(size=3)
        cold = solve_qp(a, b, u_ref)
        if not cold.status.ok:
            continue
        warm = solve_qp(a, b, u_ref, warm_start=cold.active)
        np.testing.assert_allclose(warm.u_safe, cold.u_safe, atol=1e-10)
        # a wrong warm start must not change the answer
        wrong = solve_qp(a, b, u_ref, warm_start=[0, 1])
        np.testing.assert_allclose(wrong.u_safe, cold.u_safe, atol=1e-9)
        # deterministic
        np.testing.assert_array_equal(solve_qp(a, b, u_ref).u_safe, cold.u_safe)


def test_relaxation_semantics() -> None:
    # Two opposite rows that cannot both hold: u_x >= 1 and -u_x >= 1.
    a = np.array([[1.0, 0, 0], [-1.0, 0, 0], [0, 1.0, 0]])
    b = np.array([1.0, 1.0, -5.0])
    res = solve_qp(a, b, np.array([0.0, 0.5, 0.0]))
    assert res.status is SolverStatus.RELAXED
    np.testing.assert_allclose(res.u_safe, [0.0, 0.5, 0.0], atol=1e-6)
    assert res.slack == pytest.approx(1.0, abs=1e-3)
    # rows the reference satisfies stay hard
    assert a[2] @ res.u_safe >= b[2]


def test_globalcbf_on_obstacles_satisfies_rows_and_never_raises() -> None:
    rng = np.random.default_rng(11)
    obs = Obstacles(
        planes=Planes([[0, 0, 1.0], [0, 0, -1.0]], [[0, 0, -2.5], [0, 0, 2.5]], offset=1.0),
        superellipsoids=Superellipsoids(rng.uniform(-4, 4, (8, 3)), np.full((8, 3), 0.5), 4, margin=0.717),
        distances=Distances(rng.uniform(-4, 4, (4, 3)), 0.5),
    )
    g = GlobalCBF("paper")
    for _ in range(300):
        st = State(rng.uniform(-5, 5, 3), rng.normal(size=3) * 3, rng.uniform(-3, 3))
        u_ref = rng.normal(size=3) * 5
        res = g.solve(st, u_ref, obs, force=True)
        assert np.isfinite(res.u_safe).all() and res.force is not None
        if res.status.ok:
            vals = obs.evaluate(st.q, st.v, sensing_range=g.sensing_range)
            b = -(vals.curv + 6 * vals.grad @ st.v + 6 * vals.h)
            rows = vals.in_range
            assert (vals.grad[rows] @ res.u_safe >= b[rows] - 1e-7 * (1 + np.abs(b[rows]))).all()
    # inside an obstacle, at its centre: infeasible row, finite result, status relaxed
    st = State([0, 0, 0], [0, 0, 0])
    inside = Obstacles(distances=Distances([[0.0, 0, 0]], 1.0))
    res = g.solve(st, np.zeros(3), inside)
    assert res.status is SolverStatus.RELAXED and np.isfinite(res.u_safe).all()


def test_bad_inputs_raise_value_errors() -> None:
    g = GlobalCBF()
    obs = Obstacles(distances=Distances([[0.0, 0, 0]], 1.0))
    with pytest.raises(CBFError):
        g.solve(State([3, 0, 0], [0, 0, 0]), [math.nan, 0, 0], obs)
    with pytest.raises(CBFError):
        solve_qp(np.ones((2, 3)), np.array([1.0, math.nan]), np.zeros(3))
    with pytest.raises(CBFError):
        GlobalCBF(k3=1.0)
    with pytest.raises(CBFError):
        GlobalCBF(k1=-1.0)
    with pytest.raises(CBFError):
        Bounds([1, 1, 1], [0, 0, 0])


def test_force_feedback_mappings() -> None:
    d_world = np.array([1.0, 2.0, 3.0])
    f = force_feedback(d_world, np.zeros(3), 0.0, gain=2.0, axes="body")
    np.testing.assert_allclose(f, [2, 4, 6])
    # paper: (right, up, -forward) = (-left, up, -forward)
    np.testing.assert_allclose(force_feedback(d_world, np.zeros(3), 0.0, axes="paper"), [-4, 6, -2])
    # yaw 90 deg: world +y is body forward
    np.testing.assert_allclose(force_feedback([0, 1.0, 0], np.zeros(3), math.pi / 2, gain=1.0), [1, 0, 0], atol=1e-12)
    lim = force_feedback(d_world, np.zeros(3), 0.0, gain=2.0, limit=1.0)
    assert np.linalg.norm(lim) == pytest.approx(1.0)
    np.testing.assert_allclose(lim / np.linalg.norm(lim), d_world / np.linalg.norm(d_world))
    with pytest.raises(CBFError):
        force_feedback(d_world, np.zeros(3), 0.0, axes="falcon")


def test_dynamics_helpers() -> None:
    from aerohaptix.cbf import DoubleIntegrator, body_to_world, ecbf_rows, world_to_body

    dyn = DoubleIntegrator(0.1)
    st = dyn.step(State([0, 0, 0], [1.0, 0, 0], 0.5), [0, 2.0, 0])
    np.testing.assert_allclose(st.q, [0.1, 0.01, 0])
    np.testing.assert_allclose(st.v, [1.0, 0.2, 0])
    assert st.yaw == 0.5
    with pytest.raises(CBFError):
        DoubleIntegrator(0.0)
    vec = np.array([1.0, 2.0, 3.0])
    np.testing.assert_allclose(body_to_world(world_to_body(vec, 0.7), 0.7), vec)
    np.testing.assert_allclose(world_to_body([0, 1.0, 0], math.pi / 2), [1, 0, 0], atol=1e-12)
    obs = Obstacles(distances=Distances([[2.0, 0, 0]], 1.0))
    vals = obs.evaluate([0, 0, 0], [1.0, 0, 0])
    a, b = ecbf_rows(vals, np.array([1.0, 0, 0]), 6.0, 6.0)
    np.testing.assert_allclose(a, [[-1.0, 0, 0]])
    np.testing.assert_allclose(b, [-(0.0 + 6 * -1.0 + 6 * 1.0)])


def test_nearly_contradictory_rows_ask_for_an_impossible_input_unless_bounded_by_the_vehicle():
    """The 38,039 m/s^2 frame: two walls' rows push opposite ways and a third row's tiny z gradient
    is the only way to satisfy all three, so the unbounded QP ('paper') answers 'optimal' with a
    huge vertical input; the default preset's bounds (the vehicle's authority) cap it."""
    from aerohaptix.cbf.presets import AUTHORITY, DEFAULT, PAPER

    # u_x >= -0.5 and -u_x >= 2 contradict each other; the second row's (and the bar's) tiny z
    # gradient is the only way out
    a = np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 1e-4], [0.0, -1.4248, 1e-4]])
    b = np.array([-0.5, 2.0, 1.0])
    u_ref = np.array([1.6, 0.1, 0.0])
    free = solve_qp(a, b, u_ref, bounds=PAPER.bounds)
    assert free.status == SolverStatus.OPTIMAL
    assert np.linalg.norm(free.u_safe - u_ref) > 1e4  # "optimal", and no vehicle can follow it
    bounded = solve_qp(a, b, u_ref, bounds=DEFAULT.bounds)
    assert bounded.status == SolverStatus.RELAXED
    assert np.linalg.norm(bounded.u_safe) <= AUTHORITY + 1e-9
    assert np.linalg.norm(bounded.u_safe - u_ref) < AUTHORITY
