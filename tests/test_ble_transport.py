"""BleTransport against a stand-in BLE client that decodes every write like the control unit."""

from __future__ import annotations

import asyncio
import logging
import sys
import threading
import time
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aerohaptix.protocol import (
    BLE_CHARACTERISTIC_UUID,
    BLE_FRAME_SIZE,
    BLE_SERVICE_UUID,
    BleCommand,
    ProtocolError,
    decode_ble,
    decode_ble_json,
)
from aerohaptix.vest.transports.base import TransportError
from aerohaptix.vest.transports.ble import BleDeviceRecord, BleTransport, scan_devices

ADDRESS = "AA:BB:CC:DD:EE:FF"


def _wait_until(pred, timeout: float = 5.0) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return True
        time.sleep(0.002)
    return pred()


class FakeControlUnit:
    """The far end of the link: decodes frames, keeps unit states, fails on request.

    ``protocol``: what its firmware reads, ``"slots"`` (3-byte slots) or ``"json"``
    (one JSON object per write, the study's firmware).
    """

    def __init__(self, protocol: str = "slots") -> None:
        self.protocol = protocol
        self.lock = threading.Lock()
        self.frames: list[tuple[int, bytes]] = []  # (connection number, frame)
        self.state: dict[tuple[int, int], BleCommand] = {}
        self.connections = 0
        self.connect_failures = 0
        self.fail_writes = 0
        self.gate = threading.Event()
        self.gate.set()
        self.write_started = threading.Event()
        self.targets: list[object] = []
        self.client: FakeClient | None = None

    def factory(self, target, disconnected_callback):
        self.targets.append(target)
        self.client = FakeClient(self, disconnected_callback)
        return self.client

    def drop(self, *, reset: bool = True) -> None:
        """Lose the link from the device side (optionally the unit also resets)."""
        client = self.client
        assert client is not None
        client.connected = False
        if reset:
            with self.lock:
                self.state.clear()
        client.callback(client)

    def decode(self, frame: bytes) -> list[BleCommand]:
        if self.protocol == "json":
            return [decode_ble_json(frame)]
        return decode_ble(frame)

    def commands(self, connection: int | None = None) -> list[BleCommand]:
        with self.lock:
            return [
                c for n, f in self.frames if connection is None or n == connection for c in self.decode(f)
            ]

    def running(self) -> dict[tuple[int, int], tuple[int, int]]:
        with self.lock:
            return {k: (c.duty, c.freq) for k, c in self.state.items() if c.start}


class FakeClient:
    """The subset of bleak.BleakClient that BleTransport uses."""

    def __init__(self, unit: FakeControlUnit, callback) -> None:
        self.unit = unit
        self.callback = callback
        self.connected = False

    @property
    def is_connected(self) -> bool:
        return self.connected

    async def connect(self) -> None:
        with self.unit.lock:
            if self.unit.connect_failures > 0:
                self.unit.connect_failures -= 1
                raise OSError("connection refused by fake device")
            self.unit.connections += 1
        self.connected = True

    async def disconnect(self) -> None:
        self.connected = False

    async def write_gatt_char(self, uuid, data, response=None) -> None:
        assert uuid == BLE_CHARACTERISTIC_UUID
        assert response is True, "the control unit only accepts write with response"
        self.unit.write_started.set()
        while not self.unit.gate.is_set():
            await asyncio.sleep(0.002)
        if not self.connected:
            raise OSError("not connected")
        with self.unit.lock:
            if self.unit.fail_writes > 0:
                self.unit.fail_writes -= 1
                raise OSError("ATT error: fake write failure")
            data = bytes(data)
            for c in self.unit.decode(data):
                self.unit.state[(c.chain, c.address)] = c
            self.unit.frames.append((self.unit.connections, data))


@pytest.fixture
def unit() -> FakeControlUnit:
    return FakeControlUnit()


def _transport(unit: FakeControlUnit, **kw) -> BleTransport:
    kw.setdefault("address", ADDRESS)
    kw.setdefault("backoff", (0.01, 0.04))
    kw.setdefault("close_timeout", 2.0)
    return BleTransport(client_factory=unit.factory, **kw)


