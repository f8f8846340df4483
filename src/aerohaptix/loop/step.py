"""The one frame: state and command in; u_ref, the CBF, the vest or the force, the vehicle command and a log row out.

Every flight goes through :class:`FrameStep`: a simulated trial
(:func:`aerohaptix.sim.run_trial`), a live flight (:class:`aerohaptix.teleop.TeleopLoop`,
``aerohaptix teleop fly``), a study trial and the MAVLink bridge.  One frame, as the
authors' loop ran it:

1. **state**: the world's state ``(t, q, v, yaw)``; the camera says which obstacles
   are on screen (worlds with a camera);
2. **operator**: what the vest's wire has delivered by now is what the person
   feels; the operator moves the stick: body-frame ``v_cmd`` and the yaw stick;
3. **cbf**: ``u_ref = R(yaw) v_cmd - v``; the global CBF gives ``u_safe`` in every
   condition (it is the input disagreement), MultiCBF the actuator levels in the
   vibration conditions;
4. **feedback**: ``Vest.set(levels, freq=the preset's frequency)`` (only changes go on the wire; the transport's
   report says when each unit acts) or the force ``force_feedback(u_safe, u_ref)`` to
   the force device;
5. **world**: the vehicle is commanded with ``v + u_ref`` (no assistance) or
   ``v + u_safe`` (assistance), zero when the operator is idle;
6. **log**: one row of the flight log (:mod:`aerohaptix.loop.log`), then the
   observers (a live view, LSL outlets) get a :class:`FrameSnapshot`.

The frame's body is built once per flight as a closure over its objects, and the
state is checked once (stage 1) and handed to the CBF without a second check, so a
frame costs no more than the inline loop of the first simulator did
(benchmarks/bench_sim.py compares the two in one run).
"""

from __future__ import annotations

import heapq
import math
import struct
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from aerohaptix.loop.conditions import Condition, get_condition
from aerohaptix.loop.interfaces import LoopError, Observation
from aerohaptix.loop.log import STAGES as _STAGE_NAMES
from aerohaptix.loop.log import _LogBuffer

__all__ = ["IDLE_SPEED", "YAW_DEADBAND", "YAW_RATE", "FrameSnapshot", "FrameStep"]

YAW_RATE = math.radians(60.0)
"""Yaw rate per unit of yaw stick (rad/s): the authors' 60 deg/s."""
YAW_DEADBAND = 0.3
"""|yaw stick| up to this is no yaw (the authors' dead band)."""
IDLE_SPEED = 0.01
"""|v_cmd| below this (m/s), with the yaw stick in its dead band, is idle: the vehicle is told to stop."""


@dataclass(frozen=True, slots=True)
class FrameSnapshot:
    """One frame as observers see it (a live view, LSL outlets); built only when there are observers.

    ``levels``: per actuator (layout order) what was last sent to the vest;
    ``felt``: what has reached the skin by the wire timing (``None`` without a vest).
    ``collision_events``: contacts with a new object or after a 1 s gap so far.
    ``frame_seconds``: the wall time the frame's work took.
    """

    frame: int
    t: float
    q: np.ndarray
    v: np.ndarray
    yaw: float
    u_ref: np.ndarray
    u_safe: np.ndarray
    force: np.ndarray
    levels: np.ndarray | None
    felt: np.ndarray | None
    collided: bool
    collision_events: int
    along: float
    condition: str
    status: str
    frame_seconds: float


def _layout_of(layout: Any) -> Any:
    from aerohaptix.vest import Layout, builtin_layout, load_layout

    if isinstance(layout, Layout):
        return layout
    try:
        return builtin_layout(layout)
    except (KeyError, ValueError):
        return load_layout(layout)


