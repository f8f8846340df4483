"""Pointing inputs for the perceptual study: a browser page, WebSocket trackers and UDP.

The paper's participants pointed with a VR controller; here the direction comes from
any of three inputs that all feed one :class:`PointingHub`:

* :class:`PointingServer`: one local port that serves the pointing page
  (``GET /``, ``/pointing.js`` from package data, ``/status``) and speaks JSON over a
  WebSocket at ``/ws`` to the page and to any tracker (a VR controller bridge, a
  motion-capture script).  Loopback only unless a host is given.
* :class:`UdpPointer`: the same JSON messages as UDP datagrams, for trackers that
  cannot open a WebSocket.

Messages (UTF-8 JSON objects; directions are body-frame FLU unit vectors; angles are
radians, theta from straight up, phi from forward towards the left)::

    client -> hub  {"type": "point", "theta": 1.2, "phi": 0.3}          aim (repeatable)
                   {"type": "point", "direction": [x, y, z]}            aim (normalised)
                   {"type": "point", ..., "confirm": true}              aim and confirm
                   {"type": "confirm"}                                  record the last aim
                   {"type": "continue"}                                 end a break early
                   {"type": "hello"}                                    ask for the state
                   optional on point/confirm: "trial": index            rejects stale sends
    hub -> client  {"type": "trial", "index": i, "total": n, "completed": k,
                    "state": "vibrating" | "waiting" | "break" | "done" | "idle", ...}
                   {"type": "ack", "trial": i, "theta": .., "phi": .., "direction": [..]}
                   {"type": "error", "reason": "..."}

A confirm counts only while the runner waits for a direction (state ``waiting``) and
only the first one per trial; aims are forgotten when a new trial starts, so a confirm
never records the previous trial's direction.  See ``docs/collect.md``.
"""

from __future__ import annotations

import contextlib
import ipaddress
import json
import math
import queue
import socket
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from importlib import resources
from typing import Any

import numpy as np

__all__ = [
    "DEFAULT_HTTP_PORT",
    "DEFAULT_UDP_PORT",
    "STATES",
    "PointedDirection",
    "PointingError",
    "PointingHub",
    "PointingServer",
    "UdpPointer",
    "angles_from_direction",
    "parse_message",
]

DEFAULT_HTTP_PORT = 8765
DEFAULT_UDP_PORT = 8766
STATES = ("idle", "vibrating", "waiting", "break", "done")
_MESSAGE_TYPES = ("point", "confirm", "continue", "hello")
_MAX_MESSAGE_BYTES = 64 * 1024


class PointingError(ValueError):
    """A pointing message that is not valid JSON or breaks the schema (names the field)."""


@dataclass(frozen=True)
class PointedDirection:
    """One confirmed direction: body-frame unit vector and its (theta, phi) in radians."""

    direction: tuple[float, float, float]
    theta: float
    phi: float
    trial: int
    source: str
    received: float  # time.monotonic() when the confirm arrived


def angles_from_direction(direction: Any) -> tuple[float, float]:
    """(theta, phi) of a unit vector: theta from +z in [0, pi], phi from +x to +y in (-pi, pi]."""
    x, y, z = (float(c) for c in direction)
    theta = math.acos(max(-1.0, min(1.0, z)))
    phi = math.atan2(y, x)
    if phi <= -math.pi:
        phi = math.pi
    return theta, phi


def _direction_from_angles(theta: float, phi: float) -> tuple[float, float, float]:
    s = math.sin(theta)
    return (s * math.cos(phi), s * math.sin(phi), math.cos(theta))