def test_frames_are_60_bytes_with_at_most_per_write_commands(unit):
    cmds = [BleCommand(g, a, True, (a % 15) + 1, a % 8) for g in range(2) for a in range(13)]
    with _transport(unit, per_write=7) as t:
        t.send(cmds)
        assert t.flush(5.0)
        frames = [f for _, f in unit.frames]
        assert frames and all(len(f) == BLE_FRAME_SIZE for f in frames)
        for f in frames:
            n = len(decode_ble(f))
            assert 1 <= n <= 7
            assert f[3 * n :] == b"\xff" * (BLE_FRAME_SIZE - 3 * n)
        assert sorted(unit.commands(), key=lambda c: (c.chain, c.address)) == cmds
        assert t.stats.frames_written == len(frames) == 4
        assert t.stats.commands_written == len(cmds)
    assert unit.targets == [ADDRESS]


def test_default_per_write_is_ten(unit):
    with _transport(unit) as t:
        t.send([BleCommand(0, a, True, 5, 2) for a in range(25)])
        assert t.flush(5.0)
        assert [len(decode_ble(f)) for _, f in unit.frames] == [10, 10, 5]


def test_slow_link_coalesces_to_latest_per_unit(unit):
    with _transport(unit) as t:
        unit.gate.clear()
        unit.write_started.clear()
        t.send([BleCommand(0, 0, True, 1, 0)])
        assert unit.write_started.wait(5.0)  # the writer is stuck in this write
        last: dict[tuple[int, int], BleCommand] = {}
        for i in range(400):
            c = BleCommand(i % 3, i % 5, True, i % 16, i % 8)
            last[(c.chain, c.address)] = c
            t.send([c])
        assert t.stats.pending <= len(last) + 1  # no backlog: one entry per unit
        unit.gate.set()
        assert t.flush(5.0)
        # the stuck frame, then one write of the latest command for each of 15 units
        assert len(unit.frames) == 1 + 2
        later = unit.commands()[1:]
        assert len(later) == len(last)
        assert {(c.chain, c.address): c for c in later} == last


def test_stops_go_before_starts(unit):
    with _transport(unit) as t:
        unit.gate.clear()
        unit.write_started.clear()
        t.send([BleCommand(1, 9, True, 3, 3)])
        assert unit.write_started.wait(5.0)
        t.send([BleCommand(0, a, True, 7, 1) for a in range(12)])
        t.send([BleCommand(1, 9, False)])
        unit.gate.set()
        assert t.flush(5.0)
        second = decode_ble(unit.frames[1][1])
        assert second[0] == BleCommand(1, 9, False)


def test_reconnect_with_backoff_restores_state(unit):
    with _transport(unit) as t:
        t.send([BleCommand(0, a, True, 10 + a, 2) for a in range(3)])
        assert t.flush(5.0)
        unit.connect_failures = 3
        unit.drop(reset=True)  # the control unit lost power: everything stopped
        assert _wait_until(lambda: not t.stats.connected or t.stats.reconnects)
        t.send([BleCommand(0, 1, True, 4, 6), BleCommand(0, 2, False)])
        assert _wait_until(lambda: t.stats.reconnects == 1)
        assert t.flush(5.0)
        s = t.stats
        assert s.backoff_delays == (0.01, 0.02, 0.04, 0.04)
        assert s.connect_attempts == 1 + 4
        assert s.last_error is not None and "refused" in s.last_error
        restored = unit.commands(connection=2)
        assert {(c.chain, c.address): c for c in restored} == {
            (0, 0): BleCommand(0, 0, True, 10, 2),
            (0, 1): BleCommand(0, 1, True, 4, 6),
            (0, 2): BleCommand(0, 2, False),
        }
        assert unit.running() == {(0, 0): (10, 2), (0, 1): (4, 6)}


def test_write_error_reconnects_and_rewrites(unit):
    with _transport(unit) as t:
        unit.fail_writes = 1
        t.send([BleCommand(2, 5, True, 15, 7)])
        assert _wait_until(lambda: t.stats.reconnects == 1)
        assert t.flush(5.0)
        assert t.stats.write_errors == 1
        assert "fake write failure" in (t.stats.last_error or "")
        assert unit.running() == {(2, 5): (15, 7)}


