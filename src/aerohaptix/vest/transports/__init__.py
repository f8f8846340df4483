"""Transports: how commands reach the vest (Bluetooth LE, serial, or the emulator).

``BleTransport`` and ``SerialTransport`` are imported on first use, so this
package imports where ``bleak`` or ``pyserial`` is missing.
"""

from __future__ import annotations

from typing import Any

from aerohaptix.vest.transports.base import (
    TRANSPORT_KINDS,
    Transport,
    TransportError,
    WireLog,
    make_transport,
)
from aerohaptix.vest.transports.virtual import (
    BLE_LATENCY_S,
    HOP_PROCESSING_S,
    CommandReport,
    EmulatorReport,
    UnitEvent,
    UnitState,
    VirtualTransport,
    VirtualVest,
    wire_symbol,
)

__all__ = [
    "BLE_LATENCY_S",
    "HOP_PROCESSING_S",
    "TRANSPORT_KINDS",
    "BleTransport",
    "CommandReport",
    "EmulatorReport",
    "SerialTransport",
    "Transport",
    "TransportError",
    "UnitEvent",
    "UnitState",
    "VirtualTransport",
    "VirtualVest",
    "WireLog",
    "make_transport",
    "wire_symbol",
]


def __getattr__(name: str) -> Any:
    if name == "BleTransport":
        from aerohaptix.vest.transports.ble import BleTransport

        return BleTransport
    if name == "SerialTransport":
        from aerohaptix.vest.transports.serial import SerialTransport

        return SerialTransport
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
