"""aerohaptix.loop: one frame for simulated and live flights, one log schema, one compute_metrics."""

from __future__ import annotations

import threading
import time

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aerohaptix.loop import (
    CONDITIONS,
    FrameSnapshot,
    LoopError,
    OperatorCommand,
    compute_metrics,
    get_condition,
    read_log,
    run_flight,
)
from aerohaptix.sim import generate_scene, run_trial, sample_operator
from aerohaptix.sim.world import SimWorld
from aerohaptix.teleop.inputs import ScriptedInput
from aerohaptix.teleop.loop import TeleopLoop
from aerohaptix.vest import Vest
from aerohaptix.vest.transports.virtual import VirtualTransport, VirtualVest
from test_teleop_loop import (  # the same scripted flight as the teleop tests
    _script,
    _ScriptOperator,
)

# columns that measure the machine, not the flight
_MACHINE = ("cost_", "wall_ns")


def _same_flight(a: pd.DataFrame, b: pd.DataFrame) -> None:
    cols = [c for c in a.columns if not c.startswith(_MACHINE)]
    assert cols == [c for c in b.columns if not c.startswith(_MACHINE)]
    pd.testing.assert_frame_equal(a[cols].reset_index(drop=True), b[cols].reset_index(drop=True),
                                  check_categorical=False)


@pytest.mark.parametrize("condition", ["NA", "FSC", "VSC", "VSA"])
def test_a_scripted_operator_in_the_live_loop_writes_the_simulated_trials_log(condition, tmp_path):
    scene = generate_scene("forward", seed=3)
    trial = run_trial(scene, condition, _ScriptOperator(), max_time=8.0)
    world = SimWorld(scene)
    vest = None
    if get_condition(condition).feedback == "vibration":
        # the vest opened as run_trial opens it (the layout's JSON firmware), the wire on the flight's clock
        from aerohaptix.vest.opening import open_vest

        vest = open_vest("aerohaptix-32", "virtual", clock=lambda: world.frame_t, keepalive_hz=0.0,
                         install_signal_handlers=False, open=False)
    force = _Hand() if get_condition(condition).feedback == "force" else None
    try:
        live = TeleopLoop(world, ScriptedInput(_script), vest=vest, force_device=force, condition=condition,
                          lock_yaw=True, realtime=False, log=tmp_path / "live.parquet").run(8.0)
    finally:
        if vest is not None:
            vest.close()
    # run_trial runs ceil(8 s * 50) + 1 frames at most, the live loop 8 s worth
    n = min(len(trial.log), live.frames)
    assert n >= 380
    _same_flight(trial.log.iloc[:n], live.log.iloc[:n])
    if condition in ("VSC", "VSA"):
        assert (trial.log.filter(like="felt_").to_numpy() > 0).any()  # it did vibrate, and it was felt
    back = read_log(tmp_path / "live.parquet")
    assert back.meta["kind"] == "live" and back.meta["condition"] == condition
    assert back.scene.tunnel.length == scene.tunnel.length and len(back.scene.obstacles) == len(scene.obstacles)
    _same_flight(back.frame, live.log)


class _Hand:
    def __init__(self):
        self.forces = []

    def set_force(self, f):
        self.forces.append(np.asarray(f, float).copy())


def test_compute_metrics_takes_a_live_log_and_a_simulated_one_alike(tmp_path):
    scene = generate_scene("right", seed=5)
    trial = run_trial(scene, "NA", sample_operator(2), seed=4)
    path = tmp_path / "t.parquet"
    trial.save_log(path)
    back = read_log(path)
    assert compute_metrics(back.frame, goal=scene.tunnel.length, barrier=scene.to_cbf("paper")) == trial.metrics
    assert back.meta["kind"] == "sim" and back.meta["settings"]["seed"] == 4
    assert back.layout is not None and len(back.layout) == 32


