"""FROZEN BASELINE, not part of the package: the simulator's frame loop as it was before aerohaptix.loop.

``run_trial`` exactly as ``aerohaptix.sim.trial`` had it at commit f192fb3 (one
function with its own inline frame), kept only so benchmarks/bench_sim.py can fly
the same trials through it and through the one frame pipeline in the same process
and report the ratio (issue "One frame pipeline": the shared step must not be
slower).  tests/test_loop_golden.py holds the new pipeline to this code's results
bit for bit.  Do not import it from the package and do not change it.
"""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from aerohaptix.loop.metrics import metrics_from_arrays
from aerohaptix.sim.pilot import Observation, OperatorParams, SimulatedOperator, sample_operator
from aerohaptix.sim.scene import Scene, SceneError
from aerohaptix.sim.world import Camera, CameraParams, Collider, Vehicle, VehicleParams

__all__ = ["CONDITIONS", "STAGES", "TrialResult", "condition_info", "run_trial"]

CONDITIONS: tuple[str, ...] = ("NA", "FSC", "VSC", "FSA", "VSA")
STAGES: tuple[str, ...] = ("camera", "operator", "cbf", "vest", "world", "log")

# condition -> (feedback, device, assistance)
_CONDITIONS: dict[str, tuple[str | None, str, bool]] = {
    "NA": (None, "gamepad", False),
    "FSC": ("force", "falcon", False),
    "VSC": ("vibration", "gamepad", False),
    "FSA": ("force", "falcon", True),
    "VSA": ("vibration", "gamepad", True),
}


def condition_info(condition: str) -> tuple[str | None, str, bool]:
    """(feedback ``None|"force"|"vibration"``, device, assistance) of a condition."""
    try:
        return _CONDITIONS[condition]
    except KeyError:
        raise SceneError(f"condition: expected one of {', '.join(CONDITIONS)}, got {condition!r}") from None


@dataclass
class TrialResult:
    """A finished trial: its per-frame log, metrics and the cost of each stage.

    ``wall_seconds``: the whole :func:`run_trial` call after its imports (set-up,
    frame loop, log assembly and metrics).  ``stage_seconds``: the summed cost of
    each per-frame stage of :data:`STAGES`, plus ``"setup"`` (barriers, renderers,
    collider, camera, virtual vest, operator) and ``"finish"`` (vest closed, log
    DataFrame and metrics), once per trial.  The rest of ``wall_seconds`` is the
    frame loop's own overhead between the timed stages.
    """

    scene: Scene
    condition: str
    operator: OperatorParams
    log: pd.DataFrame
    metrics: dict[str, Any]
    stage_seconds: dict[str, float]
    wall_seconds: float
    frames: int
    obstacle_names: tuple[str, ...]
    actuator_ids: tuple[int, ...]
    actuator_directions: np.ndarray
    collider_names: tuple[str, ...]
    settings: dict[str, Any] = field(default_factory=dict)

    @property
    def frames_per_second(self) -> float:
        """Frames per second of the whole trial (set-up, frame loop and log assembly)."""
        return self.frames / self.wall_seconds if self.wall_seconds > 0 else math.inf

    def save_log(self, path: str | Path, csv: bool = False) -> Path:
        """Write the per-frame log as Parquet (or CSV with ``csv=True``)."""
        path = Path(path)
        if csv:
            self.log.to_csv(path, index=False)
        else:
            self.log.to_parquet(path, index=False)
        return path


def _status_code(status: Any) -> str:
    return str(getattr(status, "value", status))


def _categorical(codes: np.ndarray, labels: list[str]) -> pd.Categorical:
    """``pd.Categorical([labels[c] for c in codes])`` (same sorted categories), without a Python loop per frame."""
    used = np.unique(codes).tolist()
    strs = [labels[c] for c in used]
    cats = sorted(set(strs))
    pos = {x: i for i, x in enumerate(cats)}
    remap = np.zeros(len(labels), dtype=np.int64)
    for c, x in zip(used, strs, strict=True):
        remap[c] = pos[x]
    return pd.Categorical.from_codes(remap[codes], categories=cats)


