"""Which ``Host`` and ``Origin`` headers a local page server accepts (DNS rebinding, CSRF).

Every server of the project (the viser pages, the study session server, the
pointing server) listens on one address.  Two attacks reach it from a web page
open in the same browser as the page:

* **cross-site WebSocket / POST**: a script on ``http://evil.example`` opens
  ``ws://127.0.0.1:8080/`` (browsers allow it; the server sees
  ``Origin: http://evil.example``) and drives the vest.  Refused: an ``Origin``
  header must be this server's own (``http://`` + an accepted ``Host``);
  ``Origin: null`` (sandboxed frames, ``file:`` pages) is refused too.  A request
  with no ``Origin`` comes from no web page (a tracker, ``curl``) and is accepted.
* **DNS rebinding**: ``evil.example`` resolves to 127.0.0.1, so the page is
  same-origin to the browser and could read ``GET /state``; but its requests
  carry ``Host: evil.example:8080``.  Refused: ``Host`` must name the bound
  address (with a loopback bind, also ``localhost``, ``127.0.0.1`` or ``[::1]``;
  with a wildcard bind, the address the connection reached or this machine's
  name), with the bound port.

:func:`refusal` is the one rule; each server calls it and answers 403 with its text.
"""

from __future__ import annotations

import ipaddress
import socket
from functools import lru_cache

__all__: list[str] = []

_LOOPBACK_NAMES = ("localhost", "127.0.0.1", "[::1]")


def _bracket(host: str) -> str:
    return f"[{host}]" if ":" in host and not host.startswith("[") else host


def _is_loopback(host: str) -> bool:
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip("[]")).is_loopback
    except ValueError:
        return False


def _is_wildcard(host: str) -> bool:
    return host.strip("[]") in ("", "0.0.0.0", "::")


@lru_cache(maxsize=1)
def _machine_names() -> tuple[str, ...]:
    names = {socket.gethostname()}
    try:
        names.add(socket.getfqdn())
    except OSError:  # pragma: no cover - resolver trouble: the short name still counts
        pass
    return tuple(n.lower() for n in names if n)


def _host_names(bound: str, local_address: str | None) -> set[str]:
    """Names (without port) a ``Host`` header may carry for a server bound to ``bound``."""
    names = {_bracket(bound).lower()}
    if _is_loopback(bound):
        names.update(_LOOPBACK_NAMES)
    if _is_wildcard(bound):
        if local_address:
            names.add(_bracket(local_address).lower())
            if _is_loopback(local_address):
                names.update(_LOOPBACK_NAMES)
        names.update(_machine_names())
    return names


def _accepted_hosts(bound: str, port: int, local_address: str | None = None) -> set[str]:
    """Every ``Host`` header value accepted: ``name:port`` (and bare ``name`` on port 80)."""
    names = _host_names(bound, local_address)
    hosts = {f"{n}:{port}" for n in names}
    if port == 80:
        hosts |= names
    return hosts


def refusal(host_header: str | None, origin: str | None, *, bound: str, port: int,
            local_address: str | None = None) -> str | None:
    """Why a request must be refused (403), or ``None`` when it may go on.

    ``bound`` is the address the server listens on, ``port`` the bound port and
    ``local_address`` the address the connection reached (for a wildcard bind).
    """
    accepted = _accepted_hosts(bound, port, local_address)
    host = (host_header or "").strip().lower()
    if host not in accepted:
        return f"Host {host_header!r} is not this server's address ({_bracket(bound)}:{port})"
    if origin is None:
        return None
    if origin.strip().lower() not in {f"http://{h}" for h in accepted}:
        return f"Origin {origin!r} is not this server's own page (http://{host})"
    return None


def header_refusal(hosts: list[str], origins: list[str], *, bound: str, port: int,
                   local_address: str | None = None) -> str | None:
    """:func:`refusal` for a request's every ``Host`` and ``Origin`` header.

    Two of either are refused (no telling which one a proxy or browser meant).
    """
    host = hosts[0] if len(hosts) == 1 else None
    origin = origins[0] if len(origins) == 1 else (None if not origins else "(several)")
    return refusal(host, origin, bound=bound, port=port, local_address=local_address)
