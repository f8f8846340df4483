"""No other web page can read or drive a local server: foreign Origin, ``Origin: null`` and foreign Host get 403.

Issue 23, item 1.  Every server is probed the way a hostile page's browser would
reach it (all traffic on 127.0.0.1): a WebSocket handshake or POST with
``Origin: http://evil.example`` or ``Origin: null``, and a plain GET whose
``Host`` names another site (DNS rebinding).  Each probe is paired with the same
request from the page's own origin, which must go through, so every test can fail.
"""

from __future__ import annotations

import http.client
import json
import time

import msgspec
import numpy as np
import pytest

from aerohaptix._webguard import refusal

pytest.importorskip("websockets")

FOREIGN = ("http://evil.example", "null", "http://127.0.0.1.evil.example")


def _get(port: int, path: str, host: str | None = None, origin: str | None = None) -> int:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    try:
        conn.putrequest("GET", path, skip_host=True)
        conn.putheader("Host", host if host is not None else f"127.0.0.1:{port}")
        if origin is not None:
            conn.putheader("Origin", origin)
        conn.endheaders()
        resp = conn.getresponse()
        resp.read()
        return resp.status
    finally:
        conn.close()


def _ws_status(url: str, origin: str | None, host: str | None = None, subprotocols=None) -> int:
    """The status line's code a WebSocket handshake gets (101: accepted), sent as a browser would."""
    import base64
    import os
    import socket
    from urllib.parse import urlsplit

    u = urlsplit(url)
    lines = [f"GET {u.path or '/'} HTTP/1.1", f"Host: {host or u.netloc}", "Upgrade: websocket",
             "Connection: Upgrade", f"Sec-WebSocket-Key: {base64.b64encode(os.urandom(16)).decode()}",
             "Sec-WebSocket-Version: 13"]
    if origin is not None:
        lines.append(f"Origin: {origin}")
    if subprotocols:
        lines.append(f"Sec-WebSocket-Protocol: {', '.join(subprotocols)}")
    with socket.create_connection((u.hostname, u.port), timeout=10) as sock:
        sock.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
        status = b""
        while b"\r\n" not in status:
            chunk = sock.recv(1024)
            if not chunk:
                break
            status += chunk
    return int(status.split(b" ", 2)[1])


# ------------------------------------------------------------------ the rule


def test_rule_accepts_only_this_servers_own_host_and_origin() -> None:
    ok = refusal("127.0.0.1:8080", "http://127.0.0.1:8080", bound="127.0.0.1", port=8080)
    assert ok is None
    assert refusal("localhost:8080", None, bound="127.0.0.1", port=8080) is None
    for origin in FOREIGN + ("http://127.0.0.1:9999", "https://127.0.0.1:8080"):
        why = refusal("127.0.0.1:8080", origin, bound="127.0.0.1", port=8080)
        assert why is not None and "Origin" in why
    for host in ("evil.example:8080", "127.0.0.1:9999", "", None, "127.0.0.1"):
        why = refusal(host, None, bound="127.0.0.1", port=8080)
        assert why is not None and "Host" in why
    # a wildcard bind: the address the connection reached counts, a rebinding name does not
    assert refusal("10.1.2.3:8080", "http://10.1.2.3:8080", bound="0.0.0.0", port=8080,
                   local_address="10.1.2.3") is None
    assert refusal("evil.example:8080", None, bound="0.0.0.0", port=8080, local_address="10.1.2.3")


# ------------------------------------------------------------------ viser pages


def _encode(msg) -> bytes:
    return msgspec.msgpack.encode(msg.as_serializable_dict())


def _camera() -> bytes:
    """The first message viser's client sends: the server counts it connected from then on."""
    from viser import _messages

    return _encode(_messages.ViewerCameraMessage(
        wxyz=(1.0, 0.0, 0.0, 0.0), position=(1.0, 0.0, 0.0), fov=1.0, near=0.01, far=100.0,
        image_height=480, image_width=640, look_at=(0.0, 0.0, 0.0), up_direction=(0.0, 0.0, 1.0)))


def _click(uuid: str) -> bytes:
    from viser import _messages

    return _encode(_messages.GuiUpdateMessage(uuid=uuid, updates={"value": True}))


def _press(url: str, origin: str, uuid: str, panel) -> int:
    """Open viser's WebSocket as its client does, press the button ``uuid``: actuators seen running."""
    import viser
    from websockets.sync.client import connect

    ws_url = url.replace("http://", "ws://", 1)
    with connect(ws_url, origin=origin, subprotocols=[f"viser-v{viser.__version__}"],
                 open_timeout=10, max_size=None) as ws:
        ws.send(_camera())
        ws.send(_click(uuid))
        return _wait_running(panel, 3.0)


