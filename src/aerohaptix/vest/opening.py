"""One way to open the vest: every command (``vest *``, ``sim``, ``teleop fly``, ``study run``,
``bridge mavlink``, ``layout collect``) goes through :func:`open_vest`.

It picks the firmware profile the vest runs (the layout's, or the one ``--ble-protocol``
names), refuses a layout that profile's board cannot address, builds the transport that
speaks its protocol with its advertised name and service (a virtual vest emulating that
firmware by default), attaches the ``--wire-log`` record, and opens a
:class:`~aerohaptix.vest.Vest` whose host behaviour (keep-alive, start-up, order) is the
profile's. The choice of profile:

* ``ble_protocol`` not given, or the layout's own: the layout's profile;
* ``json`` on a slots layout: ``v1-json`` (the study's control unit);
* ``slots`` on a JSON layout: ``v1-toolkit`` (the lab's published slots control unit,
  which addresses chains 0..3 only, so the built-in ``aerohaptix-32`` on chains 0, 1, 4
  and 5 is refused);
* ``transport="serial"``: the units' profile with a slots control unit on USB (only the
  aerohaptix firmware reads its USB port: ``v1`` for a JSON layout).
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

from aerohaptix.protocol import (
    BLE_PROTOCOLS,
    FIRMWARE_V1,
    FIRMWARE_V1_JSON,
    FIRMWARE_V1_TOOLKIT,
    FirmwareProfile,
)
from aerohaptix.vest.layout import Layout, load_layout
from aerohaptix.vest.transports.base import TRANSPORT_KINDS, Transport, WireLog, make_transport

__all__ = ["open_vest", "select_profile", "vest_transport"]

_SERIAL_MODES = ("chain", "control-unit")


def select_profile(layout: Layout, ble_protocol: str | None = None, transport: str = "virtual") -> FirmwareProfile:
    """The firmware profile a vest of ``layout`` runs when driven over ``ble_protocol`` (see the module doc)."""
    own = layout.profile
    if transport == "serial":
        return own if own.ble_protocol == "slots" else FIRMWARE_V1
    if ble_protocol is None or ble_protocol == own.ble_protocol:
        return own
    if ble_protocol not in BLE_PROTOCOLS:
        raise ValueError(f"--ble-protocol: expected one of {', '.join(BLE_PROTOCOLS)}, got {ble_protocol!r}")
    return FIRMWARE_V1_JSON if ble_protocol == "json" else FIRMWARE_V1_TOOLKIT


def check_board(layout: Layout, profile: FirmwareProfile) -> None:
    """Refuse, in one line, a layout whose chains the profile's control unit cannot address."""
    units = [(a.chain, a.address) for a in layout.actuators] + [(c.chain, c.address) for c in layout.startup]
    over = sorted({c for c, _ in units if c >= profile.max_chains})
    if over:
        raise ValueError(
            f"layout {layout.name!r} uses chain{'s' if len(over) > 1 else ''} {', '.join(map(str, over))} "
            f"but firmware {profile.name} addresses chains 0..{profile.max_chains - 1} only ({profile.board})"
        )
    if profile.ble_protocol == "json":
        far = sorted({(c, a) for c, a in units if a >= 30 or c * 30 + a >= 256})
        if far:
            raise ValueError(f"layout {layout.name!r}: chain {far[0][0]} address {far[0][1]} has no JSON id "
                             f"(id = 30 chain + address < 256) on firmware {profile.name}")


