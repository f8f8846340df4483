"""The session's browser pages: one local HTTP server in front of a :class:`~aerohaptix.study.session.SessionHub`.

* ``GET /`` the participant's page (``web/study.html``); ``GET /?experimenter=1``
  the same page with the experimenter's controls (pause, resume, repeat, abort).
* ``GET /state`` the page on show as JSON (the page polls it).
* ``GET /replay/<participant>/<log>.parquet`` a flight of this study (``study_dir``)
  as viser's static 3-D replay page (built on the first request, kept beside the
  log as ``<log>.replay.html``): the operator view's end-of-flight link.
* ``POST /answer`` ``{"seq": n, "kind": "...", "data": {...}}`` a participant's
  answer; ``POST /control`` ``{"action": "pause" | "resume" | "repeat" | "abort"}``.
  Replies ``{"ok": true}`` or ``{"ok": false, "error": "..."}`` (HTTP 400).

Loopback only unless ``allow_remote`` (anyone who reaches the port can answer
for the participant).  POSTs need ``Content-Type: application/json``.  Every
request needs a ``Host`` naming this server's address and, when the browser sends
an ``Origin``, this server's own origin (:mod:`aerohaptix._webguard`), so another
web page open in the same browser can neither answer, abort, nor read ``/state``
(DNS rebinding).  A malformed request gets a 4xx reply; the server goes on.
"""

from __future__ import annotations

import json
import re
import threading
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from pathlib import Path
from typing import Any

from aerohaptix._webguard import header_refusal
from aerohaptix.layoutopt.pointing import _check_listen
from aerohaptix.study.session import SessionHub

__all__ = ["DEFAULT_PORT", "SessionServer"]

DEFAULT_PORT = 8770
_MAX_BODY = 256 * 1024