def test_close_stops_everything_ever_started(unit):
    t = _transport(unit)
    t.open()
    t.send([BleCommand(0, a, True, 8, 3) for a in range(4)] + [BleCommand(3, 2, True, 1, 1)])
    t.send([BleCommand(0, 1, False)])
    assert t.flush(5.0)
    assert len(unit.running()) == 4
    t.close()
    assert unit.running() == {}
    stops = {(c.chain, c.address) for c in unit.commands() if not c.start}
    assert stops == {(0, 0), (0, 1), (0, 2), (0, 3), (3, 2)}
    assert not t.is_open
    with pytest.raises(TransportError):
        t.send([BleCommand(0, 0, True, 1, 1)])
    t.close()  # idempotent


def test_close_is_bounded_without_a_link(unit, caplog):
    t = _transport(unit, close_timeout=0.2)
    t.open()
    t.send([BleCommand(0, 0, True, 8, 3)])
    assert t.flush(5.0)
    unit.connect_failures = 10**6
    unit.drop(reset=False)
    start = time.monotonic()
    with caplog.at_level(logging.WARNING, logger="aerohaptix.vest.transports.ble"):
        with pytest.raises(TransportError, match=r"1 unit\(s\) not confirmed.*may still be running"):
            t.close()
    assert time.monotonic() - start < 10.0  # bounded, not stuck on the lost link
    assert not t.is_open
    assert t.stats.pending >= 1
    assert any("not confirmed" in r.getMessage() for r in caplog.records)
    t.close()  # a second close is harmless and quiet


def test_close_reconnects_at_once_to_deliver_the_stops(unit):
    # a long back-off would keep the link down past close_timeout: close must not wait for it
    t = _transport(unit, backoff=(30.0, 30.0), close_timeout=3.0)
    t.open()
    t.send([BleCommand(0, 3, True, 8, 3)])
    assert t.flush(5.0)
    unit.drop(reset=False)  # link lost, the unit keeps vibrating
    assert _wait_until(lambda: not t.stats.connected)
    t.close()
    assert unit.running() == {}
    assert unit.connections == 2


def test_vest_close_reports_stops_the_ble_link_could_not_deliver(unit):
    from aerohaptix.vest.layout import builtin_layout
    from aerohaptix.vest.vest import Vest, VestError

    layout = builtin_layout()
    vest = Vest(layout, _transport(unit, close_timeout=0.2), keepalive_hz=0,
                install_signal_handlers=False)
    vest.set([5] * len(layout))
    assert vest.transport.flush(5.0)
    unit.connect_failures = 10**6
    unit.drop(reset=False)
    with pytest.raises(VestError, match="may still be running"):
        vest.close()
    assert unit.running()  # truly still running: the error is not a false alarm


def test_without_reconnect_send_raises_after_loss(unit):
    with _transport(unit, reconnect=False) as t:
        t.send([BleCommand(0, 0, True, 8, 3)])
        assert t.flush(5.0)
        unit.drop(reset=False)

        def raises() -> bool:
            try:
                t.send([BleCommand(0, 0, False)])
            except TransportError as err:
                return err.transport == "ble" and "lost" in err.reason
            return False

        assert _wait_until(raises)
        assert unit.connections == 1


def test_scanner_finds_target_by_name_or_service(unit):
    calls = []

    async def scanner(*, name, service_uuid, timeout):
        calls.append((name, service_uuid, timeout))
        return SimpleNamespace(name=name, address="11:22:33:44:55:66")

    with BleTransport(
        name="MyVest", client_factory=unit.factory, scanner=scanner, scan_timeout=1.5
    ) as t:
        t.send([BleCommand(0, 0, True, 2, 2)])
        assert t.flush(5.0)
    assert calls == [("MyVest", BLE_SERVICE_UUID, 1.5)]
    assert unit.targets[0].address == "11:22:33:44:55:66"


def test_open_reports_missing_device_and_refused_connect(unit):
    async def nothing(**_):
        return None

    t = BleTransport(name="Nobody", client_factory=unit.factory, scanner=nothing, scan_timeout=0.1)
    with pytest.raises(TransportError) as err:
        t.open()
    assert "'Nobody'" in err.value.reason and err.value.transport == "ble"
    assert not t.is_open

    unit.connect_failures = 1
    t2 = _transport(unit)
    with pytest.raises(TransportError, match="refused"):
        t2.open()
    assert not t2.is_open
    t2.open()  # the device is back: the same transport opens
    t2.send([BleCommand(0, 0, True, 3, 3)])
    assert t2.flush(5.0)
    t2.close()
    assert unit.running() == {}


