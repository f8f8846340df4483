"""The transport contract: how a :class:`~aerohaptix.vest.Vest` reaches the hardware.

A transport takes ready-made :class:`~aerohaptix.protocol.BleCommand` values and
delivers them (Bluetooth LE to the control unit, a USB serial adapter, or the
in-process emulator). It does no diffing and keeps no vest state: that is the
:class:`~aerohaptix.vest.Vest`'s job. Optional back-ends (``bleak``, ``pyserial``)
are imported only inside the branch of :func:`make_transport` that needs them, so
this package imports where they are missing.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from types import TracebackType
from typing import Any

from aerohaptix.protocol import BleCommand

__all__ = ["TRANSPORT_KINDS", "Transport", "TransportError", "make_transport"]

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


class Transport(ABC):
    """Delivers vest commands; a context manager that opens and closes itself.

    ``send`` must never block a control loop for long: a radio or serial line
    that is slow queues inside the transport. Failures raise
    :class:`TransportError`.
    """

    name: str = "transport"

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