class FrameStep:
    """The frame of every flight, for one world, operator and condition.

    ``renderer``: a :class:`~aerohaptix.cbf.MultiCBF` (vibration) or
    :class:`~aerohaptix.cbf.GlobalCBF`, or ``None`` to build the right one for the
    condition and ``preset`` (MultiCBF on the vest's layout).  ``vest``: an open or
    unopened :class:`~aerohaptix.vest.Vest` (vibration conditions).  ``force_device``:
    anything with ``set_force(f)`` (optional: a simulated operator reads the force
    from its observation).  ``yaw_free``: the yaw stick turns the vehicle (the
    authors locked the heading in the forward and right tunnels).  ``capacity``:
    frames to preallocate (the log grows beyond it).  ``wall_clock``: log each
    frame's wall-clock time (``wall_ns``, for synchronising with other recordings;
    0 when off, so a simulated flight's log is the same on every run).  ``observers``: callables
    given a :class:`FrameSnapshot` after every frame; each must return at once.

    Call the step as ``step(i, t)`` for frame ``i`` at time ``t`` (s); it returns
    the operator's command.  ``step.log_frame()`` assembles the log.
    """

    def __init__(
        self,
        world: Any,
        operator: Any,
        condition: str | Condition = "VSC",
        *,
        preset: str = "paper",
        layout: Any = "aerohaptix-32",
        vest: Any = None,
        force_device: Any = None,
        renderer: Any = None,
        frame_rate: float = 50.0,
        yaw_free: bool = True,
        yaw_rate: float = YAW_RATE,
        yaw_deadband: float = YAW_DEADBAND,
        idle_speed: float = IDLE_SPEED,
        capacity: int = 3000,
        wall_clock: bool = True,
        observers: Sequence[Callable[[FrameSnapshot], Any]] | Iterable[Callable[[FrameSnapshot], Any]] = (),
    ) -> None:
        from aerohaptix.cbf import GlobalCBF, MultiCBF, get_preset

        cond = get_condition(condition)
        try:
            fr = float(frame_rate)
        except (TypeError, ValueError):
            fr = math.nan
        if not (math.isfinite(fr) and fr > 0):
            raise LoopError("frame_rate", frame_rate, "expected a positive number of frames per second")
        for name in ("state", "command"):
            if not callable(getattr(world, name, None)):
                raise LoopError("world", type(world).__name__, f"expected a World with {name}()")
        if not callable(getattr(operator, "act", None)):
            raise LoopError("operator", type(operator).__name__, "expected an Operator with act(observation)")
        self.condition = cond
        self.preset = get_preset(preset)
        self.world = world
        self.operator = operator
        self.frame_rate = fr
        self.dt = 1.0 / fr
        self.yaw_free = bool(yaw_free)
        self.yaw_rate = float(yaw_rate)
        self.yaw_deadband = float(yaw_deadband)
        self.idle_speed = float(idle_speed)
        self.wall_clock = bool(wall_clock)
        vib = cond.feedback == "vibration"
        if vib and vest is None:
            raise LoopError("vest", None, f"{cond.name} needs a Vest (aerohaptix.vest.Vest)")
        if force_device is not None and not callable(getattr(force_device, "set_force", None)):
            raise LoopError("force_device", type(force_device).__name__, "expected an object with set_force()")
        if vest is not None:
            self.layout = vest.layout
        elif isinstance(renderer, MultiCBF):
            self.layout = None
        else:
            self.layout = _layout_of(layout) if layout is not None else None
        if renderer is None:
            renderer = MultiCBF(self.layout, self.preset.name) if vib else GlobalCBF(self.preset.name)
        if vib and not callable(getattr(renderer, "render", None)):
            raise LoopError("renderer", type(renderer).__name__, f"{cond.name} needs a MultiCBF (with render())")
        self.renderer = renderer
        self.vest = vest if vib else None
        self.force_device = force_device  # zeroed on every way out, whatever the condition

        self.observers = tuple(observers)
        n_act = len(self.layout) if self.layout is not None else 0
        self.n_act = n_act
        obstacles = getattr(world, "obstacles", None)
        m_obs = len(obstacles) if obstacles is not None and vib else 0
        self.buf = _LogBuffer(capacity, n_act, m_obs, per_obstacle=vib and m_obs > 0)
        self.obstacle_names = list(obstacles.names) if (vib and obstacles is not None and obstacles.names) else None
        scene = getattr(world, "scene", None)
        self.scene = scene
        self.collision_events = 0
        self.felt_timing = "none"
        self._frame = self._build()

    def __call__(self, i: int, t: float) -> Any:
        """Run frame ``i`` at time ``t`` (s); returns the operator's command."""
        return self._frame(i, t)

    @property
    def frames(self) -> int:
        """Frames logged so far."""
        return self.buf.n

    def log_frame(self, columns: tuple[np.ndarray, np.ndarray] | None = None) -> Any:
        """The flight log so far as a pandas DataFrame (columns: docs/loop.md).

        ``columns``: ``self.buf.columns()`` if the caller made them already (for the metrics too).
        """
        return self.buf.to_frame(
            collider_names=getattr(self.world, "names", None),
            obstacle_names=self.obstacle_names,
            scene=self.scene,
            columns=columns,
        )

    def mark_overrun(self, i: int) -> None:
        """Flag frame ``i`` as late (the live driver's pacing)."""
        self.buf.I[i, 6] = 1

    # ------------------------------------------------------------------ the frame

    def _build(self) -> Callable[[int, float], Any]:
        from aerohaptix.cbf import Obstacles as obstacles_cls
        from aerohaptix.cbf import force_feedback
        from aerohaptix.cbf.barriers import MAX_MAGNITUDE
        from aerohaptix.cbf.dynamics import _trusted_state as trusted_state

        world, op, buf = self.world, self.operator, self.buf
        cond = self.condition
        vib = cond.feedback == "vibration"
        force_fb = cond.feedback == "force"
        assist = cond.assist
        renderer = self.renderer
        render = renderer.render if callable(getattr(renderer, "render", None)) and vib else None
        solve = None if render is not None else renderer.solve
        # the built-in renderers' entries after their checks: this frame checks the state, u_ref
        # and the obstacles itself (the public render/solve stay for any other renderer)
        render_checked = getattr(renderer, "_render_checked", None) if render is not None else None
        solve_checked = getattr(renderer, "_solve_checked", None) if solve is not None else None
        pre_r = getattr(renderer, "preset", None)
        # the renderer's frequency (and waveform: index = freq << 1 | wave) reaches every start on the wire
        vest_freq = getattr(pre_r, "frequency", None)
        vest_freq = int(vest_freq) if vest_freq is not None else None
        r_decimals = getattr(renderer, "decimals", getattr(pre_r, "decimals", None))  # rounds u_ref in place
        pre = self.preset
        force_gain, force_limit = pre.force_gain, pre.force_limit
        decimals = pre.decimals  # the paper preset rounds u_safe and u_ref before the force
        rnd = np.round
        force_device = self.force_device if force_fb else None
        vest = self.vest
        dt = self.dt
        yaw_free, yaw_k, yaw_db, idle_speed = self.yaw_free, self.yaw_rate, self.yaw_deadband, self.idle_speed
        visible_of = getattr(world, "visible", None)
        get_state, command = world.state, world.command
        # a world may hand the step its state as plain lists (the simulator: no arrays to unpack)
        reader = getattr(world, "_state_reader", None)
        state_lists = reader() if callable(reader) else None
        max_mag = MAX_MAGNITUDE
        observers = self.observers
        cond_name = cond.name
        scene = self.scene
        axis, sign = (scene.tunnel.axis, scene.tunnel.sign) if scene is not None else (0, 1)
        n_act = self.n_act
        status_l, buttons_l = buf.status, buf.buttons
        lev_changes, felt_changes = buf.lev_changes, buf.felt_changes
        pc = time.perf_counter_ns
        wall = time.time_ns if self.wall_clock else None
        count_nonzero = np.count_nonzero
        arr = np.array
        frombuf, pack3 = np.frombuffer, struct.Struct("=3d").pack
        cos, sin, sqrt = math.cos, math.sin, math.sqrt

        # what has reached the skin: unit events from the transport's report, in its clock
        transport = getattr(vest, "transport", None)
        timed = transport is not None and hasattr(transport, "last_report") and callable(getattr(transport, "clock", None))
        tclock = transport.clock if timed else None
        # a real transport that reports what the control unit acknowledged (Bluetooth LE)
        take_delivered = None if timed else getattr(transport, "take_delivered", None)
        if not callable(take_delivered):
            take_delivered = None
        index_of: dict[tuple[int, int], int] = {}
        if vest is not None:
            self.felt_timing = "wire" if timed else ("acknowledged" if take_delivered is not None else "sent")
            for k, a in enumerate(vest.layout.actuators):
                index_of[(a.chain, a.address)] = k
        felt = np.zeros(n_act, dtype=np.int64)
        pending: list[tuple[float, int, int, int]] = []  # (time, seq, actuator, duty)
        heappush, heappop = heapq.heappush, heapq.heappop
        zeros3 = (0.0, 0.0, 0.0)
        # state carried from frame to frame
        carry = {"seq": 0, "last_key": None, "force": np.zeros(3), "contact": None, "levels": None,
                 "prev_obj": -2, "prev_hit_t": -math.inf}

        def frame(i: int, t: float) -> Any:
            stage = 0
            t0 = pc()
            w_ns = wall() if wall is not None else 0
            try:
                if state_lists is not None:
                    ql, vl, yaw = state_lists()
                    qv0, qv1, qv2 = ql
                    vv0, vv1, vv2 = vl
                else:
                    ws = get_state()
                    try:
                        yaw = float(ws.yaw)
                        qv0, qv1, qv2 = map(float, ws.q)  # an array, a list or a tuple of 3
                        vv0, vv1, vv2 = map(float, ws.v)
                    except (AttributeError, TypeError, ValueError):
                        raise LoopError("world", ws, f"state() must give t, q (3 numbers), v (3 numbers) "
                                                     f"and yaw (frame {i})") from None
                # the state is checked here once, as State() would (finite, within MAX_MAGNITUDE;
                # abs(nan) <= M is False), then handed to the CBF without a second check
                if not (abs(qv0) <= max_mag and abs(qv1) <= max_mag and abs(qv2) <= max_mag
                        and abs(vv0) <= max_mag and abs(vv1) <= max_mag and abs(vv2) <= max_mag
                        and yaw - yaw == 0.0):
                    raise LoopError("world", ((qv0, qv1, qv2), (vv0, vv1, vv2), yaw),
                                    f"state() gave a bad state at frame {i} (expected finite values, "
                                    f"positions and velocities within +-{max_mag:g})")
                yaw = float(yaw)
                # one read-only copy shared by the operator, the CBF and the observers (arrays over
                # immutable bytes: half the cost of np.array plus setflags)
                q = frombuf(pack3(qv0, qv1, qv2))
                v = frombuf(pack3(vv0, vv1, vv2))
                visible = visible_of(q, yaw) if visible_of is not None else None
                t1 = pc()
                stage = 1
                if vib:
                    if timed:
                        now = tclock() + 1e-12
                        if pending and pending[0][0] <= now:
                            while pending and pending[0][0] <= now:
                                _, _, k, duty = heappop(pending)
                                felt[k] = duty
                            felt_changes.append((i, felt.copy()))
                    elif take_delivered is not None:
                        got = take_delivered()
                        if got:
                            for _, c in got:
                                k = index_of.get((c.chain, c.address))
                                if k is not None:
                                    felt[k] = c.duty if c.start else 0
                            felt_changes.append((i, felt.copy()))
                    obs = Observation(t, q, v, yaw, visible, felt, None, carry["contact"])
                elif force_fb:
                    obs = Observation(t, q, v, yaw, visible, None, carry["force"], carry["contact"])
                else:
                    obs = Observation(t, q, v, yaw, visible, None, None, carry["contact"])
                cmd = op.act(obs)
                t2 = pc()
                stage = 2
                try:
                    c0, c1, c2 = cmd.v_cmd.tolist()
                    yin = float(cmd.yaw_input)
                except (AttributeError, TypeError, ValueError):
                    raise LoopError("operator", cmd, f"act() must give v_cmd (3 numbers) and yaw_input (frame {i})") from None
                if not (c0 - c0 == 0.0 and c1 - c1 == 0.0 and c2 - c2 == 0.0 and yin - yin == 0.0):
                    raise LoopError("operator", (c0, c1, c2, yin), f"v_cmd and yaw_input must be finite (frame {i})")
                c_y, s_y = cos(yaw), sin(yaw)
                r0, r1, r2 = c_y * c0 - s_y * c1 - vv0, s_y * c0 + c_y * c1 - vv1, c2 - vv2
                u_ref = arr((r0, r1, r2))
                state = trusted_state(q, v, yaw)
                obstacles = world.obstacles
                nvib = 0
                checked = (abs(r0) <= max_mag and abs(r1) <= max_mag and abs(r2) <= max_mag
                           and isinstance(obstacles, obstacles_cls))
                if checked:
                    owned = u_ref if r_decimals is None else u_ref.copy()
                if render is not None:
                    fb = render_checked(state, owned, obstacles) if checked and render_checked else render(
                        state, u_ref, obstacles)
                    u_safe = fb.u_safe
                    status = fb.status
                    levels = fb.levels
                    nvib = int(count_nonzero(fb.level))
                    if nvib and buf.per_obstacle:
                        buf.olev[i] = fb.level
                        buf.oact[i] = fb.actuator
                else:
                    res = solve_checked(state, owned, obstacles) if checked and solve_checked else solve(
                        state, u_ref, obstacles)
                    u_safe = res.u_safe
                    status = res.status
                    levels = None
                t3 = pc()
                stage = 3
                idle = sqrt(c0 * c0 + c1 * c1 + c2 * c2) < idle_speed and abs(yin) <= yaw_db
                if idle:
                    v_c = zeros3  # idle, as in the authors' loop: the test is on the operator's command
                else:
                    u0, u1, u2 = (u_safe if assist else u_ref).tolist()
                    v_c = (vv0 + u0, vv1 + u1, vv2 + u2)
                yaw_rate = (yin * yaw_k if abs(yin) > yaw_db else 0.0) if yaw_free else 0.0
                hits = command(v_c, yaw_rate, dt)
                stage = 4
                hit = hits[0] if hits else None
                carry["contact"] = None if hit is None else hit.obstacle
                t4 = pc()
                ncmd = 0
                wire = math.nan
                if vest is not None:
                    # Vest.set sends only changes: skipping an unchanged frame sends exactly the same
                    lkey = levels.tobytes()
                    if lkey != carry["last_key"]:
                        carry["last_key"] = lkey
                        lev_changes.append((i, levels.copy()))
                        carry["levels"] = levels
                        ncmd = len(vest.set(levels, freq=vest_freq))
                        if not timed and take_delivered is None:  # no timing at all: what was sent is felt
                            felt[:] = levels
                            felt_changes.append((i, felt.copy()))
                    if ncmd and timed:
                        rep = transport.last_report
                        fin = rep.finished_at
                        if fin is not None:
                            wire = fin - rep.t
                        seq = carry["seq"]
                        for c in rep.commands:
                            for e in c.events:
                                if e.kind in ("run", "stop"):
                                    k = index_of.get((e.chain, e.address))
                                    if k is not None:
                                        seq += 1
                                        heappush(pending, (e.time, seq, k, e.state.duty if e.state.running else 0))
                        carry["seq"] = seq
                if force_fb:
                    if decimals is None:
                        force = force_feedback(u_safe, u_ref, yaw, gain=force_gain, axes="paper", limit=force_limit)
                    else:  # the authors computed the Falcon force from the rounded u_safe and u_ref
                        force = force_feedback(rnd(u_safe, decimals), rnd(u_ref, decimals), yaw, gain=force_gain,
                                               axes="paper", limit=force_limit)
                    carry["force"] = force
                    if force_device is not None:
                        force_device.set_force(force)
                t5 = pc()
                stage = 5
                # --- log
                if i >= buf.cap:
                    buf.grow()
                f0, f1, f2 = carry["force"].tolist() if force_fb else zeros3
                s0, s1, s2 = u_safe.tolist()
                buf.F[i] = (t, qv0, qv1, qv2, vv0, vv1, vv2, yaw, c0, c1, c2, yin, r0, r1, r2, s0, s1, s2,
                            f0, f1, f2, wire, v_c[0], v_c[1], v_c[2], yaw_rate)
                status_l.append(status)
                buttons_l.append(cmd.buttons)
                nvis = int(count_nonzero(visible)) if visible is not None else 0
                known = getattr(op, "n_known", 0)
                if hit is not None:
                    collided, h_index = 1, hit.index
                    buf.cpos[i] = hit.point
                    if h_index != carry["prev_obj"] or t - carry["prev_hit_t"] > 1.0:
                        self.collision_events += 1
                    carry["prev_obj"], carry["prev_hit_t"] = h_index, t
                else:
                    collided, h_index = 0, -1
                t6 = pc()
                buf.I[i] = (collided, h_index, nvis, known, nvib, ncmd, 0, 0, idle, w_ns,
                            t1 - t0, t2 - t1, t3 - t2, t4 - t3, t5 - t4, t6 - t5)
                buf.n = i + 1
            except BaseException as err:
                if stage >= 4:  # the command went out: the vehicle moved on this frame, keep it
                    self._keep_partial(i, t, err, stage, locals())
                raise
            if observers:
                snap = FrameSnapshot(
                    i, t, q, v, yaw, u_ref, u_safe, carry["force"] if force_fb else np.zeros(3),
                    carry["levels"] if vest is not None else None, felt.copy() if vest is not None else None,
                    hit is not None, self.collision_events,
                    (q[axis] * sign) if scene is not None else math.nan, cond_name,
                    str(getattr(status, "value", status)), (pc() - t0) * 1e-9,
                )
                for ob in observers:
                    ob(snap)
            return cmd

        return frame

    def _keep_partial(self, i: int, t: float, err: BaseException, stage: int, scope: dict[str, Any]) -> None:
        """Log frame ``i`` that ``err`` cut short after its vehicle command went out (``incomplete``)."""
        buf = self.buf
        if i >= buf.cap:
            buf.grow()
        if buf.n > i:  # the row is already complete
            return
        g = scope.get
        q, v = g("q"), g("v")
        u_ref = g("u_ref")
        u_safe = g("u_safe", u_ref)
        v_c = g("v_c", (math.nan,) * 3)
        row = [math.nan] * buf.F.shape[1]
        row[0] = t
        if q is not None:
            row[1:4] = list(q)
            row[4:7] = list(v)
            row[7] = g("yaw", math.nan)
        for j, name in ((8, "c0"), (9, "c1"), (10, "c2"), (11, "yin")):
            row[j] = g(name, math.nan)
        if u_ref is not None:
            row[12:15] = list(u_ref)
            row[15:18] = list(u_safe)
        row[18:21] = [0.0, 0.0, 0.0]
        row[22:25] = list(v_c)
        row[25] = g("yaw_rate", math.nan)
        buf.F[i] = row
        hits = g("hits") or ()
        hit = hits[0] if hits else None
        buf.I[i] = 0
        buf.I[i, :9] = (1 if hit else 0, hit.index if hit else -1, 0, 0, 0, 0, 0, 1, bool(g("idle", False)))
        buf.wall_ns[i] = g("w_ns", 0)
        if hit is not None:
            buf.cpos[i] = hit.point
        del buf.status[i:], buf.buttons[i:]  # a log stage cut short may have appended these
        status = g("status", "incomplete")
        buf.status.append(status)
        cmd = g("cmd")
        buf.buttons.append(getattr(cmd, "buttons", frozenset()))
        buf.errors[i] = (_STAGE_NAMES[min(stage, len(_STAGE_NAMES) - 1)], f"{type(err).__name__}: {err}")
        buf.n = i + 1