def test_send_validates_commands(unit):
    with _transport(unit) as t:
        with pytest.raises(ProtocolError, match=r"commands\[1\]"):
            t.send([BleCommand(0, 0, True, 1, 1), (0, 1, True)])
    with pytest.raises(TransportError, match="not open"):
        _transport(unit).send([BleCommand(0, 0, True, 1, 1)])


@pytest.mark.parametrize(
    "kw",
    [
        {"per_write": 0},
        {"per_write": 21},
        {"backoff": (2.0, 1.0)},
        {"backoff": (0.0, 1.0)},
        {"scan_timeout": 0},
        {"name": None, "address": None, "service_uuid": None},
    ],
    ids=["per_write0", "per_write21", "backoff-order", "backoff-zero", "scan0", "no-target"],
)
def test_bad_options_raise_value_error(kw):
    with pytest.raises(ValueError):
        BleTransport(**kw)


def test_imports_and_fails_cleanly_without_bleak(monkeypatch):
    monkeypatch.setitem(sys.modules, "bleak", None)
    with pytest.raises(TransportError, match="bleak is not installed"):
        BleTransport().open()
    with pytest.raises(TransportError, match="bleak is not installed"):
        scan_devices(0.1)


def test_scan_devices_filters_and_sorts():
    def dev(addr, name):
        return SimpleNamespace(address=addr, name=name)

    def adv(name, rssi, uuids=()):
        return SimpleNamespace(local_name=name, rssi=rssi, service_uuids=list(uuids))

    found = {
        "01": (dev("01", None), adv(None, -80, [BLE_SERVICE_UUID.upper()])),
        "02": (dev("02", "QT Py ESP32-S3"), adv("QT Py ESP32-S3", -40)),
        "03": (dev("03", "Headphones"), adv("Headphones", -30)),
    }

    async def discover(timeout):
        assert timeout == 2.0
        return found

    everything = scan_devices(2.0, discover=discover)
    assert [r.address for r in everything] == ["03", "02", "01"]
    assert everything[1] == BleDeviceRecord("QT Py ESP32-S3", "02", -40)
    vests = scan_devices(2.0, name="QT Py ESP32-S3", service_uuid=BLE_SERVICE_UUID, discover=discover)
    assert [r.address for r in vests] == ["02", "01"]
    name, address, rssi = vests[0]
    assert (name, address, rssi) == ("QT Py ESP32-S3", "02", -40)


def test_scan_devices_turns_backend_failure_into_transport_error():
    async def broken(timeout):
        raise FileNotFoundError(2, "No such file or directory")

    with pytest.raises(TransportError) as err:
        scan_devices(1.0, discover=broken)
    assert "Bluetooth adapter or backend" in err.value.reason
    assert isinstance(err.value.__cause__, FileNotFoundError)


def test_scan_devices_works_inside_a_running_loop():
    async def discover(timeout):
        return {}

    async def main():
        return scan_devices(0.5, discover=discover)

    assert asyncio.run(main()) == []


_cmd = st.builds(
    BleCommand,
    chain=st.integers(0, 2),
    address=st.integers(0, 6),
    start=st.booleans(),
    duty=st.just(0),
    freq=st.just(0),
).map(lambda c: BleCommand(c.chain, c.address, c.start, 9 if c.start else 0, 3 if c.start else 0))


@settings(max_examples=15, deadline=None)
@given(st.lists(st.lists(_cmd, min_size=1, max_size=6), min_size=1, max_size=40))
def test_property_latest_state_wins_and_backlog_is_bounded(batches):
    unit = FakeControlUnit()
    with _transport(unit) as t:
        unit.gate.clear()
        unit.write_started.clear()
        t.send([BleCommand(5, 0, True, 1, 1)])
        assert unit.write_started.wait(5.0)
        last: dict[tuple[int, int], BleCommand] = {(5, 0): BleCommand(5, 0, True, 1, 1)}
        for b in batches:
            t.send(b)
            for c in b:
                last[(c.chain, c.address)] = c
        unit.gate.set()
        assert t.flush(5.0)
        later = unit.commands()[1:]
        assert len(later) <= len(last)
        with unit.lock:
            assert unit.state == last


