"""SerialTransport over a real pty pair with the emulator (PtyVirtualVest) on the far end."""

from __future__ import annotations

import math
import os
import termios

import numpy as np
import pytest

from aerohaptix.protocol import BLE_FRAME_SIZE, BleCommand, ProtocolError
from aerohaptix.vest.layout import Layout, builtin_layout
from aerohaptix.vest.transports.base import TransportError, make_transport
from aerohaptix.vest.transports.pty_bridge import PtyVirtualVest
from aerohaptix.vest.transports.serial import SerialChainError, SerialTransport
from aerohaptix.vest.transports.virtual import VirtualVest


def _running(bridge: PtyVirtualVest) -> dict[tuple[int, int], tuple[int, int]]:
    assert bridge.drain(3.0)
    return {k: (s.duty, s.freq) for k, s in bridge.vest.running().items()}


def test_chain_mode_starts_and_stops_units_through_a_tty():
    with PtyVirtualVest(VirtualVest({2: 20}), mode="chain", chain=2) as bridge:
        with SerialTransport(bridge.port, chain=2) as t:
            t.send([BleCommand(2, a, True, (a % 15) + 1, a % 8) for a in range(20)])
            assert _running(bridge) == {(2, a): ((a % 15) + 1, a % 8) for a in range(20)}
            t.send([BleCommand(2, a, False) for a in range(0, 20, 2)] + [BleCommand(2, 3, True, 9, 1)])
            want = {(2, a): ((a % 15) + 1, a % 8) for a in range(1, 20, 2)}
            want[(2, 3)] = (9, 1)
            assert _running(bridge) == want
            assert bridge.vest.unit(2, 4).running is False
            # a start is 2 bytes, a stop 1 byte: 20*2 + 10*1 + 2
            assert t.bytes_written == 52
        assert bridge.errors == []


def test_port_settings_are_8e1_for_a_chain_and_8n1_for_a_control_unit():
    for mode, parity in (("chain", "E"), ("control-unit", "N")):
        with SerialTransport("loop://", mode=mode) as t:
            s = t.serial_settings
            assert (s["baudrate"], s["bytesize"], s["parity"], s["stopbits"]) == (115200, 8, parity, 1)
    with SerialTransport("loop://", mode="control-unit", parity="E", baudrate=921600) as t:
        assert (t.serial_settings["parity"], t.serial_settings["baudrate"]) == ("E", 921600)


def test_the_tty_itself_is_set_to_115200_8_bits():
    # (a Linux pty drops PARENB, so parity is checked through pyserial above)
    with PtyVirtualVest(mode="chain") as bridge, SerialTransport(bridge.port):
        fd = os.open(bridge.port, os.O_RDWR | os.O_NOCTTY)
        try:
            _, _, cflag, _, ispeed, ospeed, _ = termios.tcgetattr(fd)
        finally:
            os.close(fd)
        assert cflag & termios.CSIZE == termios.CS8
        assert not cflag & termios.CSTOPB
        assert ispeed == ospeed == termios.B115200


def test_chain_mode_refuses_other_chains_and_writes_nothing():
    with PtyVirtualVest(VirtualVest({0: 4, 1: 4}), mode="chain", chain=0) as bridge:
        with SerialTransport(bridge.port, chain=0) as t:
            with pytest.raises(SerialChainError) as err:
                t.send([BleCommand(0, 1, True, 5, 5), BleCommand(1, 2, True, 5, 5)])
            assert isinstance(err.value, ValueError) and isinstance(err.value, TransportError)
            assert "chain 1" in err.value.reason and "address 2" in err.value.reason
            assert err.value.transport == "serial"
            assert t.bytes_written == 0
            assert _running(bridge) == {}
            assert bridge.bytes_received == 0