def _velocity_command(
    v: Any, u: Any, c0: float, c1: float, c2: float, yaw_input: float, vp: VehicleParams
) -> tuple[float, float, float]:
    """The velocity sent to the vehicle: ``v + u`` (u = u_ref or u_safe), or zero when idle.

    Idle as in the authors' loop: the operator's command ``|v_cmd| < idle_speed``
    (0.01 m/s) with the yaw stick inside the dead band.  The test is on the
    operator's command, not on ``v + u``, which differs from it under assistance.
    """
    if math.sqrt(c0 * c0 + c1 * c1 + c2 * c2) < vp.idle_speed and abs(yaw_input) <= vp.yaw_deadband:
        return (0.0, 0.0, 0.0)
    u0, u1, u2 = u.tolist()
    return (v[0] + u0, v[1] + u1, v[2] + u2)


def run_trial(
    scene: Scene,
    condition: str = "VSC",
    operator: OperatorParams | SimulatedOperator | None = None,
    *,
    seed: int = 0,
    preset: str = "paper",
    frame_rate: float = 50.0,
    substeps: int = 2,
    max_time: float = 120.0,
    vehicle: VehicleParams | None = None,
    camera: CameraParams | None = None,
    layout: Any = "aerohaptix-32",
    vest_mode: str = "ble",
    stop_at_goal: bool = True,
) -> TrialResult:
    """Fly ``scene`` once under ``condition`` with a simulated operator; deterministic by ``seed``.

    ``operator``: the participant's parameters (default: drawn by
    :func:`~aerohaptix.sim.pilot.sample_operator` from ``seed``) or a ready
    :class:`SimulatedOperator` (its generator reseeded from ``seed``), or any object
    with ``reset(scene)`` and ``act(observation) -> OperatorCommand``.  ``preset``: the CBF preset (``paper``: the
    authors' constants, or ``default``).  ``layout``: the vest layout (name, file
    or :class:`~aerohaptix.vest.Layout`).  ``vest_mode``: the virtual transport's
    ``"ble"`` (Bluetooth latency + chains) or ``"chain"`` timing.  The flight ends
    past the tunnel's end (``stop_at_goal``) or after ``max_time`` seconds.
    """
    from aerohaptix.cbf import GlobalCBF, MultiCBF, State, force_feedback, get_preset
    from aerohaptix.vest import builtin_layout, load_layout
    from aerohaptix.vest.transports.virtual import VirtualTransport, VirtualVest
    from aerohaptix.vest.vest import Vest

    start = time.perf_counter()

    feedback, device, assist = condition_info(condition)
    if not (frame_rate > 0 and math.isfinite(frame_rate)):
        raise SceneError(f"frame_rate: expected a positive number, got {frame_rate!r}")
    if not (max_time > 0):
        raise SceneError(f"max_time: expected > 0, got {max_time!r}")
    vp = vehicle or VehicleParams()
    cp = camera or CameraParams()
    pre = get_preset(preset)
    vest_freq = int(pre.frequency)
    lay = layout
    if isinstance(lay, str):
        try:
            lay = builtin_layout(lay)
        except (KeyError, ValueError):
            lay = load_layout(lay)
    directions = np.asarray(lay.directions, dtype=float)
    n_act = len(directions)
    ids = tuple(int(i) for i in lay.ids)

    rng = np.random.default_rng([int(seed), 7])
    if isinstance(operator, SimulatedOperator):
        op = operator  # reseeded from the trial's seed, so reusing the object repeats the flight
        op.reset(scene, seed=rng)
    elif hasattr(operator, "act") and hasattr(operator, "reset"):
        op = operator  # a ready operator (anything with reset(scene) and act(observation))
        op.reset(scene)
    else:
        params = operator if isinstance(operator, OperatorParams) else sample_operator(int(seed))
        op = SimulatedOperator(params, seed=rng, device=device,
                               directions=directions if feedback == "vibration" else None,
                               frame_rate=frame_rate)
        op.reset(scene)

    obstacles = scene.to_cbf(preset)
    glob = GlobalCBF(pre.name)
    multi = MultiCBF(lay, pre.name) if feedback == "vibration" else None
    collider = Collider(scene, radius=vp.radius)
    veh = Vehicle(vp, collider, substeps=substeps)
    veh.reset()
    cam = Camera(scene, cp)

    clock_t = [0.0]
    vest = transport = None
    index_of: dict[tuple[int, int], int] = {}
    if feedback == "vibration":
        virt = VirtualVest.from_layout(lay)
        # issue 19's wire in the baseline too (the layout's protocol, the preset's frequency below), so both
        # sides send the same writes and fly the same flights; the frame code itself is as it was
        transport = VirtualTransport(virt, mode=vest_mode, clock=lambda: clock_t[0],
                                     protocol=lay.profile.ble_protocol)
        vest = Vest(lay, transport, keepalive_hz=0.0, install_signal_handlers=False)
        vest.open()
        for k, a in enumerate(lay.actuators):
            index_of[(a.chain, a.address)] = k

    dt = 1.0 / frame_rate
    n_max = int(math.ceil(max_time * frame_rate)) + 1
    # --- log buffers
    # one float row and one int row per frame (a single numpy assignment each)
    # F: t, q(3), v(3), yaw, v_cmd(3), yaw_input, u_ref(3), u_safe(3), force(3), wire latency
    F = np.zeros((n_max, 22))
    # I: collided, object, visible, known, vibrating obstacles, vest commands
    I = np.zeros((n_max, 6), dtype=np.int64)  # noqa: E741
    L_status: list[Any] = []
    L_cpos = np.full((n_max, 3), np.nan)
    L_lev = np.zeros((n_max, n_act), dtype=np.int8)
    L_felt = np.zeros((n_max, n_act), dtype=np.int8)
    L_stage = np.zeros((n_max, len(STAGES)), dtype=np.int64)
    m_obs = len(obstacles)
    L_olev = np.zeros((n_max, m_obs), dtype=np.int8)  # MultiCBF level per barrier row (authors' vib log)
    L_oact = np.full((n_max, m_obs), -1, dtype=np.int16)  # and the actuator it chose

    felt = np.zeros(n_act, dtype=np.int64)
    # actuator levels sent / felt are logged where they change and filled forward after the loop
    lev_changes: list[tuple[int, np.ndarray]] = []
    felt_changes: list[tuple[int, np.ndarray]] = []
    pending: list[tuple[float, int, int, int]] = []  # (time, seq, actuator, duty)
    seq = 0
    force = np.zeros(3)
    goal = scene.tunnel.length
    axis, sign = scene.tunnel.axis, scene.tunnel.sign
    upward = scene.direction == "upward"
    pc = time.perf_counter_ns
    wall0 = time.perf_counter()
    setup = wall0 - start
    n = 0
    n_walls = len(scene.walls)
    last_contact = None
    last_key = None
    for i in range(n_max):
        t = i * dt
        clock_t[0] = t
        qv, vv = veh.q, veh.v  # plain lists: scalar work stays out of numpy
        qv0, qv1, qv2 = qv
        vv0, vv1, vv2 = vv
        q = np.array(qv)
        v = np.array(vv)
        yaw = veh.yaw
        t0 = pc()
        visible = cam.visible(q, yaw)
        t1 = pc()
        # what has reached the person's skin by now
        if pending and pending[0][0] <= t + 1e-12:
            while pending and pending[0][0] <= t + 1e-12:
                _, _, k, duty = heapq.heappop(pending)
                felt[k] = duty
            felt_changes.append((i, felt.copy()))
        cmd = op.act(Observation(t, q, v, yaw, visible, felt if feedback == "vibration" else None,
                                 force if feedback == "force" else None, last_contact))
        t2 = pc()
        v_cmd = cmd.v_cmd
        c0, c1, c2 = v_cmd.tolist()
        c_y, s_y = math.cos(yaw), math.sin(yaw)
        r0, r1, r2 = c_y * c0 - s_y * c1 - vv0, s_y * c0 + c_y * c1 - vv1, c2 - vv2
        u_ref = np.array([r0, r1, r2])
        state = State(q, v, yaw)
        if multi is not None:
            fb = multi.render(state, u_ref, obstacles)
            u_safe = fb.u_safe
            status = fb.status
            levels = fb.levels
            nvib = int(np.count_nonzero(fb.level))
            if nvib:
                L_olev[i] = fb.level
                L_oact[i] = fb.actuator
        else:
            res = glob.solve(state, u_ref, obstacles)
            u_safe = res.u_safe
            status = res.status
            levels = None
            nvib = 0
        t3 = pc()
        ncmd = 0
        wire = math.nan
        if vest is not None:
            # Vest.set sends only changes: skipping unchanged frames sends exactly the same
            lkey = levels.tobytes()
            if lkey != last_key:
                last_key = lkey
                lev_changes.append((i, levels.copy()))
                ncmd = len(vest.set(levels, freq=vest_freq))
            if ncmd:
                rep = transport.last_report
                fin = rep.finished_at
                if fin is not None:
                    wire = fin - rep.t
                for c in rep.commands:
                    for e in c.events:
                        if e.kind in ("run", "stop"):
                            k = index_of.get((e.chain, e.address))
                            if k is not None:
                                seq += 1
                                heapq.heappush(pending, (e.time, seq, k,
                                                         e.state.duty if e.state.running else 0))
        if feedback == "force":
            force = force_feedback(u_safe, u_ref, yaw, gain=pre.force_gain, axes="paper", limit=pre.force_limit)
        t4 = pc()
        yin = float(cmd.yaw_input)
        v_c = _velocity_command(vv, u_safe if assist else u_ref, c0, c1, c2, yin, vp)
        yaw_rate = (yin * vp.yaw_rate if abs(yin) > vp.yaw_deadband else 0.0) if upward else 0.0
        contact = veh.step(v_c, yaw_rate, dt)
        last_contact = None if contact is None or contact.index < n_walls else contact.index - n_walls
        t5 = pc()
        # --- log
        f0, f1, f2 = force.tolist() if feedback == "force" else (0.0, 0.0, 0.0)
        s0, s1, s2 = u_safe.tolist()
        F[i] = (t, qv0, qv1, qv2, vv0, vv1, vv2, yaw, c0, c1, c2, yin, r0, r1, r2, s0, s1, s2,
                f0, f1, f2, wire)
        L_status.append(status)
        if contact is not None:
            I[i] = (1, contact.index, int(np.count_nonzero(visible)), getattr(op, "n_known", 0), nvib, ncmd)
            L_cpos[i] = contact.point
        else:
            I[i] = (0, -1, int(np.count_nonzero(visible)), getattr(op, "n_known", 0), nvib, ncmd)
        t6 = pc()
        L_stage[i] = (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4, t6 - t5)
        n = i + 1
        if stop_at_goal and (qv0, qv1, qv2)[axis] * sign > goal:
            break
    finish0 = time.perf_counter()
    loop = finish0 - wall0
    if feedback == "vibration":
        for changes, arr in ((lev_changes, L_lev), (felt_changes, L_felt)):
            for k, (i0, row) in enumerate(changes):
                i1 = changes[k + 1][0] if k + 1 < len(changes) else n
                arr[i0:i1] = row
    if vest is not None:
        vest.close()

    sl = slice(0, n)
    names = tuple(collider.names)
    st_index: dict[Any, int] = {}
    st_codes = np.array([st_index.setdefault(x, len(st_index)) for x in L_status], dtype=np.int64)
    st_seen = list(st_index)
    Fs, Is = F[sl], I[sl]
    obj = Is[:, 1]
    yaw_l = Fs[:, 7]
    cols: dict[str, Any] = {
        "frame": np.arange(n),
        "t": Fs[:, 0],
        "t_ns": np.round(Fs[:, 0] * 1e9).astype(np.int64),
        "qx": Fs[:, 1], "qy": Fs[:, 2], "qz": Fs[:, 3],
        "vx": Fs[:, 4], "vy": Fs[:, 5], "vz": Fs[:, 6],
        "yaw": yaw_l,
        "quat_w": np.cos(yaw_l / 2), "quat_x": np.zeros(n), "quat_y": np.zeros(n),
        "quat_z": np.sin(yaw_l / 2),
        "along": Fs[:, 1 + axis] * sign,
        "collided": Is[:, 0].astype(bool),
        "collision_object": obj,
        "collision_name": _categorical(obj + 1, ["", *names]),
        "collision_x": L_cpos[sl, 0], "collision_y": L_cpos[sl, 1], "collision_z": L_cpos[sl, 2],
        "vcmd_x": Fs[:, 8], "vcmd_y": Fs[:, 9], "vcmd_z": Fs[:, 10],
        "yaw_input": Fs[:, 11],
        "u_ref_x": Fs[:, 12], "u_ref_y": Fs[:, 13], "u_ref_z": Fs[:, 14],
        "u_safe_x": Fs[:, 15], "u_safe_y": Fs[:, 16], "u_safe_z": Fs[:, 17],
        "solver_status": _categorical(st_codes, [_status_code(x) for x in st_seen]),
    }
    du = Fs[:, 15:18] - Fs[:, 12:15]
    c_y, s_y = np.cos(yaw_l), np.sin(yaw_l)
    cols["input_diff_x"] = c_y * du[:, 0] + s_y * du[:, 1]
    cols["input_diff_y"] = -s_y * du[:, 0] + c_y * du[:, 1]
    cols["input_diff_z"] = du[:, 2]
    cols["input_disagreement"] = np.linalg.norm(du, axis=1)
    cols["visible_obstacles"] = Is[:, 2].astype(np.int16)
    cols["known_obstacles"] = Is[:, 3].astype(np.int16)
    cols["vibrating_obstacles"] = Is[:, 4].astype(np.int16)
    cols["force_x"] = Fs[:, 18]
    cols["force_y"] = Fs[:, 19]
    cols["force_z"] = Fs[:, 20]
    cols["vest_commands"] = Is[:, 5].astype(np.int16)
    cols["vest_wire_latency_s"] = Fs[:, 21]
    for s_i, s_name in enumerate(STAGES):
        cols[f"cost_{s_name}_ns"] = L_stage[sl, s_i]
    for k in range(n_act):
        cols[f"level_{k:02d}"] = L_lev[sl, k]
    for k in range(n_act):
        cols[f"felt_{k:02d}"] = L_felt[sl, k]
    if feedback == "vibration":
        for k, nm in enumerate(obstacles.names or [f"row_{j}" for j in range(m_obs)]):
            cols[f"obstacle_level_{nm}"] = L_olev[sl, k]
            cols[f"obstacle_actuator_{nm}"] = L_oact[sl, k]
    log = pd.DataFrame(cols, copy=False)
    metrics = metrics_from_arrays(Fs[:, 0], Fs[:, 1:4], cols["along"], Fs[:, 8:11], Fs[:, 11], cols["collided"],
                                  obj, Fs[:, 12:15], Fs[:, 15:18], goal=goal)
    stage_seconds = {s_name: float(L_stage[sl, s_i].sum()) * 1e-9 for s_i, s_name in enumerate(STAGES)}
    finish = time.perf_counter() - finish0
    stage_seconds["setup"] = setup
    stage_seconds["finish"] = finish
    return TrialResult(
        scene=scene,
        condition=condition,
        operator=getattr(op, "params", None) or OperatorParams(),
        log=log,
        metrics=metrics,
        stage_seconds=stage_seconds,
        wall_seconds=setup + loop + finish,
        frames=n,
        obstacle_names=tuple(o.name for o in scene.obstacles),
        actuator_ids=ids,
        actuator_directions=directions,
        collider_names=names,
        settings={"seed": seed, "preset": pre.name, "frame_rate": frame_rate, "substeps": substeps,
                  "max_time": max_time, "vehicle_radius": vp.radius, "vest_mode": vest_mode,
                  "camera_fov_deg": cp.fov_deg, "camera_range": cp.range, "occlusion": cp.occlusion},
    )