@pytest.fixture()
def panel():
    pytest.importorskip("viser")
    from aerohaptix.vest import Vest
    from aerohaptix.vest.layout import builtin_layout
    from aerohaptix.vest.transports.virtual import VirtualTransport, VirtualVest
    from aerohaptix.view.panel import VestPanel

    layout = builtin_layout()
    virtual = VirtualVest.from_layout(layout)
    with Vest(layout, VirtualTransport(virtual), keepalive_hz=0, install_signal_handlers=False) as vest:
        p = VestPanel(vest, virtual=virtual, port=0, pulse_s=0.3)
        try:
            yield p
        finally:
            p.close()


def _running(panel) -> int:
    return int(np.count_nonzero(panel.state()))


def _wait_running(panel, timeout: float = 3.0) -> int:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if _running(panel):
            return _running(panel)
        time.sleep(0.02)
    return 0


def test_a_foreign_origin_websocket_cannot_drive_the_vest(panel) -> None:
    """The done criterion: evil.example's page presses "sweep": nothing reaches the virtual vest."""
    url = panel.url
    port = panel.server.get_port()
    sweep = panel.buttons["sweep"]._impl.uuid
    for origin in FOREIGN:
        from websockets.exceptions import InvalidStatus

        with pytest.raises(InvalidStatus) as info:
            _press(url, origin, sweep, panel)
        assert info.value.response.status_code == 403
        time.sleep(0.2)
        assert _running(panel) == 0, f"{origin} drove the vest"
    assert _wait_running(panel, 0.5) == 0
    # the page's own origin does drive it (so this test can fail)
    assert _press(url, f"http://127.0.0.1:{port}", sweep, panel) > 0


@pytest.mark.parametrize("page", ["panel", "live", "replay", "scene"])
def test_every_viser_page_refuses_foreign_origin_null_origin_and_foreign_host(page, tmp_path) -> None:
    pytest.importorskip("viser")
    import viser

    server, closer = _open_page(page, tmp_path)
    try:
        port = server.get_port()
        ws = f"ws://127.0.0.1:{port}/"
        sub = [f"viser-v{viser.__version__}"]
        own = f"http://127.0.0.1:{port}"
        assert _get(port, "/") == 200
        assert _get(port, "/", origin=own) == 200
        assert _get(port, "/", host=f"evil.example:{port}") == 403
        assert _get(port, "/", host=f"localhost:{port}") == 200
        assert _ws_status(ws, own, subprotocols=sub) == 101
        assert _ws_status(ws, "http://evil.example", subprotocols=sub) == 403
        assert _ws_status(ws, "null", subprotocols=sub) == 403
        assert _ws_status(ws, own, host=f"evil.example:{port}", subprotocols=sub) == 403
    finally:
        closer()


def _open_page(page: str, tmp_path):
    from aerohaptix.sim.scene import generate_scene
    from aerohaptix.vest.layout import builtin_layout

    scene = generate_scene("forward", seed=1)
    if page == "panel":
        from aerohaptix.vest import Vest
        from aerohaptix.view.panel import VestPanel

        vest = Vest(builtin_layout(), keepalive_hz=0, install_signal_handlers=False).open()
        p = VestPanel(vest, port=0)
        return p.server, lambda: (p.close(), vest.close())
    if page == "live":
        from aerohaptix.view.live import LiveView

        v = LiveView(scene, port=0)
        return v.server, v.close
    if page == "replay":
        from aerohaptix.view.replay import FlightReplay, load_flight

        log = _flight_log(tmp_path, scene)
        r = FlightReplay(load_flight(log, scene=scene, layout=builtin_layout()), port=0)
        return r.server, r.close
    from aerohaptix.view.scene import show_scene

    s = show_scene(scene, port=0)
    return s, lambda: _stop(s)


def _stop(server) -> None:
    from aerohaptix.view._server import stop_server

    stop_server(server)


def _flight_log(tmp_path, scene):
    from aerohaptix.sim.trial import run_trial

    path = tmp_path / "flight.parquet"
    run_trial(scene, "VSC", seed=1, max_time=1.0).save_log(path)
    return path


def test_view_host_that_is_not_this_machines_is_a_clear_error() -> None:
    pytest.importorskip("viser")
    from aerohaptix.view._server import start_server

    t0 = time.monotonic()
    with pytest.raises(OSError, match=r"203\.0\.113\.7"):
        start_server("203.0.113.7", 0, allow_remote=True, what="vest panel")
    assert time.monotonic() - t0 < 10


# ------------------------------------------------------------------ study session server


@pytest.fixture()
def study_server(tmp_path):
    from aerohaptix.study.server import SessionServer

    hub = _study_hub(tmp_path)
    with SessionServer(hub, port=0) as s:
        yield s


def _study_hub(tmp_path):
    from aerohaptix.study.session import SessionHub

    return SessionHub()