class SessionServer:
    """Serve ``hub`` on ``host:port`` in a background thread (``port=0``: any free port, see :attr:`port`)."""

    def __init__(self, hub: SessionHub, host: str = "127.0.0.1", port: int = DEFAULT_PORT, *,
                 allow_remote: bool = False) -> None:
        _check_listen("study session server", host, port, allow_remote)
        self.hub, self.host, self.port = hub, host, port
        self._page = resources.files("aerohaptix").joinpath("web", "study.html").read_bytes()
        self._httpd: ThreadingHTTPServer | None = None
        self._thread: threading.Thread | None = None
        #: the study folder whose flight logs ``/replay/...`` serves (None: no replays)
        self.study_dir: Path | None = None
        self._replay_lock = threading.Lock()

    def _replay(self, path: str) -> tuple[int, bytes, str]:
        """``/replay/P01/trial-01-a1.parquet``: the log's replay page (only logs under the study folder)."""
        m = re.fullmatch(r"/replay/(P\d+)/([A-Za-z0-9_.-]+\.parquet)", path)
        if self.study_dir is None or m is None:
            return 404, b'{"ok": false, "error": "not found"}', "application/json"
        log = Path(self.study_dir) / m.group(1) / m.group(2)
        page = log.with_name(log.name + ".replay.html")
        with self._replay_lock:  # built once, however many clicks
            if not page.exists():
                if not log.is_file():
                    return 404, b'{"ok": false, "error": "no such flight log"}', "application/json"
                from aerohaptix.view.replay import load_flight, save_replay_html

                try:
                    save_replay_html(load_flight(log), page)
                except (ValueError, OSError, ImportError) as exc:
                    return 500, json.dumps({"ok": False, "error": f"replay of {log.name}: {exc}"}).encode(), \
                        "application/json"
        return 200, page.read_bytes(), "text/html; charset=utf-8"

    @property
    def url(self) -> str:
        """The participant page's address."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/"

    def start(self) -> SessionServer:
        server = self

        class Handler(BaseHTTPRequestHandler):
            def log_message(self, format: str, *args: Any) -> None:  # noqa: A002 - quiet
                pass

            def _send(self, code: int, body: bytes, ctype: str = "application/json") -> None:
                self.send_response(code)
                self.send_header("Content-Type", ctype)
                self.send_header("Content-Length", str(len(body)))
                self.send_header("Cache-Control", "no-store")
                self.send_header("X-Content-Type-Options", "nosniff")
                self.end_headers()
                self.wfile.write(body)

            def _refused(self) -> bool:
                """Answer 403 for a foreign Host (DNS rebinding) or Origin; True when refused."""
                why = header_refusal(self.headers.get_all("Host") or [], self.headers.get_all("Origin") or [],
                                     bound=server.host, port=server.port,
                                     local_address=str(self.connection.getsockname()[0]))
                if why is not None:
                    self._send(403, json.dumps({"ok": False, "error": why}).encode())
                return why is not None

            def _body(self) -> tuple[Any, tuple[int, str] | None]:
                """The request's JSON body, or the error reply (code, text) for a malformed one."""
                raw = self.headers.get("Content-Length")
                try:
                    n = int(raw if raw is not None else 0)
                except ValueError:
                    return None, (400, f"Content-Length {raw!r} is not a number")
                if n < 0:
                    return None, (400, f"Content-Length {raw!r} is negative")
                if n > _MAX_BODY:
                    return None, (413, "body too large")
                try:
                    return json.loads(self.rfile.read(n) or b"null"), None
                except (ValueError, UnicodeDecodeError) as exc:  # JSONDecodeError is a ValueError
                    return None, (400, f"not JSON ({exc})")
                except RecursionError:
                    return None, (400, "not JSON (nested too deep)")

            def do_GET(self) -> None:  # noqa: N802 - http.server's name
                if self._refused():
                    return
                path = self.path.split("?", 1)[0]
                if path in ("/", "/index.html"):
                    self._send(200, server._page, "text/html; charset=utf-8")
                elif path == "/state":
                    self._send(200, json.dumps(server.hub.state(), default=str).encode())
                elif path.startswith("/replay/"):
                    self._send(*server._replay(path))
                else:
                    self._send(404, b'{"ok": false, "error": "not found"}')

            def do_POST(self) -> None:  # noqa: N802
                path = self.path.split("?", 1)[0]
                if self._refused():
                    return
                if not (self.headers.get("Content-Type") or "").startswith("application/json"):
                    return self._send(415, b'{"ok": false, "error": "expected Content-Type: application/json"}')
                msg, bad = self._body()
                if bad is not None:
                    self.close_connection = True  # the unread body must not be taken for a request
                    return self._send(bad[0], json.dumps({"ok": False, "error": bad[1]}).encode())
                if not isinstance(msg, dict):
                    return self._send(400, b'{"ok": false, "error": "expected a JSON object"}')
                try:
                    if path == "/answer":
                        reply = server.hub.submit(msg.get("seq"), msg.get("kind"), msg.get("data"))
                    elif path == "/control":
                        reply = server.hub.control(msg.get("action"))
                    else:
                        return self._send(404, b'{"ok": false, "error": "not found"}')
                except (ValueError, TypeError, OverflowError, RecursionError) as exc:
                    # an answer the hub cannot take is the sender's error, never the server's end
                    reply = {"ok": False, "error": f"bad answer ({type(exc).__name__}: {exc})"}
                self._send(200 if reply.get("ok") else 400, json.dumps(reply).encode())

        try:
            self._httpd = ThreadingHTTPServer((self.host, self.port), Handler)
        except OSError as exc:
            raise OSError(f"study session server: cannot listen on {self.host}:{self.port} "
                          f"({exc.strerror or exc})") from exc
        self._httpd.daemon_threads = True
        self.port = int(self._httpd.server_address[1])
        self._thread = threading.Thread(target=self._httpd.serve_forever, name="study-http", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop serving."""
        if self._httpd is not None:
            self._httpd.shutdown()
            self._httpd.server_close()
            self._httpd = None

    def __enter__(self) -> SessionServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()