def test_chain_mode_still_sends_its_own_stops_from_a_refused_batch():
    with PtyVirtualVest(VirtualVest({0: 4, 1: 4}), mode="chain", chain=0) as bridge:
        with SerialTransport(bridge.port, chain=0) as t:
            t.send([BleCommand(0, 1, True, 5, 5), BleCommand(0, 3, True, 6, 6)])
            assert _running(bridge) == {(0, 1): (5, 5), (0, 3): (6, 6)}
            with pytest.raises(SerialChainError, match="chain 1"):
                t.send([BleCommand(0, 1, False), BleCommand(0, 2, True, 9, 1), BleCommand(1, 1, False)])
            assert _running(bridge) == {(0, 3): (6, 6)}
            assert t.bytes_written == 4 + 1


def test_control_unit_mode_writes_60_byte_frames_for_every_chain():
    with PtyVirtualVest(VirtualVest(20, chains=range(4)), mode="control-unit") as bridge:
        with SerialTransport(bridge.port, mode="control-unit", per_write=7) as t:
            cmds = [BleCommand(g, a, True, 3 + g, a % 8) for g in range(4) for a in range(0, 20, 3)]
            t.send(cmds)
            assert _running(bridge) == {(c.chain, c.address): (c.duty, c.freq) for c in cmds}
            # back-to-back frames may reach the control unit as one batch (as on USB)
            assert 1 <= bridge.frames_received <= math.ceil(len(cmds) / 7)
            assert t.bytes_written == bridge.bytes_received == math.ceil(len(cmds) / 7) * BLE_FRAME_SIZE
        # closing stopped everything this transport started
        assert _running(bridge) == {}
        assert bridge.errors == []


def test_close_stops_everything_ever_started():
    with PtyVirtualVest(mode="chain", chain=0) as bridge:
        t = SerialTransport(bridge.port)
        t.open()
        t.send([BleCommand(0, a, True, 15, 2) for a in range(6)])
        t.send([BleCommand(0, 2, False)])
        assert len(_running(bridge)) == 5
        t.close()
        assert _running(bridge) == {}
        assert not t.is_open
        t.close()  # idempotent
        with pytest.raises(TransportError, match="not open"):
            t.send([BleCommand(0, 0, True, 1, 1)])


def test_make_transport_builds_a_serial_transport():
    with PtyVirtualVest(mode="control-unit") as bridge:
        t = make_transport("serial", port=bridge.port, mode="control-unit")
        assert isinstance(t, SerialTransport)
        with t:
            t.send([BleCommand(5, 1, True, 8, 4)])
            assert _running(bridge) == {(5, 1): (8, 4)}


def test_missing_port_is_a_transport_error():
    t = SerialTransport("/dev/aerohaptix-does-not-exist")
    with pytest.raises(TransportError) as err:
        t.open()
    assert err.value.transport == "serial"
    assert "/dev/aerohaptix-does-not-exist" in err.value.reason
    assert not t.is_open


def test_blocked_output_times_out_as_transport_error():
    master, slave = os.openpty()  # nobody reads the master: the pty buffer fills up
    try:
        t = SerialTransport(os.ttyname(slave), write_timeout=0.05)
        t.open()
        with pytest.raises(TransportError, match="timed out"):
            for _ in range(2000):
                t.send([BleCommand(0, a, True, 15, 7) for a in range(60)])
        # the stops cannot get out either: close says so (and still closes the port)
        with pytest.raises(TransportError, match="60 unit.*may still be running"):
            t.close()
        assert not t.is_open
        t.close()
    finally:
        os.close(master)
        os.close(slave)


def test_send_validates_commands():
    with PtyVirtualVest() as bridge, SerialTransport(bridge.port) as t:
        with pytest.raises(ProtocolError, match=r"commands\[0\]"):
            t.send([(0, 1, True)])


@pytest.mark.parametrize(
    "kw",
    [
        {"mode": "usb"},
        {"chain": 16},
        {"mode": "control-unit", "chain": 2},
        {"baudrate": 0},
        {"per_write": 0},
        {"write_timeout": 0},
        {"parity": "X"},
    ],
    ids=["mode", "chain", "chain-in-cu-mode", "baud", "per_write", "timeout", "parity"],
)
def test_bad_options_raise_value_error(kw):
    with pytest.raises(ValueError):
        SerialTransport("/dev/null", **kw)


