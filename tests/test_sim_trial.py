"""Trials: determinism by seed, the assisted variants never collide, the log's fields."""

from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from aerohaptix.loop.metrics import compute_metrics
from aerohaptix.sim.pilot import sample_operator
from aerohaptix.sim.scene import GeneratorConfig, SceneError, Tunnel, generate_scene
from aerohaptix.sim.trial import CONDITIONS, STAGES, run_trial
from aerohaptix.sim.world import VehicleParams


def _short(direction, seed, n=6, length=20.0):
    return generate_scene(direction, seed, config=GeneratorConfig(n_obstacles=n, along_range=(4.0, 17.0)),
                          tunnel=replace(Tunnel(direction=direction), length=length))


@pytest.mark.parametrize("condition", ["NA", "FSC", "VSC"])
def test_trial_is_deterministic_by_seed(condition):
    scene = _short("right", 1)
    a = run_trial(scene, condition, sample_operator(2), seed=5, max_time=20)
    b = run_trial(scene, condition, sample_operator(2), seed=5, max_time=20)
    c = run_trial(scene, condition, sample_operator(2), seed=6, max_time=20)
    cost = [col for col in a.log.columns if col.startswith("cost_")]
    pd.testing.assert_frame_equal(a.log.drop(columns=cost), b.log.drop(columns=cost))
    assert a.metrics == b.metrics
    assert not np.array_equal(a.log[["qx", "qy", "qz"]].to_numpy()[: len(c.log)][-1],
                              c.log[["qx", "qy", "qz"]].to_numpy()[-1])


# the assisted variants apply u_safe: the vehicle must never touch an obstacle or a wall, and
# gets through. Under the paper preset only where its barriers match the scene: in the upward
# tunnel it builds each horizontal bar as a vertical column (ignore_rotations), which neither
# covers the bar's ends nor leaves the shaft open
@pytest.mark.parametrize("preset, direction", [("default", "forward"), ("default", "right"),
                                               ("default", "upward"), ("paper", "forward"), ("paper", "right")])
@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("condition", ["VSA", "FSA"])
def test_assisted_flights_never_collide(preset, direction, seed, condition):
    scene = generate_scene(direction, seed)
    r = run_trial(scene, condition, sample_operator(seed), seed=seed, max_time=60, preset=preset)
    assert r.metrics["collided_frames"] == 0
    assert r.metrics["collision_events"] == 0
    assert r.log["along"].max() > 10.0  # it did fly
    if preset == "default":
        assert r.metrics["completed"]


def test_unassisted_blind_flight_can_collide():
    # the same machinery does report collisions: NA in the right tunnel, flying blind, hits things
    hits = 0
    for seed in range(3):
        r = run_trial(generate_scene("right", seed), "NA", sample_operator(seed), seed=seed, max_time=60)
        hits += r.metrics["collision_events"]
    assert hits > 0


def test_log_has_the_authors_fields_levels_and_costs():
    scene = _short("forward", 0)
    r = run_trial(scene, "VSC", sample_operator(0), seed=0, max_time=20)
    log = r.log
    for col in ["t", "t_ns", "qx", "vx", "quat_w", "quat_z", "collided", "collision_object", "collision_name",
                "collision_x", "vcmd_x", "yaw_input", "u_ref_x", "u_safe_x", "solver_status", "input_diff_x",
                "input_disagreement", "vest_commands", "vest_wire_latency_s", "visible_obstacles"]:
        assert col in log.columns
    assert [c for c in log.columns if c.startswith("level_")] == [f"level_{k:02d}" for k in range(32)]
    assert {f"cost_{s}_ns" for s in STAGES} <= set(log.columns)
    assert log["level_00"].dtype == np.int8
    lev = log[[f"level_{k:02d}" for k in range(32)]].to_numpy()
    assert lev.max() <= 15 and lev.min() >= 0
    assert (lev > 0).any()  # the walls alone make the vest vibrate
    # the vest's wire timing is in the loop: felt levels trail the sent levels
    felt = log[[f"felt_{k:02d}" for k in range(32)]].to_numpy()
    first_sent = int(np.argmax((lev > 0).any(axis=1)))
    first_felt = int(np.argmax((felt > 0).any(axis=1)))
    assert first_felt > first_sent
    lat = log["vest_wire_latency_s"].dropna()
    # Bluetooth 14 ms plus the chain; the study's JSON firmware takes one command a write (stops
    # twice), so a frame that changes several actuators queues a few writes behind each other
    assert (lat > 0.014).all() and (lat < 0.3).all()
    # the metrics are recomputable from the log
    assert compute_metrics(log, goal=20.0, barrier=r.scene.to_cbf("paper")) == r.metrics
    assert r.metrics["barrier_frames"] >= 0
    assert r.metrics["completed"] is True
    assert r.log["along"].iloc[-1] > 20.0
    assert r.frames == len(log)