def _post(port: int, path: str, body: bytes, *, origin: str | None = None, host: str | None = None,
          headers: dict | None = None) -> tuple[int, dict]:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=10)
    try:
        conn.putrequest("POST", path, skip_host=True)
        conn.putheader("Host", host if host is not None else f"127.0.0.1:{port}")
        conn.putheader("Content-Type", "application/json")
        extra = {"Content-Length": str(len(body))} | (headers or {})
        for k, v in extra.items():
            conn.putheader(k, v)
        if origin is not None:
            conn.putheader("Origin", origin)
        conn.endheaders()
        conn.send(body)
        resp = conn.getresponse()
        data = resp.read()
        return resp.status, (json.loads(data) if data else {})
    finally:
        conn.close()


def test_study_server_refuses_a_rebinding_host_and_foreign_origins(study_server) -> None:
    port = study_server.port
    assert _get(port, "/state") == 200
    assert _get(port, "/state", host=f"localhost:{port}") == 200
    assert _get(port, "/state", host=f"evil.example:{port}") == 403
    assert _get(port, "/", host=f"evil.example:{port}") == 403
    body = json.dumps({"action": "pause"}).encode()
    for origin in ("http://evil.example", "null"):
        assert _post(port, "/control", body, origin=origin)[0] == 403
    assert _post(port, "/control", body, host=f"evil.example:{port}",
                 origin=f"http://evil.example:{port}")[0] == 403
    assert _post(port, "/control", body, origin=f"http://127.0.0.1:{port}")[0] != 403


# ------------------------------------------------------------------ pointing server


def test_pointing_server_refuses_foreign_origin_null_and_foreign_host() -> None:
    from aerohaptix.layoutopt.pointing import PointingHub, PointingServer

    with PointingServer(PointingHub(), port=0) as s:
        port = s.port
        assert _get(port, "/status") == 200
        assert _get(port, "/status", host=f"evil.example:{port}") == 403
        own = f"http://127.0.0.1:{port}"
        assert _ws_status(s.ws_url, own) == 101
        assert _ws_status(s.ws_url, None) == 101  # a tracker sends no Origin
        assert _ws_status(s.ws_url, "http://evil.example") == 403
        assert _ws_status(s.ws_url, "null") == 403
        assert _ws_status(s.ws_url, own, host=f"evil.example:{port}") == 403


# ------------------------------------------------------------------ the real thing: a browser on a hostile page


def test_a_hostile_page_in_chromium_cannot_open_the_panel_socket_nor_rebind_to_it(panel, tmp_path,
                                                                                  monkeypatch) -> None:
    """Headless Chromium: a page from another origin opens the panel's WebSocket (refused); a rebinding
    name mapped to 127.0.0.1 loads the panel (403); the panel's own page opens it (accepted)."""
    import threading
    from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

    import viser

    import _chromium

    if not _chromium.os.path.exists(_chromium.CHROMIUM):
        pytest.skip("chromium not installed")
    monkeypatch.setattr(_chromium, "FLAGS", [*_chromium.FLAGS, "--host-resolver-rules=MAP evil.example 127.0.0.1"])

    class Evil(BaseHTTPRequestHandler):
        def log_message(self, *a) -> None:
            pass

        def do_GET(self) -> None:  # noqa: N802
            body = b"<html><body>another site</body></html>"
            self.send_response(200)
            self.send_header("Content-Type", "text/html")
            self.send_header("Content-Length", str(len(body)))
            self.end_headers()
            self.wfile.write(body)

    evil = ThreadingHTTPServer(("127.0.0.1", 0), Evil)
    threading.Thread(target=evil.serve_forever, daemon=True).start()
    port = panel.server.get_port()
    probe = (f"new Promise(r => {{ const ws = new WebSocket('ws://127.0.0.1:{port}/', ['viser-v{viser.__version__}']);"
             " ws.onopen = () => { r('open'); ws.close(); }; ws.onerror = () => r('refused');"
             " setTimeout(() => r('timeout'), 8000); })")
    try:
        with _chromium.launch(tmp_path) as tools:
            tools.call("Page.enable")
            tools.call("Page.navigate", url=f"http://localhost:{evil.server_address[1]}/")
            tools.wait_for("document.body && document.body.innerText.includes('another site')")
            assert tools.js(probe) == "refused"
            assert _running(panel) == 0
            tools.call("Page.navigate", url=f"http://evil.example:{port}/")
            text = tools.wait_for("document.body && document.body.innerText")
            assert text.startswith("forbidden: Host"), text
            tools.call("Page.navigate", url=f"http://127.0.0.1:{port}/")
            tools.wait_for("document.readyState === 'complete'")
            assert tools.js(probe) == "open"  # the page's own origin: the same socket opens
    finally:
        evil.shutdown()
        evil.server_close()