@pytest.mark.hardware
def test_real_radio_scan_lists_devices():
    records = scan_devices(5.0)
    assert all(isinstance(r, BleDeviceRecord) for r in records)


def test_vest_over_ble_sets_and_stops_everything_on_close(unit):
    from aerohaptix.vest.layout import builtin_layout
    from aerohaptix.vest.vest import Vest

    layout = builtin_layout()
    levels = [(i % 4) * 5 for i in range(len(layout))]
    with Vest(layout, _transport(unit), keepalive_hz=0) as vest:
        vest.set(levels)
        assert vest.transport.flush(5.0)
        want = {(a.chain, a.address): lv for a, lv in zip(layout.actuators, levels, strict=True) if lv}
        want.update({(c.chain, c.address): c.duty for c in layout.startup})
        assert {k: d for k, (d, _) in unit.running().items()} == want
    assert unit.running() == {}
    assert all(len(f) == BLE_FRAME_SIZE for _, f in unit.frames)


# --------------------------------------------------------------------------- the JSON firmware


def test_json_protocol_one_object_per_write_and_stops_twice():
    unit = FakeControlUnit("json")
    t = _transport(unit, protocol="json")
    assert t.device_name == "FEATHER_ESP32" and BleTransport(protocol="slots").device_name == "QT Py ESP32-S3"
    with t:
        t.send([BleCommand(1, 7, True, 15, 4), BleCommand(5, 12, True, 3, 4)])
        assert t.flush(5.0)
        assert unit.running() == {(1, 7): (15, 4), (5, 12): (3, 4)}
        t.send([BleCommand(1, 7, False)])
        assert t.flush(5.0)
    writes = [f for _, f in unit.frames]
    assert writes[:2] == [b'{"addr": 37, "mode": 1, "duty": 15, "freq": 2, "wave": 0}',
                          b'{"addr": 162, "mode": 1, "duty": 3, "freq": 2, "wave": 0}']
    stop37 = b'{"addr": 37, "mode": 0, "duty": 0, "freq": 2, "wave": 0}'
    assert writes[2:4] == [stop37, stop37]
    assert unit.running() == {}  # close stopped 162 too (twice)
    assert writes.count(b'{"addr": 162, "mode": 0, "duty": 0, "freq": 2, "wave": 0}') == 2


def test_json_protocol_refuses_addresses_it_cannot_express():
    unit = FakeControlUnit("json")
    with _transport(unit, protocol="json") as t, pytest.raises(ProtocolError, match="< 30"):
        t.send([BleCommand(0, 31, True, 1, 2)])
    with pytest.raises(ValueError, match="protocol"):
        BleTransport(protocol="morse")


def test_vest_over_json_ble_switches_converters_on_as_the_study_did():
    from aerohaptix.vest.layout import builtin_layout
    from aerohaptix.vest.vest import Vest

    unit = FakeControlUnit("json")
    layout = builtin_layout()
    assert layout.profile.ble_protocol == "json"
    with Vest(layout, _transport(unit, protocol=layout.profile.ble_protocol), keepalive_hz=0,
              frequency=4, install_signal_handlers=False) as vest:
        vest.set({159: 15, 125: 15})
        assert vest.transport.flush(5.0)
        on = {k: d for k, (d, _) in unit.running().items()}
        assert on == {(5, 9): 15, (4, 5): 15, (0, 0): 1, (1, 0): 1, (4, 0): 1, (5, 0): 1}
    writes = [f for _, f in unit.frames]
    for gid in (0, 30, 120, 150):  # the four power converters, as the study's host started them
        assert f'{{"addr": {gid}, "mode": 1, "duty": 1, "freq": 3, "wave": 1}}'.encode() in writes
    assert b'{"addr": 159, "mode": 1, "duty": 15, "freq": 2, "wave": 0}' in writes
    assert unit.running() == {}