def test_na_has_no_feedback_but_disagreement_is_computed():
    scene = _short("upward", 2)
    r = run_trial(scene, "NA", sample_operator(1), seed=0, max_time=20)
    assert (r.log[[c for c in r.log.columns if c.startswith("level_")]].to_numpy() == 0).all()
    assert r.metrics["input_disagreement"] > 0
    assert (r.log[["force_x", "force_y", "force_z"]].to_numpy() == 0).all()
    f = run_trial(scene, "FSC", sample_operator(1), seed=0, max_time=20)
    assert np.abs(f.log[["force_x", "force_y", "force_z"]].to_numpy()).max() > 0


def test_heading_locked_except_upward():
    for d in ("forward", "right"):
        r = run_trial(_short(d, 0), "NA", sample_operator(0), seed=0, max_time=10)
        assert (r.log["yaw"] == 0).all()


def test_bad_condition_and_settings():
    scene = _short("forward", 0)
    with pytest.raises(SceneError, match="condition"):
        run_trial(scene, "XYZ")
    with pytest.raises(SceneError, match="frame_rate"):
        run_trial(scene, "NA", frame_rate=0)
    assert set(CONDITIONS) == {"NA", "FSC", "VSC", "FSA", "VSA"}


def test_frame_rate_is_configurable(tmp_path):
    scene = _short("forward", 0)
    r = run_trial(scene, "NA", sample_operator(0), seed=0, frame_rate=100.0, max_time=20)
    assert np.diff(r.log["t"].to_numpy())[0] == pytest.approx(0.01)
    p = r.save_log(tmp_path / "log.parquet")
    assert pd.read_parquet(p).shape == r.log.shape
    r.save_log(tmp_path / "log.csv", csv=True)
    assert (tmp_path / "log.csv").stat().st_size > 0


class _Turner:
    """A stand-in operator holding the yaw stick over: checks the heading rules of the loop."""

    def __init__(self, yaw_input):
        from aerohaptix.sim.pilot import OperatorParams

        self.params = OperatorParams()
        self.n_known = 0
        self.yaw_input = yaw_input

    def reset(self, scene, seed=None):
        pass

    def known(self, t):
        return []

    def act(self, obs):
        from aerohaptix.sim.pilot import OperatorCommand

        return OperatorCommand(v_cmd=np.array([0.0, 0.0, 0.5]), yaw_input=self.yaw_input)


@pytest.mark.parametrize("direction, turns", [("forward", False), ("right", False), ("upward", True)])
def test_yaw_rate_control_only_in_the_upward_tunnel(direction, turns):
    r = run_trial(_short(direction, 0), "NA", _Turner(1.0), seed=0, max_time=1.0)
    yaw = r.log["yaw"].to_numpy()
    if turns:
        assert yaw[-1] == pytest.approx(np.radians(60.0) * r.log["t"].iloc[-1], rel=1e-6)
    else:
        assert (yaw == 0).all()
    # inside the dead band the yaw stick does nothing
    r = run_trial(_short(direction, 0), "NA", _Turner(0.25), seed=0, max_time=1.0)
    assert (r.log["yaw"] == 0).all()


