"""A real vehicle over MAVLink as the loop's world: state and obstacle sensing in, feedback only.

:class:`MavlinkWorld` reads, through pymavlink, what PX4 or ArduPilot (or any
MAVLink 2 system) publishes: ``HEARTBEAT``, ``LOCAL_POSITION_NED`` and
``ATTITUDE`` (or ``ODOMETRY``), ``OBSTACLE_DISTANCE`` and ``DISTANCE_SENSOR``, and
the vehicle's own velocity setpoint ``POSITION_TARGET_LOCAL_NED``.  NED/FRD are
converted in :mod:`aerohaptix.bridge.frames`, sensing becomes world-frame points
in :mod:`aerohaptix.bridge.sensing`; :attr:`MavlinkWorld.obstacles` is a
:class:`~aerohaptix.cbf.PointCloud` of every point not yet expired.

Feedback only.  The operator flies with their own transmitter; the world never
sends anything to the vehicle unless asked: ``command_vehicle=True`` sends the
loop's velocity as ``SET_POSITION_TARGET_LOCAL_NED`` (the vehicle must be in
OFFBOARD / GUIDED, which the bridge never switches to), ``send_heartbeat=True``
announces a ground station, ``request_rates`` asks for message rates
(``MAV_CMD_SET_MESSAGE_INTERVAL``).  ``hold()`` does nothing unless
``command_vehicle``.

u_ref (:class:`SetpointOperator`).  The loop computes ``u_ref = R(yaw) v_cmd - v``;
with a person on a transmitter there is no stick in our hands, so the operator's
intent is read from the vehicle: when it publishes a fresh velocity setpoint
(``POSITION_TARGET_LOCAL_NED`` with its velocity fields in use, as PX4 does in
position mode), ``v_cmd`` is that setpoint, so ``u_ref = v_sp - v`` exactly as if
the stick had asked for it; otherwise ``v_cmd`` is the vehicle's own velocity, so
``u_ref = 0``: the operator is taken to want to keep going as they are, and the vest
says whether the current motion is safe (docs/real-drone.md).

Health.  No heartbeat from the vehicle for ``heartbeat_timeout`` (3 s), or no
position/attitude for ``state_timeout`` (0.5 s), pauses the feedback: the obstacles
become empty, so the loop's next frame sends every actuator a stop, and an event
says so (``on_event``); feedback resumes when both are back.  A link that fails
(a serial port unplugged, a TCP peer gone) raises :class:`MavlinkLinkError` from
:meth:`state`, which ends the flight through the loop's safe stop (vest stopped,
log written).
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Mapping
from typing import Any

import numpy as np

from aerohaptix._optional import require
from aerohaptix.bridge.frames import D, body_to_world_matrix, euler_ned_frd, quaternion_matrix
from aerohaptix.bridge.sensing import (
    ObstacleMemory,
    Pose,
    SensingError,
    distance_sensor_points,
    obstacle_distance_points,
)
from aerohaptix.loop.interfaces import OperatorCommand, WorldState

__all__ = [
    "DEFAULT_RATES",
    "MavlinkError",
    "MavlinkLinkError",
    "MavlinkWorld",
    "SetpointOperator",
    "check_connection",
]

MAV_TYPE_GCS = 6
MAV_AUTOPILOT_INVALID = 8
MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_LOCAL_OFFSET_NED = 7
MAV_FRAME_BODY_NED = 8
MAV_FRAME_BODY_OFFSET_NED = 9
MAV_FRAME_BODY_FRD = 12
MAV_FRAME_LOCAL_FRD = 20
MAV_CMD_SET_MESSAGE_INTERVAL = 511
_VEL_IGNORE = 8 | 16 | 32
_PUMP_BUDGET_S = 0.02  # wall time one frame spends reading messages, at most (plus one batch)

DEFAULT_RATES: dict[str, float] = {
    "LOCAL_POSITION_NED": 50.0,
    "ATTITUDE": 50.0,
    "OBSTACLE_DISTANCE": 20.0,
    "DISTANCE_SENSOR": 20.0,
    "POSITION_TARGET_LOCAL_NED": 50.0,
}
"""Rates (Hz) asked for with ``request_rates=True``."""

_MSG_IDS = {
    "LOCAL_POSITION_NED": 32,
    "ATTITUDE": 30,
    "ODOMETRY": 331,
    "OBSTACLE_DISTANCE": 330,
    "DISTANCE_SENSOR": 132,
    "POSITION_TARGET_LOCAL_NED": 85,
}

_PREFIXES = ("udpin:", "udpout:", "udp:", "tcp:", "tcpin:", "udpbcast:")


class MavlinkError(ValueError):
    """A bad bridge setting (connection string, timeout, ...); names the ``field`` and ``value``."""

    def __init__(self, field: str, value: Any, reason: str) -> None:
        super().__init__(f"{field}: {reason} (got {value!r})")
        self.field = field
        self.value = value


class MavlinkLinkError(RuntimeError):
    """The link to the vehicle failed or never came up; the flight ends with the vest stopped."""


def check_connection(connect: str) -> str:
    """``connect`` if it is a pymavlink connection string we accept, else :class:`MavlinkError`.

    ``udpin:HOST:PORT`` (listen), ``udpout:HOST:PORT``, ``tcp:HOST:PORT``,
    ``tcpin:HOST:PORT`` or a serial device (``/dev/ttyACM0``, ``COM3``; with ``baud``).
    """
    c = str(connect).strip()
    for p in _PREFIXES:
        if c.startswith(p):
            rest = c[len(p):]
            host, _, port = rest.rpartition(":")
            if not host or not port.isdigit() or not 0 < int(port) < 65536:
                raise MavlinkError("connect", connect, f"expected {p}HOST:PORT with a port in 1..65535")
            return c
    if c.startswith("/") or c.upper().startswith("COM"):
        return c
    raise MavlinkError("connect", connect, "expected udpin:HOST:PORT, udpout:, tcp:, tcpin: or a serial device path")


def _mavutil() -> Any:
    os.environ.setdefault("MAVLINK20", "1")  # MAVLink 2: OBSTACLE_DISTANCE and ODOMETRY have ids > 255
    return require("pymavlink.mavutil", extra="mavlink", purpose="the MAVLink bridge")


def _positive(field: str, value: float) -> float:
    v = float(value)
    if not (math.isfinite(v) and v > 0):
        raise MavlinkError(field, value, "expected a finite number > 0")
    return v


class MavlinkWorld:
    """A MAVLink vehicle as a :class:`aerohaptix.loop.World` (see the module docstring).

    ``connect``: pymavlink connection string (:func:`check_connection`); ``baud`` for
    serial.  ``system_id``: the vehicle's system id (default: the first system whose
    HEARTBEAT is not a ground station's).  ``d_min`` / ``margin``: clearance kept from
    every sensed point (m).  ``expiry``: how long a reading lives (s).  ``sigma_k``:
    DISTANCE_SENSOR points move this many standard deviations closer.
    ``connect_timeout``: :meth:`reset` waits this long for the vehicle.  ``clock``:
    monotonic seconds.  ``on_event``: called with one line for every health change
    and refused message kind (default: nothing; the CLI prints them).
    """

    scene = None

    def __init__(
        self,
        connect: str,
        *,
        baud: int = 57600,
        system_id: int | None = None,
        d_min: float = 0.5,
        margin: float = 0.0,
        expiry: float = 0.5,
        heartbeat_timeout: float = 3.0,
        state_timeout: float = 0.5,
        setpoint_timeout: float = 0.5,
        connect_timeout: float = 10.0,
        sigma_k: float = 2.0,
        command_vehicle: bool = False,
        send_heartbeat: bool = False,
        request_rates: bool | Mapping[str, float] = False,
        source_system: int = 255,
        source_component: int = 190,
        clock: Callable[[], float] = time.monotonic,
        on_event: Callable[[str], Any] | None = None,
    ) -> None:
        from aerohaptix.cbf import Obstacles

        self.connect = check_connection(connect)
        self.d_min = _positive("d_min", d_min)
        if not (math.isfinite(float(margin)) and float(margin) >= 0):
            raise MavlinkError("margin", margin, "expected a finite number >= 0")
        self.margin = float(margin)
        self.heartbeat_timeout = _positive("heartbeat_timeout", heartbeat_timeout)
        self.state_timeout = _positive("state_timeout", state_timeout)
        self.setpoint_timeout = _positive("setpoint_timeout", setpoint_timeout)
        self.connect_timeout = _positive("connect_timeout", connect_timeout)
        self.sigma_k = float(sigma_k)
        self.memory = ObstacleMemory(_positive("expiry", expiry))
        self.system_id = system_id
        self.command_vehicle = bool(command_vehicle)
        self.send_heartbeat = bool(send_heartbeat)
        if request_rates is True:
            self.request_rates: dict[str, float] = dict(DEFAULT_RATES)
        elif request_rates:
            unknown = set(request_rates) - set(_MSG_IDS)
            if unknown:
                raise MavlinkError("request_rates", sorted(unknown), f"known messages: {sorted(_MSG_IDS)}")
            self.request_rates = {k: _positive(f"request_rates.{k}", v) for k, v in request_rates.items()}
        else:
            self.request_rates = {}
        self._clock = clock
        self._on_event = on_event
        self._Obstacles = Obstacles
        self._empty = Obstacles()
        self.obstacles = self._empty
        self.events: list[tuple[float, str]] = []
        self.counts: dict[str, int] = {}
        self.refused: dict[str, int] = {}
        self._mavutil = _mavutil()
        try:
            self._conn = self._mavutil.mavlink_connection(
                self.connect, baud=int(baud), source_system=int(source_system),
                source_component=int(source_component), dialect="common", autoreconnect=False,
            )
        except (OSError, ValueError) as err:
            raise MavlinkLinkError(f"cannot open {self.connect}: {err}") from err
        if hasattr(self._conn, "handle_eof"):  # TCP: pymavlink only prints when the peer goes away
            def _gone() -> None:
                raise EOFError("the peer closed the connection")

            self._conn.handle_eof = _gone
            self._conn.handle_disconnect = _gone
        self._t0 = clock()
        self._q = np.zeros(3)
        self._v = np.zeros(3)
        self._r = np.eye(3)
        self._yaw = 0.0
        self._t_pos = -math.inf
        self._t_att = -math.inf
        self._t_hb = -math.inf
        self._t_sent_hb = -math.inf
        self._setpoint: np.ndarray | None = None
        self._t_sp = -math.inf
        self._health = "no heartbeat from the vehicle yet"
        self._health_kind = "waiting"
        self._built_version = -1
        self._requested = False
        self._closed = False

    # ------------------------------------------------------------------ World

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None) -> Any:
        """Wait (``connect_timeout``) for the vehicle's heartbeat and state; options ``{"wait": False}`` skips it."""
        wait = True if options is None else bool(options.get("wait", True))
        deadline = self._clock() + self.connect_timeout
        while wait:
            self._pump()
            if self._healthy(self._clock()):
                break
            if self._clock() > deadline:
                raise MavlinkLinkError(
                    f"no vehicle on {self.connect} within {self.connect_timeout:g} s: {self._health} "
                    f"(heard: {self._heard()}); see docs/real-drone.md for the messages the autopilot must send"
                )
            time.sleep(0.01)
        return self.state()

    def state(self) -> Any:
        """Read every pending message; the vehicle now (world frame).  Also updates :attr:`obstacles`."""
        self._pump()
        now = self._clock()
        if self._healthy(now):
            self.memory.expire(now)
            if self.memory.version != self._built_version:
                self._built_version = self.memory.version
                pts = self.memory.points()
                if len(pts):
                    from aerohaptix.cbf import PointCloud

                    self.obstacles = self._Obstacles(clouds=PointCloud(pts, self.d_min, margin=self.margin))
                else:
                    self.obstacles = self._empty
        else:
            self.obstacles = self._empty  # no feedback from old data: the vest stops
            self._built_version = -1
        return WorldState(now - self._t0, self._q.copy(), self._v.copy(), self._yaw)

    def command(self, v_world: Any, yaw_rate: float, dt: float) -> list[Any]:
        """Feedback only: nothing is sent unless ``command_vehicle``; no contacts are known."""
        if self.command_vehicle and self._health_kind == "ok":
            self._send_velocity(np.asarray(v_world, dtype=float), float(yaw_rate))
        return []

    @property
    def terminated(self) -> bool:
        """A real flight has no goal: it ends with the operator (Ctrl-C, a time limit) or the link."""
        return False

    def hold(self) -> None:
        """Nothing to do unless ``command_vehicle`` (then: zero velocity)."""
        if self.command_vehicle and not self._closed and self._health_kind == "ok":
            self._send_velocity(np.zeros(3), 0.0)

    def close(self) -> None:
        """Close the connection."""
        if not self._closed:
            self._closed = True
            try:
                self._conn.close()
            except OSError:
                pass

    # ------------------------------------------------------------------ what the bridge knows

    @property
    def health(self) -> str:
        """``"ok"``, or why the feedback is paused (``"no heartbeat ..."``, ``"stale state ..."``)."""
        return self._health

    def velocity_setpoint(self) -> np.ndarray | None:
        """The vehicle's own velocity setpoint (world frame, m/s) if fresh, else None."""
        if self._setpoint is not None and self._clock() - self._t_sp <= self.setpoint_timeout:
            return self._setpoint
        return None

    def _event(self, text: str) -> None:
        self.events.append((self._clock() - self._t0, text))
        if self._on_event is not None:
            self._on_event(text)

    def _heard(self) -> str:
        return ", ".join(f"{k} x{n}" for k, n in sorted(self.counts.items())) or "nothing"

    def _healthy(self, now: float) -> bool:
        if now - self._t_hb > self.heartbeat_timeout:
            kind = "waiting" if self._t_hb == -math.inf else "no heartbeat"
            text = ("no heartbeat from the vehicle yet" if kind == "waiting"
                    else f"heartbeat lost ({now - self._t_hb:.1f} s without one)")
        elif now - self._t_pos > self.state_timeout or now - self._t_att > self.state_timeout:
            kind = "stale"
            missing = [n for n, t in (("position", self._t_pos), ("attitude", self._t_att)) if now - t > self.state_timeout]
            text = f"stale state (no {' or '.join(missing)} for {self.state_timeout:g} s)"
        else:
            kind, text = "ok", "ok"
        self._health = text
        if kind != self._health_kind:
            self._health_kind = kind
            if kind == "ok":
                self._event("feedback on: heartbeat and state are fresh")
            elif kind != "waiting":
                self._event(f"vest stopped: {text}")
        return kind == "ok"

    # ------------------------------------------------------------------ messages

    def _pump(self) -> None:
        if self._closed:
            raise MavlinkLinkError(f"the link {self.connect} is closed")
        conn = self._conn
        start = time.perf_counter()
        try:
            for n in range(100_000):  # bounded: a flood cannot hold the frame forever
                if n % 32 == 31 and time.perf_counter() - start > _PUMP_BUDGET_S:
                    break  # the rest waits for the next frame: the health check below runs every frame
                seen = conn.mav.total_bytes_received
                msg = conn.recv_match(blocking=False)
                if msg is None:
                    if conn.mav.total_bytes_received == seen:
                        break  # nothing more to read now (a stream link returns part of a message per call)
                    continue
                self._handle(msg)
            now = self._clock()
            if self.send_heartbeat and now - self._t_sent_hb >= 1.0:
                self._t_sent_hb = now
                conn.mav.heartbeat_send(MAV_TYPE_GCS, MAV_AUTOPILOT_INVALID, 0, 0, 0)
        except (OSError, EOFError) as err:  # pyserial's SerialException is an OSError too
            raise MavlinkLinkError(f"the link {self.connect} failed: {err}") from err

    def _handle(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            return
        src = msg.get_srcSystem()
        if kind == "HEARTBEAT":
            if msg.type == MAV_TYPE_GCS or msg.autopilot == MAV_AUTOPILOT_INVALID:
                return  # a ground station or a component that is not the autopilot
            if self.system_id is None:
                self.system_id = src
                self._event(f"vehicle: system {src} (autopilot {msg.autopilot}, type {msg.type})")
            if src == self.system_id:
                self._t_hb = self._clock()
                self._count(kind)
                if self.request_rates and not self._requested:
                    self._request_rates()
            return
        if src != self.system_id:
            return
        handler = _HANDLERS.get(kind)
        if handler is None:
            return
        self._count(kind)
        try:
            handler(self, msg)
        except (SensingError, ValueError) as err:
            n = self.refused.get(kind, 0)
            self.refused[kind] = n + 1
            if n == 0:
                self._event(f"refused {kind}: {err}")

    def _count(self, kind: str) -> None:
        self.counts[kind] = self.counts.get(kind, 0) + 1

    def _pose(self) -> Pose | None:
        now = self._clock()
        if now - self._t_pos > self.state_timeout or now - self._t_att > self.state_timeout:
            return None  # sensing cannot be placed in the world without a fresh pose
        return Pose(self._q.copy(), self._r, self._yaw)

    def _on_local_position(self, m: Any) -> None:
        vals = (m.x, m.y, m.z, m.vx, m.vy, m.vz)
        if not all(math.isfinite(x) for x in vals):
            raise ValueError("LOCAL_POSITION_NED: position or velocity not finite")
        self._q = D @ np.array(vals[:3], dtype=float) + 0.0
        self._v = D @ np.array(vals[3:], dtype=float) + 0.0
        self._t_pos = self._clock()

    def _on_attitude(self, m: Any) -> None:
        vals = (m.roll, m.pitch, m.yaw)
        if not all(math.isfinite(x) for x in vals):
            raise ValueError("ATTITUDE: roll, pitch or yaw not finite")
        self._set_attitude(euler_ned_frd(*vals))

    def _set_attitude(self, r_ned_frd: np.ndarray) -> None:
        self._r = body_to_world_matrix(r_ned_frd)
        self._yaw = math.atan2(self._r[1, 0], self._r[0, 0])  # heading of the body x axis about +z
        self._t_att = self._clock()

    def _on_odometry(self, m: Any) -> None:
        if getattr(m, "quality", 0) == -1:
            raise ValueError("ODOMETRY: quality -1 (odometry has failed)")
        if m.frame_id not in (MAV_FRAME_LOCAL_NED, MAV_FRAME_LOCAL_FRD):
            raise ValueError(f"ODOMETRY.frame_id: expected MAV_FRAME_LOCAL_NED (1) or LOCAL_FRD (20), got {m.frame_id}")
        r = quaternion_matrix(*m.q)
        pos = np.array([m.x, m.y, m.z], dtype=float)
        vel = np.array([m.vx, m.vy, m.vz], dtype=float)
        if not (np.isfinite(pos).all() and np.isfinite(vel).all()):
            raise ValueError("ODOMETRY: position or velocity not finite")
        if m.child_frame_id == MAV_FRAME_BODY_FRD:
            vel = r @ vel
        elif m.child_frame_id not in (MAV_FRAME_LOCAL_NED, MAV_FRAME_LOCAL_FRD):
            raise ValueError(f"ODOMETRY.child_frame_id: expected MAV_FRAME_BODY_FRD (12) or the local frame, got {m.child_frame_id}")
        self._q = D @ pos + 0.0
        self._v = D @ vel + 0.0
        self._t_pos = self._clock()
        self._set_attitude(r)

    def _on_setpoint(self, m: Any) -> None:
        if m.type_mask & _VEL_IGNORE:
            self._setpoint = None  # the vehicle is not tracking a velocity: no setpoint to read
            return
        vel = np.array([m.vx, m.vy, m.vz], dtype=float)
        if not np.isfinite(vel).all():
            raise ValueError("POSITION_TARGET_LOCAL_NED: velocity not finite")
        if m.coordinate_frame in (MAV_FRAME_LOCAL_NED, MAV_FRAME_LOCAL_OFFSET_NED):
            self._setpoint = D @ vel + 0.0
        elif m.coordinate_frame in (MAV_FRAME_BODY_NED, MAV_FRAME_BODY_OFFSET_NED, MAV_FRAME_BODY_FRD):
            self._setpoint = self._r @ (D @ vel) + 0.0  # body FRD velocities (the spec for frames 8, 9, 12)
        else:
            raise ValueError(f"POSITION_TARGET_LOCAL_NED.coordinate_frame: unsupported frame {m.coordinate_frame}")
        self._t_sp = self._clock()

    def _on_obstacle_distance(self, m: Any) -> None:
        pose = self._pose()
        if pose is None:
            return
        sectors = obstacle_distance_points(
            m.distances, increment=m.increment, increment_f=getattr(m, "increment_f", 0.0),
            angle_offset=getattr(m, "angle_offset", 0.0), min_distance=m.min_distance,
            max_distance=m.max_distance, frame=getattr(m, "frame", 0), pose=pose,
        )
        self.memory.update(("OBSTACLE_DISTANCE", m.get_srcComponent(), m.sensor_type), sectors, self._clock())

    def _on_distance_sensor(self, m: Any) -> None:
        pose = self._pose()
        if pose is None:
            return
        enum = self._mavutil.mavlink.enums["MAV_SENSOR_ORIENTATION"]
        entry = enum.get(m.orientation)
        if entry is None:
            raise ValueError(f"DISTANCE_SENSOR.orientation: unknown value {m.orientation}")
        sectors = distance_sensor_points(
            current_distance=m.current_distance, min_distance=m.min_distance, max_distance=m.max_distance,
            orientation=entry.name, quaternion=getattr(m, "quaternion", None),
            horizontal_fov=getattr(m, "horizontal_fov", 0.0), covariance=m.covariance,
            signal_quality=getattr(m, "signal_quality", 0), pose=pose, sigma_k=self.sigma_k,
        )
        self.memory.update(("DISTANCE_SENSOR", m.get_srcComponent(), m.id), sectors, self._clock())

    # ------------------------------------------------------------------ what is sent (only when asked)

    def _send_velocity(self, v_world: np.ndarray, yaw_rate: float) -> None:
        v = D @ v_world
        mask = 1 | 2 | 4 | 64 | 128 | 256 | 1024  # use velocity and yaw rate only
        self._conn.mav.set_position_target_local_ned_send(
            int((self._clock() - self._t0) * 1000) & 0xFFFFFFFF, self.system_id or 1, 1,
            MAV_FRAME_LOCAL_NED, mask, 0.0, 0.0, 0.0, float(v[0]), float(v[1]), float(v[2]),
            0.0, 0.0, 0.0, 0.0, -yaw_rate,
        )

    def _request_rates(self) -> None:
        self._requested = True
        for name, hz in self.request_rates.items():
            self._conn.mav.command_long_send(
                self.system_id, 1, MAV_CMD_SET_MESSAGE_INTERVAL, 0, float(_MSG_IDS[name]), 1e6 / hz, 0, 0, 0, 0, 0
            )
        self._event("asked for message rates: " + ", ".join(f"{k} {v:g} Hz" for k, v in self.request_rates.items()))


_HANDLERS: dict[str, Callable[[MavlinkWorld, Any], None]] = {
    "LOCAL_POSITION_NED": MavlinkWorld._on_local_position,
    "ATTITUDE": MavlinkWorld._on_attitude,
    "ODOMETRY": MavlinkWorld._on_odometry,
    "POSITION_TARGET_LOCAL_NED": MavlinkWorld._on_setpoint,
    "OBSTACLE_DISTANCE": MavlinkWorld._on_obstacle_distance,
    "DISTANCE_SENSOR": MavlinkWorld._on_distance_sensor,
}


class SetpointOperator:
    """The operator of a feedback-only flight: the vehicle's own velocity setpoint, else its velocity.

    ``v_cmd`` (body FLU) is ``R(yaw)^T v_sp`` when :meth:`MavlinkWorld.velocity_setpoint`
    is fresh (so the loop's ``u_ref = v_sp - v``), else ``R(yaw)^T v`` (``u_ref = 0``).
    ``frames`` counts the frames of each source (``"setpoint"``, ``"hold"``).
    """

    def __init__(self, world: MavlinkWorld) -> None:
        self.world = world
        self.frames = {"setpoint": 0, "hold": 0}
        self.source = "hold"

    def reset(self, scene: Any) -> None:
        self.frames = {"setpoint": 0, "hold": 0}

    def act(self, obs: Any) -> Any:
        sp = self.world.velocity_setpoint()
        target = obs.v if sp is None else sp
        self.source = "hold" if sp is None else "setpoint"
        self.frames[self.source] += 1
        c, s = math.cos(obs.yaw), math.sin(obs.yaw)
        x, y, z = (float(t) for t in target)
        return OperatorCommand(np.array([c * x + s * y, -s * x + c * y, z]))
