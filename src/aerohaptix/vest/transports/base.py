"""The transport contract: how a :class:`~aerohaptix.vest.Vest` reaches the hardware.

A transport takes ready-made :class:`~aerohaptix.protocol.BleCommand` values and
delivers them (Bluetooth LE to the control unit, a USB serial adapter, or the
in-process emulator). It does no diffing and keeps no vest state: that is the
:class:`~aerohaptix.vest.Vest`'s job. Optional back-ends (``bleak``, ``pyserial``)
are imported only inside the branch of :func:`make_transport` that needs them, so
this package imports where they are missing.
"""

from __future__ import annotations

import json
import os
import threading
import time
from abc import ABC, abstractmethod
from collections.abc import Sequence
from types import TracebackType
from typing import IO, Any

from aerohaptix.protocol import BleCommand

__all__ = ["TRANSPORT_KINDS", "WIRE_PROTOCOLS", "Transport", "TransportError", "WireLog", "make_transport"]

WIRE_PROTOCOLS: tuple[str, ...] = ("json", "slots", "chain")
"""What a logged write carries: JSON objects, 3-byte slots, or raw chain bytes."""

TRANSPORT_KINDS: tuple[str, ...] = ("virtual", "ble", "serial")
"""The kinds :func:`make_transport` knows."""


class TransportError(RuntimeError):
    """A transport could not open or deliver commands.

    ``transport`` names the transport (``"ble"``, ``"serial"``, ``"virtual"``)
    and ``reason`` says what went wrong, so callers can react without parsing
    text.
    """

    def __init__(self, transport: str, reason: str) -> None:
        super().__init__(f"{transport} transport: {reason}")
        self.transport = transport
        self.reason = reason

    def __reduce__(self) -> tuple[Any, ...]:
        return (type(self), (self.transport, self.reason))


class WireLog:
    """A record of every write a host makes to the vest (``--wire-log FILE``): one JSON line per write.

    ``{"t": seconds, "transport": "ble", "protocol": "json", "payload": "<hex>", "text": "..."}``
    (``text`` only for JSON writes: the payload as text). ``t`` is the transport's own
    send time where it has one (a virtual transport: its clock, the flight's simulated
    time), else seconds since the log was opened (``time.perf_counter``). Each line is
    flushed as it is written, so a crash loses nothing already written. An existing
    file is refused unless ``force`` (a recording is never replaced silently).
    """

    def __init__(self, path: str | os.PathLike[str], *, force: bool = False) -> None:
        self.path = os.fspath(path)
        try:
            self._fh: IO[str] | None = open(self.path, "w" if force else "x", encoding="utf-8")  # noqa: SIM115
        except FileExistsError:
            raise ValueError(f"--wire-log: {self.path}: exists; give --force or another file") from None
        except OSError as err:
            raise ValueError(f"--wire-log: {self.path}: cannot write it ({err.strerror or err})") from None
        self._t0 = time.perf_counter()
        self._lock = threading.Lock()
        self.writes = 0
        """Lines written so far."""

    def write(self, transport: str, protocol: str, payload: bytes, t: float | None = None) -> None:
        """Record one write of ``payload`` (``protocol``: one of :data:`WIRE_PROTOCOLS`)."""
        rec: dict[str, Any] = {
            "t": round(time.perf_counter() - self._t0 if t is None else float(t), 9),
            "transport": transport, "protocol": protocol, "payload": bytes(payload).hex(),
        }
        if protocol == "json":
            rec["text"] = bytes(payload).decode("utf-8", "backslashreplace")
        line = json.dumps(rec) + "\n"
        with self._lock:
            if self._fh is None:
                return
            self._fh.write(line)
            self._fh.flush()
            self.writes += 1

    def close(self) -> None:
        """Close the file (idempotent)."""
        with self._lock:
            fh, self._fh = self._fh, None
        if fh is not None:
            fh.close()

    def __repr__(self) -> str:
        return f"WireLog({self.path!r}, writes={self.writes})"


class Transport(ABC):
    """Delivers vest commands; a context manager that opens and closes itself.

    ``send`` must never block a control loop for long: a radio or serial line
    that is slow queues inside the transport. Failures raise
    :class:`TransportError`. ``wire_log``: a :class:`WireLog` that every write the
    transport makes is recorded in (``None``: no record).
    """

    name: str = "transport"
    wire_log: WireLog | None = None

    def _log_write(self, protocol: str, payload: bytes, t: float | None = None) -> None:
        """Record one write in :attr:`wire_log`, if any (every transport calls this per write)."""
        log = self.wire_log
        if log is not None:
            log.write(self.name, protocol, payload, t)

    @abstractmethod
    def open(self) -> None:
        """Connect (idempotent: opening an open transport does nothing)."""

    @abstractmethod
    def send(self, commands: Sequence[BleCommand]) -> object:
        """Deliver ``commands`` in order (raise :class:`TransportError` on failure)."""

    @abstractmethod
    def close(self) -> None:
        """Disconnect (idempotent)."""

    @property
    @abstractmethod
    def is_open(self) -> bool:
        """Whether :meth:`send` may be called."""

    def __enter__(self) -> Transport:
        self.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def make_transport(kind: str = "virtual", **options: Any) -> Transport:
    """Build a transport by name: ``"virtual"``, ``"ble"`` or ``"serial"``.

    ``options`` go to the transport's constructor (for ``"virtual"`` a
    ``layout=`` option builds the emulator from that layout). An unknown kind
    raises ``ValueError`` listing the known ones; so does a missing or unknown
    option (e.g. ``"serial"`` without ``port=``).
    """
    if kind not in TRANSPORT_KINDS:
        known = ", ".join(repr(k) for k in TRANSPORT_KINDS)
        raise ValueError(f"unknown transport kind {kind!r}; known: {known}")
    cls: type[Transport]
    if kind == "virtual":
        from aerohaptix.vest.transports.virtual import VirtualTransport, VirtualVest

        layout = options.pop("layout", None)
        if layout is not None:
            if options.get("vest") is not None:
                raise ValueError("make_transport: give either layout= or vest=, not both")
            options["vest"] = VirtualVest.from_layout(layout)
        cls = VirtualTransport
    elif kind == "ble":
        from aerohaptix.vest.transports.ble import BleTransport

        cls = BleTransport
    else:
        from aerohaptix.vest.transports.serial import SerialTransport

        cls = SerialTransport
    try:
        return cls(**options)
    except TypeError as err:  # a missing or unknown option is bad input, not a crash
        raise ValueError(f"make_transport({kind!r}): {err}") from None