class _Scripted:
    """A stand-in operator that ignores every feedback: a fixed body-frame schedule.

    With it, a trial's path can only depend on the CBF if the CBF moves the drone.
    """

    def __init__(self, schedule, yaw_input=0.0):
        from aerohaptix.sim.pilot import OperatorParams

        self.params = OperatorParams()
        self.n_known = 0
        self.schedule = schedule
        self.yaw_input = yaw_input

    def reset(self, scene, seed=None):
        pass

    def act(self, obs):
        from aerohaptix.sim.pilot import OperatorCommand

        return OperatorCommand(v_cmd=np.asarray(self.schedule(obs.t), float), yaw_input=self.yaw_input)


def _weave(t):
    # forward at 3 m/s, weaving left/right and up/down so walls and obstacles come close
    return (3.0, 2.0 * np.sin(0.8 * t), 1.5 * np.sin(0.5 * t))


@pytest.mark.parametrize("direction", ["forward", "upward"])
def test_assistance_is_off_in_na_fsc_vsc_and_on_in_fsa_vsa(direction):
    scene = _short(direction, 3, n=8)
    yaw_in = 0.5 if direction == "upward" else 0.0  # the upward tunnel turns: the body frame rotates
    runs = {c: run_trial(scene, c, _Scripted(_weave, yaw_in), seed=0, max_time=8) for c in CONDITIONS}
    state = ["qx", "qy", "qz", "vx", "vy", "vz", "yaw", "collided"]
    na = runs["NA"].log
    assert (na["input_disagreement"] > 0.1).sum() > 20  # the CBF did object, often
    for c in ("FSC", "VSC"):
        # the CBF never moved the drone: the same path as NA, frame for frame
        pd.testing.assert_frame_equal(runs[c].log[state], na[state])
        # and the disagreement is the global CBF's in every condition (VSC: MultiCBF's global QP)
        for col in ("u_safe_x", "u_safe_y", "u_safe_z", "input_disagreement"):
            np.testing.assert_allclose(runs[c].log[col], na[col], atol=1e-9)
    for c in ("FSA", "VSA"):
        d = np.abs(runs[c].log[["qx", "qy", "qz"]].to_numpy()[:100] - na[["qx", "qy", "qz"]].to_numpy()[:100])
        assert d.max() > 0.05  # assistance applied u_safe


def test_u_ref_is_the_rotated_command_minus_the_velocity():
    scene = _short("upward", 1)
    r = run_trial(scene, "NA", _Scripted(_weave, 0.7), seed=0, max_time=6)
    log = r.log
    yaw = log["yaw"].to_numpy()
    assert np.ptp(yaw) > 1.0  # the heading really turned
    c, s = np.cos(yaw), np.sin(yaw)
    vx, vy, vz = (log[f"vcmd_{a}"].to_numpy() for a in "xyz")
    want = np.column_stack([c * vx - s * vy, s * vx + c * vy, vz]) - log[["vx", "vy", "vz"]].to_numpy()
    np.testing.assert_allclose(log[["u_ref_x", "u_ref_y", "u_ref_z"]].to_numpy(), want, atol=1e-12)
    # the vehicle then tracks v + u_ref = R(yaw) v_cmd: first order with tau, from rest
    vp = VehicleParams()
    first = run_trial(_short("forward", 1), "NA", _Scripted(lambda t: (2.0, 0.0, 0.0)), seed=0, max_time=0.5)
    t = first.log["t"].to_numpy()
    np.testing.assert_allclose(first.log["vx"].to_numpy(), 2.0 * (1 - np.exp(-t / vp.tau)), atol=1e-9)