def test_acknowledged_commands_are_reported_for_what_the_person_feels():
    unit = FakeControlUnit()
    with _transport(unit) as t:
        before = time.perf_counter()
        t.send([BleCommand(0, 3, True, 9, 2), BleCommand(1, 4, False)])
        assert t.flush(5.0)
        got = t.take_delivered()
        assert sorted((c.chain, c.address, c.start) for _, c in got) == [(0, 3, True), (1, 4, False)]
        assert all(before <= ts <= time.perf_counter() for ts, _ in got)
        assert t.take_delivered() == []  # each acknowledgement is reported once


def test_a_live_flight_on_the_bluetooth_vest_logs_what_the_control_unit_acknowledged(tmp_path):
    from aerohaptix.loop import read_log
    from aerohaptix.sim.scene import Obstacle, Scene, Tunnel
    from aerohaptix.sim.world import SimWorld
    from aerohaptix.teleop.inputs import ScriptedInput
    from aerohaptix.teleop.loop import TeleopLoop
    from aerohaptix.vest import Vest

    unit = FakeControlUnit()
    scene = Scene(Tunnel("forward", length=30.0), (Obstacle(0, "cube", (6.0, 0.0, 0.0), (0.5, 0.5, 0.5)),))
    vest = Vest("ideal-32", _transport(unit), keepalive_hz=0.0, install_signal_handlers=False)
    with vest:
        res = TeleopLoop(SimWorld(scene), ScriptedInput.constant(4.0), vest=vest, condition="VSC",
                         log=tmp_path / "f.parquet", frame_rate=200.0).run(max_frames=300)
    log = read_log(tmp_path / "f.parquet")
    assert log.meta["felt_timing"] == "acknowledged"
    felt = res.log[[f"felt_{k:02d}" for k in range(32)]].to_numpy()
    sent = res.log[[f"level_{k:02d}" for k in range(32)]].to_numpy()
    assert sent.max() > 0 and felt.max() > 0
    first_sent = int(np.argmax(sent.max(axis=1) > 0))
    first_felt = int(np.argmax(felt.max(axis=1) > 0))
    assert first_felt > first_sent  # felt only once the control unit has acknowledged the write


class _EmulatedJsonClient(FakeClient):
    """A stand-in radio whose far end is the emulated study control unit (VirtualVest.receive_ble_json)."""

    def __init__(self, unit, callback, emu) -> None:
        super().__init__(unit, callback)
        self.emu = emu

    async def write_gatt_char(self, uuid, data, response=None) -> None:
        assert response is True
        self.emu.receive_ble_json(bytes(data), self.emu.now)


def test_the_wire_log_of_a_bluetooth_vest_is_the_virtual_vests(tmp_path):
    """--wire-log records each BLE write as written; the bytes equal the virtual vest's for the same frames."""
    import json

    from aerohaptix.vest.layout import builtin_layout
    from aerohaptix.vest.opening import open_vest
    from aerohaptix.vest.transports.virtual import VirtualVest

    layout = builtin_layout()
    frames = [{151: 3, 31: 9}, {151: 4, 31: 9}, {31: 9}, {}, {125: 15}]
    logs = {}
    for kind in ("virtual", "ble"):
        path = tmp_path / f"{kind}.jsonl"
        vest = open_vest(layout, kind, wire_log=path, install_signal_handlers=False, open=False,
                         **({"clock": lambda: 0.0} if kind == "virtual" else {}))
        if kind == "ble":  # the real BleTransport, its radio replaced by the emulated control unit
            emu = VirtualVest.from_layout(layout)
            unit = FakeControlUnit("json")
            vest.transport._client_factory = lambda target, cb, unit=unit, emu=emu: _EmulatedJsonClient(unit, cb, emu)
            vest.transport.address = ADDRESS
        with vest:
            for lv in frames:
                vest.set(lv, freq=4)
                if kind == "ble":
                    assert vest.transport.flush(5.0)
        logs[kind] = [json.loads(line) for line in path.read_text().splitlines()]
        if kind == "ble":
            assert {k for k in emu.running()} == {(0, 0), (1, 0), (4, 0), (5, 0)}  # converters left on
    assert [w["payload"] for w in logs["ble"]] == [w["payload"] for w in logs["virtual"]]
    assert {w["transport"] for w in logs["ble"]} == {"ble"} and {w["protocol"] for w in logs["ble"]} == {"json"}
    ts = [w["t"] for w in logs["ble"]]
    assert ts == sorted(ts)
