"""Vest layouts, the vest and its transports.

:class:`Layout` says which actuator sits where; :class:`Vest` turns per-actuator
levels into the fewest wire commands and guarantees every motor stops; the
transports (:mod:`aerohaptix.vest.transports`) deliver them over Bluetooth LE,
a serial line, or to the :class:`VirtualVest` emulator.
"""

from __future__ import annotations

from typing import Any

from aerohaptix.vest.layout import (
    BUILTIN_LAYOUTS,
    DIRECTION_TOLERANCE,
    LAYOUT_FORMAT,
    LAYOUT_VERSION,
    Actuator,
    Layout,
    LayoutError,
    angles_from_direction,
    builtin_layout,
    direction_from_angles,
    layout_to_json,
    load_layout,
    save_layout,
)
from aerohaptix.vest.opening import open_vest
from aerohaptix.vest.transports import (
    BLE_LATENCY_S,
    HOP_PROCESSING_S,
    TRANSPORT_KINDS,
    CommandReport,
    EmulatorReport,
    Transport,
    TransportError,
    UnitEvent,
    UnitState,
    VirtualTransport,
    VirtualVest,
    WireLog,
    make_transport,
    wire_symbol,
)
from aerohaptix.vest.vest import ORDERS, LevelError, Vest, VestError, order_commands

__all__ = [
    "BLE_LATENCY_S",
    "BUILTIN_LAYOUTS",
    "DIRECTION_TOLERANCE",
    "HOP_PROCESSING_S",
    "LAYOUT_FORMAT",
    "LAYOUT_VERSION",
    "ORDERS",
    "TRANSPORT_KINDS",
    "Actuator",
    "BleTransport",
    "CommandReport",
    "EmulatorReport",
    "Layout",
    "LayoutError",
    "LevelError",
    "SerialTransport",
    "Transport",
    "TransportError",
    "UnitEvent",
    "UnitState",
    "Vest",
    "VestError",
    "VirtualTransport",
    "VirtualVest",
    "WireLog",
    "angles_from_direction",
    "builtin_layout",
    "direction_from_angles",
    "layout_to_json",
    "load_layout",
    "make_transport",
    "open_vest",
    "order_commands",
    "save_layout",
    "wire_symbol",
]


def __getattr__(name: str) -> Any:
    if name in ("BleTransport", "SerialTransport"):
        from aerohaptix.vest import transports

        return getattr(transports, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