def test_fsc_force_is_the_papers_falcon_mapping_of_d():
    r = run_trial(_short("forward", 3, n=8), "FSC", _Scripted(_weave), seed=0, max_time=8)
    log = r.log
    f = log[["force_x", "force_y", "force_z"]].to_numpy()
    # the paper preset: d = R^-1 (round3(u_safe) - round3(u_ref)), FLU, as the authors' loop computed it
    du = (np.round(log[["u_safe_x", "u_safe_y", "u_safe_z"]].to_numpy(), 3)
          - np.round(log[["u_ref_x", "u_ref_y", "u_ref_z"]].to_numpy(), 3))
    c, s = np.cos(log["yaw"].to_numpy()), np.sin(log["yaw"].to_numpy())
    d = np.column_stack([c * du[:, 0] + s * du[:, 1], -s * du[:, 0] + c * du[:, 1], du[:, 2]])
    # force = 2.0 * (right, up, -forward) components of d, unclipped
    np.testing.assert_allclose(f, 2.0 * np.column_stack([-d[:, 1], d[:, 2], -d[:, 0]]), atol=1e-9)
    assert np.abs(f).max() > 1.0


def test_idle_is_decided_on_the_operators_command():
    # a command under 0.01 m/s with the yaw stick in its dead band: the vehicle is told to stop,
    # even under assistance, where v + u_safe is far from zero next to a wall
    class _Tiny:
        def reset(self, scene):
            pass

        def act(self, obs):
            from aerohaptix.sim.pilot import OperatorCommand

            fast = obs.t < 1.0
            return OperatorCommand(v_cmd=np.array([3.0 if fast else 0.005, 0.0, 0.0]), yaw_input=0.2)

    r = run_trial(_short("forward", 3, n=8), "VSA", _Tiny(), seed=0, max_time=3)
    cmd = r.log[["cmd_vx", "cmd_vy", "cmd_vz"]].to_numpy()
    late = r.log["t"].to_numpy() >= 1.0
    assert (cmd[late] == 0.0).all()
    assert np.abs(cmd[~late]).max() > 1.0
    u = r.log[["u_safe_x", "u_safe_y", "u_safe_z"]].to_numpy() + r.log[["vx", "vy", "vz"]].to_numpy()
    assert np.abs(u[late]).max() > 0.0  # v + u_safe was not zero: idle is on the command


def test_a_reused_operator_object_repeats_the_flight_for_the_same_seed():
    from aerohaptix.sim.pilot import SimulatedOperator

    scene = _short("forward", 2)
    op = SimulatedOperator(sample_operator(4), seed=123)
    a = run_trial(scene, "NA", op, seed=9, max_time=10)
    b = run_trial(scene, "NA", op, seed=9, max_time=10)  # the same object, its generator already used
    cols = ["qx", "qy", "qz", "vcmd_x", "vcmd_y", "vcmd_z"]
    pd.testing.assert_frame_equal(a.log[cols], b.log[cols])


def test_a_drone_wedged_between_two_bars_is_one_contact_episode():
    """Two parallel bars 0.39 m apart, narrower than the drone (0.6 m wide): pushed into the gap and
    rocked sideways, the drone touches one bar then the other; the authors' rule counts every switch
    as a new event, the contact episode counts it once."""
    from aerohaptix.sim.scene import Obstacle, Scene

    r_bar, gap = 0.3, 0.39
    yc = r_bar + gap / 2
    scene = Scene(tunnel=replace(Tunnel(direction="forward"), length=15.0), name="wedge",
                  obstacles=(Obstacle(0, "cylinder", (6.0, yc, 0.0), (r_bar, r_bar, 2.5), 2, "bar_a"),
                             Obstacle(1, "cylinder", (6.0, -yc, 0.0), (r_bar, r_bar, 2.5), 2, "bar_b")))
    assert gap < 2 * VehicleParams().radius
    rock = _Scripted(lambda t: (2.0, 1.5 if int(t / 0.2) % 2 else -1.5, 0.0))
    r = run_trial(scene, "NA", rock, seed=0, max_time=8.0)
    m = r.metrics
    names = set(r.log.loc[r.log["collided"], "collision_name"])
    assert names == {"bar_a", "bar_b"}  # wedged: both bars touched
    assert not m["completed"]  # the gap is narrower than the drone
    assert m["collision_events"] > 10
    assert m["contact_episodes"] == 1
    assert m["collided_s"] == pytest.approx(m["collided_frames"] * 0.02)