# --------------------------------------------------------------------------- a Vest over serial


def _one_chain_layout() -> Layout:
    acts = [
        {"id": i + 1, "chain": 0, "address": i + 1, "direction": [float(np.cos(i)), float(np.sin(i)), 0.0]}
        for i in range(6)
    ]
    return Layout.from_dict(
        {
            "format": "aerohaptix-layout",
            "version": 1,
            "name": "belt-6",
            "firmware": "v1",
            "id_mapping": {"per_chain": 30},
            "actuators": acts,
        }
    )


def test_vest_over_chain_serial_sets_and_stops():
    from aerohaptix.vest.vest import Vest

    layout = _one_chain_layout()
    with PtyVirtualVest(VirtualVest({0: 8}), mode="chain", chain=0) as bridge:
        with Vest(layout, SerialTransport(bridge.port, chain=0)) as vest:
            vest.set([0, 5, 0, 12, 0, 15])
            running = _running(bridge)
            assert {k: d for k, (d, _) in running.items()} == {(0, 2): 5, (0, 4): 12, (0, 6): 15}
            vest.set({4: 0, 1: 7})
            running = _running(bridge)
            assert {k: d for k, (d, _) in running.items()} == {(0, 1): 7, (0, 2): 5, (0, 6): 15}
        assert _running(bridge) == {}


def test_vest_over_control_unit_serial_reaches_every_chain():
    from aerohaptix.vest.vest import Vest

    layout = builtin_layout()
    with PtyVirtualVest(VirtualVest.from_layout(layout), mode="control-unit") as bridge:
        with Vest(layout, SerialTransport(bridge.port, mode="control-unit")) as vest:
            levels = np.zeros(len(layout), dtype=int)
            levels[::5] = 9
            vest.set(levels)
            running = _running(bridge)
            for a, lvl in zip(layout.actuators, levels, strict=True):
                assert ((a.chain, a.address) in running) == bool(lvl), a
                if lvl:
                    assert running[(a.chain, a.address)][0] == 9
        actuators = {(a.chain, a.address) for a in layout.actuators}
        assert not actuators & set(_running(bridge))


def test_make_transport_turns_missing_or_unknown_options_into_value_errors():
    with pytest.raises(ValueError, match=r"make_transport\('serial'\).*port"):
        make_transport("serial")
    with pytest.raises(ValueError, match=r"make_transport\('virtual'\).*bogus"):
        make_transport("virtual", bogus=1)
    with pytest.raises(ValueError, match="unknown transport kind 'pigeon'"):
        make_transport("pigeon")


def test_the_wire_log_records_every_serial_write(tmp_path):
    import json

    from aerohaptix.protocol import encode_ble, encode_chain
    from aerohaptix.vest.transports.base import WireLog

    for mode, proto in (("chain", "chain"), ("control-unit", "slots")):
        path = tmp_path / f"{mode}.jsonl"
        with PtyVirtualVest(VirtualVest({0: 20}), mode=mode, chain=0) as bridge:
            t = SerialTransport(bridge.port, mode=mode)
            t.wire_log = WireLog(path)
            with t:
                cmds = [BleCommand(0, 3, True, 8, 2)]
                t.send(cmds)
            t.wire_log.close()
        got = [json.loads(line) for line in path.read_text().splitlines()]
        want = encode_chain([c.to_chain() for c in cmds]) if mode == "chain" else encode_ble(cmds)[0]
        assert got[0]["protocol"] == proto and got[0]["transport"] == "serial"
        assert bytes.fromhex(got[0]["payload"]) == want and "text" not in got[0]
        assert len(got) >= 2  # close's stops are writes too
    with pytest.raises(ValueError, match="exists"):
        WireLog(path)