def vest_transport(
    kind: str,
    layout: Layout,
    profile: FirmwareProfile,
    *,
    port: str | None = None,
    ble_name: str | None = None,
    ble_address: str | None = None,
    serial_mode: str = "chain",
    chain: int = 0,
    clock: Callable[[], float] | None = None,
    json_per_write: int = 1,
    mode: str = "ble",
) -> Transport:
    """The transport of ``kind`` speaking ``profile``'s protocol (errors name the option)."""
    if kind not in TRANSPORT_KINDS:
        raise ValueError(f"--transport: expected one of {', '.join(TRANSPORT_KINDS)}, got {kind!r}")
    if serial_mode not in _SERIAL_MODES:
        raise ValueError(f"--serial-mode: expected one of {', '.join(_SERIAL_MODES)}, got {serial_mode!r}")
    if kind == "virtual":
        from aerohaptix.vest.transports.virtual import VirtualTransport, VirtualVest

        emu = VirtualVest.from_layout(layout, firmware=profile)
        opts: dict[str, Any] = {"protocol": profile.ble_protocol, "json_per_write": json_per_write, "mode": mode}
        if clock is not None:
            opts["clock"] = clock
        return VirtualTransport(emu, **opts)
    if kind == "ble":
        options: dict[str, Any] = {
            "protocol": profile.ble_protocol, "name": ble_name or profile.ble_name,
            "service_uuid": profile.ble_service_uuid, "json_per_write": json_per_write,
        }
        if profile.changes_only:
            options["keep_on"] = [(c.chain, c.address) for c in layout.startup]
        if ble_address:
            options["address"] = ble_address
        return make_transport("ble", **options)
    if not port:
        raise ValueError("--port: --transport serial needs --port (e.g. /dev/ttyUSB0)")
    return make_transport("serial", port=port, mode=serial_mode, chain=chain)


def open_vest(
    layout: Layout | str | os.PathLike[str],
    transport: str = "virtual",
    *,
    ble_protocol: str | None = None,
    port: str | None = None,
    ble_name: str | None = None,
    ble_address: str | None = None,
    serial_mode: str = "chain",
    chain: int = 0,
    clock: Callable[[], float] | None = None,
    wire_log: str | os.PathLike[str] | WireLog | None = None,
    json_batch: int = 1,
    mode: str = "ble",
    open: bool = True,
    **vest_options: Any,
) -> Any:
    """Open the vest of ``layout`` over ``transport`` ("virtual", "ble" or "serial"), checked.

    ``ble_protocol`` (json or slots) selects the firmware profile (:func:`select_profile`);
    a layout its board cannot address raises ``ValueError`` (one line). ``wire_log``: a
    file (or :class:`~aerohaptix.vest.transports.WireLog`) that records every write;
    ``json_batch`` (1..7): JSON objects per write (1, as the study flew; only the JSON
    firmware batches). ``clock`` and ``mode`` ("ble" or "chain") are the virtual
    transport's. ``vest_options`` go to :class:`~aerohaptix.vest.Vest` (``frequency``,
    ``keepalive_hz``, ...; the profile's defaults otherwise). Returns the
    :class:`~aerohaptix.vest.Vest`, opened unless ``open=False``.
    """
    from aerohaptix.vest.vest import Vest

    lay = layout if isinstance(layout, Layout) else load_layout(layout)
    profile = select_profile(lay, ble_protocol, transport)
    check_board(lay, profile)
    if type(json_batch) is not int or not 1 <= json_batch <= 7:
        raise ValueError(f"--json-batch: expected 1..7 objects per write, got {json_batch!r}")
    if json_batch > 1 and profile.ble_protocol != "json":
        raise ValueError(f"--json-batch: only the JSON firmware batches; firmware {profile.name} reads slots")
    tr = vest_transport(transport, lay, profile, port=port, ble_name=ble_name, ble_address=ble_address,
                        serial_mode=serial_mode, chain=chain, clock=clock, json_per_write=json_batch, mode=mode)
    log = None
    if wire_log is not None:
        log = wire_log if isinstance(wire_log, WireLog) else WireLog(wire_log)
        tr.wire_log = log
        tr._owns_wire_log = not isinstance(wire_log, WireLog)  # closed with the vest
    try:
        vest = Vest(lay, tr, firmware=profile, **vest_options)
        if open:
            vest.open()
    except BaseException:
        if log is not None and not isinstance(wire_log, WireLog):
            log.close()
        raise
    return vest