def _finite(value: Any, field: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise PointingError(f"pointing message: field {field!r} must be a number, got {value!r}")
    number = float(value)
    if not math.isfinite(number):
        raise PointingError(f"pointing message: field {field!r} must be finite, got {value!r}")
    return number


def parse_message(data: str | bytes | Mapping[str, Any]) -> dict[str, Any]:
    """Validate one client message; return it normalised.

    A ``point`` comes back with ``direction`` (unit 3-tuple), ``theta`` and ``phi``
    filled in whichever form it was sent in, ``confirm`` as a bool and ``trial`` as an
    int or None.  Raises :class:`PointingError` naming the field and value at fault.
    """
    if isinstance(data, bytes | bytearray):
        if len(data) > _MAX_MESSAGE_BYTES:
            raise PointingError(f"pointing message: {len(data)} bytes, at most {_MAX_MESSAGE_BYTES}")
        try:
            data = bytes(data).decode("utf-8")
        except UnicodeDecodeError as exc:
            raise PointingError(f"pointing message: not UTF-8 ({exc.reason})") from exc
    if isinstance(data, str):
        try:
            message = json.loads(data)
        except json.JSONDecodeError as exc:
            raise PointingError(f"pointing message: not JSON ({exc.msg} at {exc.pos})") from exc
    else:
        message = data
    if not isinstance(message, Mapping):
        raise PointingError(f"pointing message: expected a JSON object, got {message!r:.80}")
    kind = message.get("type")
    if kind not in _MESSAGE_TYPES:
        raise PointingError(
            f"pointing message: field 'type' must be one of {list(_MESSAGE_TYPES)}, got {kind!r}"
        )
    out: dict[str, Any] = {"type": kind}
    trial = message.get("trial")
    if trial is not None and (isinstance(trial, bool) or not isinstance(trial, int) or trial < 0):
        raise PointingError(f"pointing message: field 'trial' must be an index >= 0, got {trial!r}")
    out["trial"] = trial
    if kind == "point":
        if "direction" in message:
            raw = message["direction"]
            if not isinstance(raw, list | tuple) or len(raw) != 3:
                raise PointingError(
                    f"pointing message: field 'direction' must be [x, y, z], got {raw!r:.80}"
                )
            vec = np.array([_finite(c, f"direction[{i}]") for i, c in enumerate(raw)])
            norm = float(np.linalg.norm(vec))
            if not norm > 1e-9:
                raise PointingError(f"pointing message: field 'direction' is zero, got {raw!r}")
            vec = vec / norm
            direction = (float(vec[0]), float(vec[1]), float(vec[2]))
            theta, phi = angles_from_direction(direction)
        elif "theta" in message and "phi" in message:
            theta = _finite(message["theta"], "theta")
            phi = _finite(message["phi"], "phi")
            if not 0.0 <= theta <= math.pi:
                raise PointingError(f"pointing message: field 'theta' must be in [0, pi], got {theta!r}")
            direction = _direction_from_angles(theta, phi)
            theta, phi = angles_from_direction(direction)  # phi wrapped to (-pi, pi]
        else:
            raise PointingError(
                "pointing message: a 'point' needs 'direction' [x, y, z] or both 'theta' and 'phi'"
            )
        confirm = message.get("confirm", False)
        if not isinstance(confirm, bool):
            raise PointingError(f"pointing message: field 'confirm' must be true/false, got {confirm!r}")
        out.update(direction=direction, theta=theta, phi=phi, confirm=confirm)
    return out


Listener = Callable[[dict[str, Any]], None]


class PointingHub:
    """Thread-safe meeting point of the runner and every pointing input.

    Inputs call :meth:`handle` with each message and register a listener with
    :meth:`add_listener` to receive state broadcasts; the runner calls
    :meth:`announce`, :meth:`new_trial`, :meth:`wait_direction` and
    :meth:`wait_continue`.
    """

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._status: dict[str, Any] = {"type": "trial", "state": "idle", "index": 0, "total": 0, "completed": 0}
        self._listeners: list[Listener] = []
        self._aims: dict[str, tuple[tuple[float, float, float], float, float]] = {}
        self._accepting: int | None = None
        self._confirmed: queue.Queue[PointedDirection] = queue.Queue()
        self._continue = threading.Event()
        self._closed = threading.Event()

    # --- for the inputs -------------------------------------------------------------
    def add_listener(self, listener: Listener) -> None:
        """Receive every state broadcast (called from the runner's thread)."""
        with self._lock:
            self._listeners.append(listener)

    def remove_listener(self, listener: Listener) -> None:
        """Stop receiving broadcasts."""
        with self._lock:
            with contextlib.suppress(ValueError):
                self._listeners.remove(listener)

    @property
    def status(self) -> dict[str, Any]:
        """The last announced state message (a copy)."""
        with self._lock:
            return dict(self._status)

    def handle(self, message: str | bytes | Mapping[str, Any], source: str) -> dict[str, Any] | None:
        """Act on one client message; return the reply for that client (or None).

        Invalid messages come back as ``{"type": "error", ...}`` rather than raising, so
        one bad tracker cannot stop a server thread.
        """
        try:
            msg = parse_message(message)
        except PointingError as exc:
            return {"type": "error", "reason": str(exc)}
        kind = msg["type"]
        if kind == "hello":
            return self.status
        if kind == "continue":
            with self._lock:
                in_break = self._status.get("state") == "break"
            if not in_break:
                return {"type": "error", "reason": "continue: not in a break"}
            self._continue.set()
            return None
        with self._lock:
            if kind == "point":
                self._aims[source] = (msg["direction"], msg["theta"], msg["phi"])
                if not msg["confirm"]:
                    return None
            return self._confirm_locked(msg["trial"], source)

    def _confirm_locked(self, trial: int | None, source: str) -> dict[str, Any]:
        if self._accepting is None:
            return {
                "type": "error",
                "reason": f"confirm: not waiting for a direction (state {self._status.get('state')})",
            }
        if trial is not None and trial != self._accepting:
            return {"type": "error", "reason": f"confirm: trial {trial} is not the current trial {self._accepting}"}
        aim = self._aims.get(source)
        if aim is None:
            return {"type": "error", "reason": "confirm: point at a direction first"}
        direction, theta, phi = aim
        index = self._accepting
        self._accepting = None
        self._confirmed.put(PointedDirection(direction, theta, phi, index, source, time.monotonic()))
        return {"type": "ack", "trial": index, "theta": theta, "phi": phi, "direction": list(direction)}

    # --- for the runner -------------------------------------------------------------
    def announce(self, state: str, index: int, total: int, completed: int, **extra: Any) -> None:
        """Broadcast the study state to every input (page shows it, trackers may use it).

        Announcing ``waiting`` opens trial ``index`` for confirms at once, so a fast
        tracker that answers the broadcast is never refused.
        """
        if state not in STATES:
            raise PointingError(f"pointing state must be one of {list(STATES)}, got {state!r}")
        status = {"type": "trial", "index": int(index), "total": int(total),
                  "completed": int(completed), "state": state, **extra}
        with self._lock:
            self._status = status
            if state == "waiting":  # accept confirms before anyone can hear "waiting"
                self._accepting = int(index)
            listeners = list(self._listeners)
        for listener in listeners:
            with contextlib.suppress(Exception):
                listener(dict(status))

    def new_trial(self) -> None:
        """Forget every aim and any unclaimed confirm: a new cue starts."""
        with self._lock:
            self._aims.clear()
            self._accepting = None
        while True:
            try:
                self._confirmed.get_nowait()
            except queue.Empty:
                break

    def wait_direction(self, trial: int, timeout: float | None = None) -> PointedDirection | None:
        """Accept confirms for ``trial`` and wait for the first; None on timeout or close."""
        with self._lock:
            self._accepting = trial
        deadline = None if timeout is None else time.monotonic() + timeout
        try:
            while not self._closed.is_set():
                slice_s = 0.1 if deadline is None else min(0.1, deadline - time.monotonic())
                if slice_s <= 0:
                    return None
                try:
                    got = self._confirmed.get(timeout=slice_s)
                except queue.Empty:
                    continue
                if got.trial == trial:
                    return got
            return None
        finally:
            with self._lock:
                self._accepting = None

    def wait_continue(self, timeout: float | None) -> bool:
        """Wait until a client sends ``continue`` or ``timeout`` passes; True if sent."""
        self._continue.clear()
        deadline = None if timeout is None else time.monotonic() + timeout
        while not self._closed.is_set():
            slice_s = 0.1 if deadline is None else min(0.1, deadline - time.monotonic())
            if slice_s <= 0:
                return False
            if self._continue.wait(slice_s):
                self._continue.clear()
                return True
        return False

    def close(self) -> None:
        """Wake every waiter; later waits return at once."""
        self._closed.set()

    @property
    def closed(self) -> bool:
        """True once :meth:`close` was called."""
        return self._closed.is_set()


def _check_listen(what: str, host: str, port: int, allow_remote: bool) -> None:
    """Refuse a non-loopback host unless allowed, and a port outside 0..65535."""
    if not _is_loopback(host) and not allow_remote:
        raise PointingError(
            f"{what}: host {host!r} is not loopback; pass allow_remote=True to expose it"
        )
    if not 0 <= port <= 65535:
        raise PointingError(f"{what}: port must be 0..65535, got {port!r}")


def _is_loopback(host: str) -> bool:
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _web_file(name: str) -> bytes:
    return resources.files("aerohaptix").joinpath("web", name).read_bytes()


_CONTENT_TYPES = {
    "pointing.html": "text/html; charset=utf-8",
    "pointing.js": "text/javascript; charset=utf-8",
}


class PointingServer:
    """HTTP + WebSocket server on one port: the pointing page and the stream at ``/ws``.

    ``port=0`` picks a free port (see :attr:`port`).  Binding to a non-loopback host
    needs ``allow_remote=True``: anyone who can reach the port can record directions.
    Browsers may only open the WebSocket from this server's own page (Origin check);
    trackers that send no Origin header are accepted; a foreign ``Host`` (DNS
    rebinding) is refused on every path (:mod:`aerohaptix._webguard`).
    """

    def __init__(self, hub: PointingHub, host: str = "127.0.0.1", port: int = DEFAULT_HTTP_PORT,
                 *, allow_remote: bool = False) -> None:
        _check_listen("pointing server", host, port, allow_remote)
        self.hub = hub
        self.host = host
        self._requested_port = port
        self._server: Any = None
        self._thread: threading.Thread | None = None
        self._clients: set[Any] = set()
        self._clients_lock = threading.Lock()
        self._pages = {name: _web_file(name) for name in _CONTENT_TYPES}
        self.port = port

    @property
    def url(self) -> str:
        """The page's address, e.g. ``http://127.0.0.1:8765/``."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/"

    @property
    def ws_url(self) -> str:
        """The stream's address, e.g. ``ws://127.0.0.1:8765/ws``."""
        return self.url.replace("http://", "ws://", 1) + "ws"

    def start(self) -> PointingServer:
        """Bind and serve in a background thread; returns self."""
        from websockets.sync.server import serve

        try:
            self._server = serve(self._handler, self.host, self._requested_port,
                                 process_request=self._process_request, compression=None,
                                 server_header=None)
        except OSError as exc:
            raise OSError(f"pointing server: cannot listen on {self.host}:{self._requested_port} ({exc.strerror or exc})") from exc
        self.port = int(self._server.socket.getsockname()[1])
        self.hub.add_listener(self._broadcast)
        self._thread = threading.Thread(target=self._server.serve_forever, name="pointing-http", daemon=True)
        self._thread.start()
        return self

    def _process_request(self, connection: Any, request: Any) -> Any:
        from websockets.datastructures import Headers
        from websockets.http11 import Response

        from aerohaptix._webguard import header_refusal

        local = connection.local_address
        why = header_refusal(request.headers.get_all("Host"), request.headers.get_all("Origin"),
                             bound=self.host, port=self.port, local_address=str(local[0]) if local else None)
        if why is not None:  # a foreign Host (DNS rebinding) or another page's Origin
            return connection.respond(403, f"forbidden: {why}\n")
        path = request.path.split("?", 1)[0]
        if path == "/ws":
            return None
        name = {"/": "pointing.html", "/index.html": "pointing.html", "/pointing.js": "pointing.js"}.get(path)
        if name is not None:
            body = self._pages[name]
            ctype = _CONTENT_TYPES[name]
        elif path == "/status":
            body = json.dumps(self.hub.status).encode()
            ctype = "application/json"
        else:
            return connection.respond(404, "not found\n")
        headers = Headers([("Content-Type", ctype), ("Content-Length", str(len(body))),
                           ("Cache-Control", "no-store"), ("Connection", "close"),
                           ("X-Content-Type-Options", "nosniff")])
        return Response(200, "OK", headers, body)

    def _handler(self, connection: Any) -> None:
        source = f"ws:{id(connection)}"
        with self._clients_lock:
            self._clients.add(connection)
        try:
            connection.send(json.dumps(self.hub.status))
            for raw in connection:
                reply = self.hub.handle(raw, source)
                if reply is not None:
                    connection.send(json.dumps(reply))
        except Exception:  # a broken client must not stop the server
            pass
        finally:
            with self._clients_lock:
                self._clients.discard(connection)

    def _broadcast(self, status: dict[str, Any]) -> None:
        text = json.dumps(status)
        with self._clients_lock:
            clients = list(self._clients)
        for client in clients:
            with contextlib.suppress(Exception):
                client.send(text)

    def close(self) -> None:
        """Stop serving and close every connection."""
        self.hub.remove_listener(self._broadcast)
        if self._server is not None:
            self._server.shutdown()
            with self._clients_lock:
                clients = list(self._clients)
            for client in clients:
                with contextlib.suppress(Exception):
                    client.close()
            self._server = None
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None

    def __enter__(self) -> PointingServer:
        return self.start() if self._server is None else self

    def __exit__(self, *exc: object) -> None:
        self.close()


class UdpPointer:
    """UDP JSON listener: one message per datagram, replies go back to the sender.

    Every sender that has sent at least one datagram (``{"type": "hello"}`` is enough)
    also receives the state broadcasts, so a tracker knows when a trial waits.
    """

    def __init__(self, hub: PointingHub, host: str = "127.0.0.1", port: int = DEFAULT_UDP_PORT,
                 *, allow_remote: bool = False) -> None:
        _check_listen("udp pointer", host, port, allow_remote)
        self.hub = hub
        self.host = host
        self.port = port
        self._sock: socket.socket | None = None
        self._thread: threading.Thread | None = None
        self._peers: set[tuple[Any, ...]] = set()
        self._peers_lock = threading.Lock()
        self._stop = threading.Event()

    @property
    def address(self) -> tuple[str, int]:
        """(host, port) the listener is bound to."""
        return self.host, self.port

    def start(self) -> UdpPointer:
        """Bind and listen in a background thread; returns self."""
        family = socket.AF_INET6 if ":" in self.host else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_DGRAM)
        try:
            sock.bind((self.host, self.port))
        except OSError as exc:
            sock.close()
            raise OSError(f"udp pointer: cannot bind {self.host}:{self.port} ({exc.strerror or exc})") from exc
        sock.settimeout(0.2)
        self._sock = sock
        self.port = int(sock.getsockname()[1])
        self._stop.clear()
        self.hub.add_listener(self._broadcast)
        self._thread = threading.Thread(target=self._loop, name="pointing-udp", daemon=True)
        self._thread.start()
        return self

    def _loop(self) -> None:
        assert self._sock is not None
        while not self._stop.is_set():
            try:
                data, peer = self._sock.recvfrom(_MAX_MESSAGE_BYTES + 1)
            except TimeoutError:
                continue
            except OSError:
                break
            with self._peers_lock:
                self._peers.add(peer)
            reply = self.hub.handle(data, f"udp:{peer[0]}:{peer[1]}")
            if reply is not None:
                with contextlib.suppress(OSError):
                    self._sock.sendto(json.dumps(reply).encode(), peer)

    def _broadcast(self, status: dict[str, Any]) -> None:
        sock = self._sock
        if sock is None:
            return
        data = json.dumps(status).encode()
        with self._peers_lock:
            peers = list(self._peers)
        for peer in peers:
            with contextlib.suppress(OSError):
                sock.sendto(data, peer)

    def close(self) -> None:
        """Stop listening."""
        self.hub.remove_listener(self._broadcast)
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self._sock is not None:
            self._sock.close()
            self._sock = None

    def __enter__(self) -> UdpPointer:
        return self.start() if self._sock is None else self

    def __exit__(self, *exc: object) -> None:
        self.close()