def test_a_simulated_operator_flies_the_live_loop():
    from aerohaptix.sim.pilot import SimulatedOperator

    scene = generate_scene("forward", seed=1)
    op = SimulatedOperator(sample_operator(3), seed=np.random.default_rng([0, 7]))
    res = run_flight(SimWorld(scene), op, "NA", realtime=False, max_time=120.0, yaw_free=False)
    assert res.stop_reason == "goal" and res.metrics["completed"]
    assert res.metrics["distance_m"] > 45


def test_observers_get_every_frame_and_a_snapshot_of_what_the_vest_was_sent():
    scene = generate_scene("forward", seed=2)
    seen: list[FrameSnapshot] = []
    trial = run_trial(scene, "VSC", sample_operator(1), seed=1, max_time=10.0, observers=(seen.append,))
    assert [s.frame for s in seen] == list(range(trial.frames))
    lv = trial.log[[f"level_{k:02d}" for k in range(32)]].to_numpy()
    felt = trial.log[[f"felt_{k:02d}" for k in range(32)]].to_numpy()
    for k in (0, trial.frames // 2, trial.frames - 1):
        s = seen[k]
        assert s.condition == "VSC" and s.t == pytest.approx(trial.log["t"].iloc[k])
        assert np.array_equal(s.q, trial.log[["qx", "qy", "qz"]].to_numpy()[k])
        assert np.array_equal(s.levels if s.levels is not None else np.zeros(32), lv[k])
        assert np.array_equal(s.felt, felt[k])
        assert s.along == pytest.approx(trial.log["along"].iloc[k])
        assert s.frame_seconds > 0


def test_conditions_are_data_and_bad_settings_name_the_field():
    assert set(CONDITIONS) == {"NA", "FSC", "VSC", "FSA", "VSA"}
    assert get_condition("VSA").assist and get_condition("FSC").device == "falcon"
    with pytest.raises(LoopError, match="condition.*'XX'") as info:
        get_condition("XX")
    assert info.value.field == "condition" and info.value.value == "XX"
    scene = generate_scene("forward", seed=0)
    with pytest.raises(LoopError, match="frame_rate"):
        run_flight(SimWorld(scene), _ScriptOperator(), "NA", frame_rate=0)
    with pytest.raises(LoopError, match="vest"):
        run_flight(SimWorld(scene), _ScriptOperator(), "VSC")
    with pytest.raises(LoopError, match="operator"):
        run_flight(SimWorld(scene), object(), "NA")

    class _Bad:
        def reset(self, scene):
            pass

        def act(self, obs):
            return OperatorCommand(np.array([1.0, 2.0]))

    with pytest.raises(LoopError, match="operator.*frame 0"):
        run_flight(SimWorld(scene), _Bad(), "NA")


def test_the_log_grows_past_its_planned_length():
    scene = generate_scene("forward", seed=0)
    res = run_flight(SimWorld(scene), _ScriptOperator(), "NA", max_time=None, max_frames=5000, stop_at_goal=False)
    assert res.frames == 5000 and (res.log["frame"].to_numpy() == np.arange(5000)).all()
    assert res.log["t"].iloc[-1] == pytest.approx(4999 / 50)


def test_read_log_names_the_file_when_it_is_not_a_log(tmp_path):
    bad = tmp_path / "x.parquet"
    bad.write_bytes(b"not parquet")
    with pytest.raises(LoopError, match="x.parquet"):
        read_log(bad)
    with pytest.raises(LoopError, match="no such file"):
        read_log(tmp_path / "missing.parquet")


@pytest.mark.parametrize("direction", ["forward", "right", "upward"])
@pytest.mark.parametrize("preset", ["paper", "default"])
def test_inside_barrier_agrees_with_evaluating_every_position(direction, preset):
    from aerohaptix.cbf.barriers import KIND_CODES
    from aerohaptix.loop.metrics import inside_barrier

    scene = generate_scene(direction, 3)
    ob = scene.to_cbf(preset)
    lo, hi = scene.tunnel.bounds
    q = np.random.default_rng(1).uniform(lo, hi, (600, 3))
    rows = np.asarray(ob.kinds) != KIND_CODES["plane"]
    brute = np.array([np.any(ob.evaluate(x, np.zeros(3)).h[rows] < 0) for x in q])
    assert brute.any() and not brute.all()
    assert np.array_equal(inside_barrier(q, ob), brute)


class _Sleepy:
    """An operator that loses wall time in some frames (a busy machine), otherwise the inner one."""

    def __init__(self, inner, every: int, seconds: float) -> None:
        self.inner, self.every, self.seconds, self.k = inner, every, seconds, 0

    def reset(self, scene):
        self.inner.reset(scene)

    def act(self, obs):
        self.k += 1
        if self.every and self.k % self.every == 0:
            time.sleep(self.seconds)
        return self.inner.act(obs)


def test_an_unpaced_flight_on_a_wall_clock_virtual_vest_feels_the_same_however_fast_the_machine_runs():
    from aerohaptix.sim.pilot import SimulatedOperator
    from aerohaptix.vest import builtin_layout

    scene = generate_scene("forward", seed=1)
    lay = builtin_layout("aerohaptix-32")

    def fly(every: int, seconds: float, uptime: float):
        tr = VirtualTransport(VirtualVest.from_layout(lay))  # its own wall clock, as `study run --fast` has it
        wall = tr.clock
        tr.clock = lambda: wall() + uptime  # a session that has run for `uptime` s
        ticks: list[float] = []  # wall times of the keep-alive's sends
        real_send = tr.send

        def send(cmds):
            if threading.current_thread().name == "aerohaptix-vest-keepalive":
                ticks.append(time.perf_counter())
            return real_send(cmds)

        tr.send = send
        frames: list[float] = []  # wall time after each frame
        with Vest(lay, tr, keepalive_hz=100.0, install_signal_handlers=False) as vest:
            time.sleep(0.05)  # the keep-alive and the wall clock run before the flight
            op = SimulatedOperator(sample_operator(3), seed=np.random.default_rng([3, 7]), directions=lay.directions)
            res = run_flight(SimWorld(scene, preset="default"), _Sleepy(op, every, seconds), "VSC", vest=vest,
                             preset="default", realtime=False, max_frames=400,
                             observers=[lambda snap: frames.append(time.perf_counter())])
            after = tr.clock()
        return res, [x for x in ticks if frames[0] < x < frames[-1]], ticks, after

    a, _, _, _ = fly(0, 0.0, 0.0)
    b, ticks_during, ticks, after_b = fly(7, 0.004, 4321.5)  # ~0.23 s of wall time lost: ~23 ticks if they ran
    machine = [c for c in a.log.columns if c.startswith(_MACHINE)]
    pd.testing.assert_frame_equal(a.log.drop(columns=machine), b.log.drop(columns=machine), check_exact=True)
    assert a.log["vest_commands"].sum() > 0 and (a.log[[f"felt_{k:02d}" for k in range(32)]].to_numpy() > 0).any()
    assert ticks and not ticks_during  # the keep-alive ran before the flight, not during it
    # the clock went on from where the flight left it (400 frames = 8 s), not back to the wall clock
    assert after_b >= 4321.5 + 400 / 50.0


def test_a_state_beyond_the_cbfs_range_stops_the_flight_with_the_field_named():
    class _FarWorld(SimWorld):
        def state(self):
            ws = super().state()
            return ws._replace(q=ws.q + 2e6)

    with pytest.raises(LoopError, match=r"state\(\) gave a bad state at frame 0.*within \+-1e\+06"):
        run_flight(_FarWorld(generate_scene("forward", seed=0)), _ScriptOperator(), "NA", max_frames=3)


@settings(max_examples=200, deadline=None)
@given(st.lists(st.tuples(st.integers(0, 40), st.lists(st.integers(0, 15), min_size=3, max_size=3)), max_size=12),
       st.integers(0, 45))
def test_levels_filled_forward_hold_each_change_until_the_next(changes, n):
    from aerohaptix.loop.log import _fill_forward

    changes = sorted(((i, np.array(r, dtype=np.int64)) for i, r in changes), key=lambda c: c[0])
    want = np.zeros((n, 3), dtype=np.int8)
    for k, (i0, row) in enumerate(changes):  # the reference: each row until the next change
        i1 = changes[k + 1][0] if k + 1 < len(changes) else n
        want[i0:i1] = row
    got = _fill_forward(changes, n, 3)
    assert got.flags.c_contiguous and np.array_equal(got.T, want)


class _Fixed:
    """An operator holding one command."""

    def __init__(self, v_cmd) -> None:
        self.v_cmd = np.asarray(v_cmd, dtype=float)

    def reset(self, scene):
        pass

    def act(self, obs):
        return OperatorCommand(self.v_cmd.copy())


def test_a_command_beyond_the_cbfs_range_gets_the_cbfs_own_error():
    from aerohaptix.cbf import CBFError

    with pytest.raises(CBFError, match="u_ref"):
        run_flight(SimWorld(generate_scene("forward", seed=0)), _Fixed([3e6, 0.0, 0.0]), "NA", max_frames=3)


@pytest.mark.parametrize("condition", ["NA", "VSC"])
def test_any_renderer_with_the_public_methods_flies_and_gives_the_built_in_ones_answers(condition):
    from aerohaptix.cbf import GlobalCBF, MultiCBF
    from aerohaptix.vest import builtin_layout

    class _PublicOnly:
        """The built-in renderer seen only through its public render()/solve()."""

        def __init__(self, inner) -> None:
            self.inner = inner
            self.calls = 0

        def solve(self, state, u_ref, obstacles):
            self.calls += 1
            return self.inner.solve(state, u_ref, obstacles)

        def render(self, state, u_ref, obstacles):
            self.calls += 1
            return self.inner.render(state, u_ref, obstacles)

    scene = generate_scene("forward", seed=2)
    lay = builtin_layout("aerohaptix-32")
    inner = MultiCBF(lay, "default") if condition == "VSC" else GlobalCBF("default")
    if condition == "NA":
        del _PublicOnly.render  # a global-CBF renderer has solve() only
    wrapped = _PublicOnly(inner)

    def fly(renderer):
        vest = None
        if condition == "VSC":
            vest = Vest(lay, VirtualTransport(VirtualVest.from_layout(lay), clock=lambda: 0.0),
                        keepalive_hz=0.0, install_signal_handlers=False)
        return run_flight(SimWorld(scene, preset="default"), _Fixed([4.0, 0.3, 0.0]), condition, preset="default",
                          vest=vest, renderer=renderer, max_frames=400)

    a = fly(wrapped)
    b = fly(MultiCBF(lay, "default") if condition == "VSC" else GlobalCBF("default"))
    assert wrapped.calls == 400
    _same_flight(a.log, b.log)
    assert (a.log["solver_status"] != "unconstrained").any()  # the barriers acted


def test_a_world_may_give_its_state_as_plain_sequences_and_a_malformed_one_is_named():
    from aerohaptix.loop import WorldState

    class _ListWorld(SimWorld):
        def state(self):
            ws = super().state()
            return WorldState(ws.t, ws.q.tolist(), tuple(ws.v.tolist()), ws.yaw)

    scene = generate_scene("forward", seed=0)
    a = run_flight(_ListWorld(scene), _ScriptOperator(), "NA", max_frames=40)
    b = run_flight(SimWorld(scene), _ScriptOperator(), "NA", max_frames=40)
    _same_flight(a.log, b.log)

    class _BadWorld(SimWorld):
        def state(self):
            ws = super().state()
            return ws._replace(v=ws.v[:2])

    with pytest.raises(LoopError, match=r"world: state\(\) must give .* \(frame 0\)"):
        run_flight(_BadWorld(scene), _ScriptOperator(), "NA", max_frames=3)
