"""The virtual vest against the spec's five unit rules, its timing and its transport."""

from __future__ import annotations

import random

import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from aerohaptix.protocol import (
    BYTE_TIME_S,
    BleCommand,
    ChainCommand,
    ProtocolError,
    _trusted_ble,
    decode_ble_json_write,
    encode_ble,
    encode_ble_json,
    encode_chain,
    firmware_profile,
)
from aerohaptix.vest.layout import builtin_layout
from aerohaptix.vest.transports import (
    HOP_PROCESSING_S,
    TransportError,
    UnitState,
    VirtualTransport,
    VirtualVest,
    make_transport,
    wire_symbol,
)
from aerohaptix.vest.transports.virtual import _act_time

B = BYTE_TIME_S
P = HOP_PROCESSING_S


def _parity(b: int) -> int:
    return bin(b).count("1") & 1


# --------------------------------------------------------------------------- reference model


class _RefUnit:
    def __init__(self) -> None:
        self.running, self.duty, self.freq, self.armed = False, 0, 0, False

    def state(self) -> UnitState:
        return UnitState(self.running, self.duty, self.freq, self.armed)


def _reference(n, data, t0, fault, clears=True):
    """The spec's 5 rules, one byte at a time through the whole chain.

    ``clears``: rule 2 clears a pending start (the units since ed6a47d) or keeps it
    (the study's units, receive_main.c at 84488ab lines 182-186).

    ``fault(hop, ordinal, symbol) -> symbol | None`` decides what reaches unit
    ``hop`` (``ordinal``: how many bytes reached that hop before). Returns the
    units and the events (address, time, kind, state) in processing order.
    """
    units = [_RefUnit() for _ in range(n)]
    seen = [0] * n
    events = []
    for i, byte in enumerate(data):
        sym = byte | (_parity(byte) << 8)
        for k in range(n):
            sym = fault(k, seen[k], sym)
            seen[k] += 1
            if sym is None:
                break
            b, par = sym & 0xFF, sym >> 8
            if par != _parity(b):  # rule 1
                break
            t = t0 + (i + 1) * B + k * (B + P) + P
            u = units[k]
            if b & 0x80:
                if u.armed:  # rule 5
                    u.running, u.duty, u.freq, u.armed = True, (b >> 3) & 15, b & 7, False
                    events.append((k, t, "run", u.state()))
                    break
                # rule 4: sent on unchanged
            else:
                addr = (b >> 1) & 0x3F
                if addr:  # rule 2
                    if u.armed and clears:
                        u.armed = False
                        events.append((k, t, "clear", u.state()))
                    b = (b & 0x81) | ((addr - 1) << 1)
                else:  # rule 3
                    if b & 1:
                        u.armed = True
                        events.append((k, t, "arm", u.state()))
                    else:
                        u.running, u.duty, u.armed = False, 0, False
                        events.append((k, t, "stop", u.state()))
                    break
            sym = b | (_parity(b) << 8)
    return units, events


def _fault_fn(seed: int, rate: float):
    """Deterministic faults keyed by (hop, ordinal): parity flips, losses, silent corruption."""

    def fault(hop, ordinal, sym):
        r = random.Random(f"{seed}:{hop}:{ordinal}")
        x = r.random()
        if x < rate:
            return sym ^ 0x100  # wrong parity
        if x < 2 * rate:
            return None  # lost
        if x < 2.5 * rate:  # two bits flipped: parity still right, content wrong
            b = (sym & 0xFF) ^ (3 << r.randrange(7))
            return b | (_parity(b) << 8)
        return sym

    return fault


def _emulator_corrupt(fault):
    seen: dict[int, int] = {}

    def corrupt(chain, hop, sym):
        k = seen.get(hop, 0)
        seen[hop] = k + 1
        return fault(hop, k, sym)

    return corrupt


@settings(max_examples=150, deadline=None)
@given(
    n=st.integers(1, 8),
    data=st.lists(st.integers(0, 255), max_size=60),
    seed=st.integers(0, 10**6),
    rate=st.sampled_from([0.0, 0.05, 0.2]),
    t0=st.floats(0, 10),
    firmware=st.sampled_from(["v1", "v1-json"]),
)
def test_emulator_matches_reference_on_random_streams(n, data, seed, rate, t0, firmware):
    fault = _fault_fn(seed, rate)
    clears = firmware_profile(firmware).address_clears_pending
    ref_units, ref_events = _reference(n, data, t0, fault, clears)
    vest = VirtualVest({2: n}, corrupt=_emulator_corrupt(fault), firmware=firmware)
    report = vest.receive_chain(2, bytes(data), t0)
    assert [vest.unit(2, k) for k in range(n)] == [u.state() for u in ref_units]
    got = sorted((e.address, e.time, e.kind, e.state) for e in report.events)
    want = sorted(ref_events)
    assert len(got) == len(want)
    for g, w in zip(got, want, strict=True):
        assert g[0] == w[0] and g[2:] == w[2:]
        assert g[1] == pytest.approx(w[1], abs=1e-12)
    # every event of a unit happens in input order
    for k in range(n):
        times = [e.time for e in report.events if e.address == k]
        assert times == sorted(times)


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(1, 6),
    data=st.lists(st.integers(0, 255), max_size=40),
    cuts=st.lists(st.integers(0, 40), max_size=4),
    seed=st.integers(0, 10**6),
)
def test_stream_split_across_calls_gives_the_same_states(n, data, cuts, seed):
    fault = _fault_fn(seed, 0.1)
    ref_units, _ = _reference(n, data, 0.0, fault)
    vest = VirtualVest({0: n}, corrupt=_emulator_corrupt(fault))
    bounds = sorted({0, len(data), *[min(c, len(data)) for c in cuts]})
    for j, (a, b) in enumerate(zip(bounds, bounds[1:], strict=False)):
        vest.receive_chain(0, bytes(data[a:b]), j * 1e-4)  # overlapping in time
    assert [vest.unit(0, k) for k in range(n)] == [u.state() for u in ref_units]


_commands = st.lists(
    st.builds(
        BleCommand,
        chain=st.integers(0, 3),
        address=st.integers(0, 9),
        start=st.booleans(),
        duty=st.integers(0, 15),
        freq=st.integers(0, 7),
    ),
    max_size=30,
)


@settings(max_examples=80, deadline=None)
@given(
    batches=st.lists(st.tuples(_commands, st.floats(0, 0.003)), max_size=5),
    per_write=st.integers(1, 20),
    stray=st.booleans(),
)
def test_fast_path_agrees_with_byte_level_engine(batches, per_write, stray):
    fast = VirtualVest({0: 8, 1: 3, 3: 6})
    slow = VirtualVest({0: 8, 1: 3, 3: 6}, byte_level=True)
    t = 0.0
    if stray:  # leaves unit 2 of chain 0 armed: the fast vest must fall back to bytes
        for v in (fast, slow):
            v.receive_chain(0, encode_chain([ChainCommand(2, True, 1, 1)])[:1], 0.0)
        assert fast.unit(0, 2).armed
    for cmds, dt in batches:
        t += dt  # gaps shorter than a chain's traffic: line queues matter
        for frame in encode_ble(cmds, per_write):
            rf, rs = fast.receive_ble(frame, t), slow.receive_ble(frame, t)
            assert len(rf.commands) == len(rs.commands)
            for cf, cs in zip(rf.commands, rs.commands, strict=True):
                assert cf.command == cs.command and cf.sent_at == cs.sent_at
                assert [(e.address, e.kind, e.state) for e in cf.events] == [
                    (e.address, e.kind, e.state) for e in cs.events
                ]
                for ef, es in zip(cf.events, cs.events, strict=True):
                    assert ef.time == pytest.approx(es.time, abs=1e-12)
    assert fast.snapshot() == slow.snapshot()


# --------------------------------------------------------------------------- rules and consequences


def test_lost_data_byte_leaves_unit_armed_until_next_address_byte():
    drop_data = {"done": False}

    def corrupt(chain, hop, sym):
        if hop == 3 and sym & 0x80 and not drop_data["done"]:
            drop_data["done"] = True
            return sym ^ 0x100  # parity error on the data byte reaching unit 3
        return sym

    vest = VirtualVest({0: 6}, corrupt=corrupt)
    vest.receive_ble(encode_ble([BleCommand(0, 3, True, 9, 4)])[0], 0.0)
    assert vest.unit(0, 3) == UnitState(False, 0, 0, True)
    # a command for unit 1 never reaches unit 3: still armed
    vest.receive_ble(encode_ble([BleCommand(0, 1, True, 5, 1)])[0], 0.1)
    assert vest.unit(0, 3).armed and vest.unit(0, 1).running
    # an address byte for unit 5 passes unit 3 and clears it
    r = vest.receive_ble(encode_ble([BleCommand(0, 5, False)])[0], 0.2)
    assert not vest.unit(0, 3).armed and not vest.unit(0, 3).running
    assert [(e.address, e.kind) for e in r.events] == [(3, "clear"), (5, "stop")]


def test_stop_is_immediate_and_clears_pending_start():
    vest = VirtualVest({0: 2})
    vest.receive_chain(0, bytes([0x01]), 0.0)  # start for unit 0, no data byte
    assert vest.unit(0, 0).armed
    vest.receive_chain(0, bytes([0x00]), 0.0)
    assert vest.unit(0, 0) == UnitState(False, 0, 0, False)


def test_data_byte_without_start_passes_the_whole_chain():
    vest = VirtualVest({0: 4})
    r = vest.receive_chain(0, bytes([0x80 | (7 << 3) | 3]), 0.0)
    assert r.events == [] and not any(s.running for s in vest.snapshot().values())


def test_ble_frame_rules():
    vest = VirtualVest({0: 4})
    frame = encode_ble([BleCommand(0, 1, True, 3, 2)])[0]
    r = vest.receive_ble(frame[:-1], 0.0)
    assert r.rejected and "multiple of 3" in r.rejected and r.commands == ()
    assert not vest.unit(0, 1).running
    r = vest.receive_ble(frame, 0.0)
    assert r.rejected is None and len(r.commands) == 1  # the 19 0xFF pad slots are skipped
    assert vest.unit(0, 1) == UnitState(True, 3, 2, False)
    # fields are masked as the firmware does: byte 2 top bits and byte 1 bit 1 ignored
    vest.receive_ble(bytes([0x02 | 0x00, 0x80 | 0x01, 0x80]), 0.0)
    assert not vest.unit(0, 1).running
    assert vest.receive_ble(b"", 0.0).commands == ()


def test_the_control_unit_writes_chains_one_after_another():
    # every published control unit bit-bangs the chains with EspSoftwareSerial (interrupts off,
    # write() returns when the bytes are out): chain 1's command waits for chain 0's two bytes
    vest = VirtualVest({0: 5, 1: 5})
    cmds = [BleCommand(0, 4, True, 1, 0), BleCommand(1, 4, True, 1, 0), BleCommand(0, 4, False)]
    r = vest.receive_ble(encode_ble(cmds)[0], 1.0)
    a, b, c = (x.applied_at for x in r.commands)
    assert b - a == pytest.approx(2 * B, abs=1e-12)
    assert [x.sent_at - 1.0 for x in r.commands] == pytest.approx([0.0, 2 * B, 4 * B], abs=1e-12)
    assert c - 1.0 == pytest.approx(4 * B + 5 * (B + P), abs=1e-12)
    # a later write while the control unit is still writing waits for it, whatever the chain
    r2 = vest.receive_ble(encode_ble([BleCommand(1, 0, False)])[0], 1.0 + B)
    assert r2.commands[0].sent_at == pytest.approx(1.0 + 5 * B)


def test_parallel_chains_when_the_profile_says_so():
    from dataclasses import replace

    vest = VirtualVest({0: 5, 1: 5}, firmware=replace(firmware_profile("v1"), sequential_chains=False))
    cmds = [BleCommand(0, 4, True, 1, 0), BleCommand(1, 4, True, 1, 0), BleCommand(0, 4, False)]
    r = vest.receive_ble(encode_ble(cmds)[0], 1.0)
    a, b, c = (x.applied_at for x in r.commands)
    assert a == pytest.approx(b, abs=1e-12)  # two lines, same time
    assert r.commands[2].sent_at == pytest.approx(1.0 + 2 * B)


def test_twentieth_unit_latency_matches_the_paper():
    vest = VirtualVest({0: 20})
    stop = vest.receive_ble(encode_ble([BleCommand(0, 19, False)])[0], 0.0).commands[0]
    start = vest.receive_ble(encode_ble([BleCommand(0, 19, True, 5, 2)])[0], 1.0).commands[0]
    assert stop.applied_at == pytest.approx(2.5e-3, rel=0.10)
    assert start.applied_at - 1.0 == pytest.approx(2.5e-3, rel=0.10)
    hop = [
        vest.receive_ble(encode_ble([BleCommand(0, k, False)])[0], 2.0 + k).commands[0].applied_at
        - (2.0 + k)
        for k in (10, 11)
    ]
    assert hop[1] - hop[0] == pytest.approx(125e-6, rel=0.01)


def test_time_may_not_go_backwards():
    vest = VirtualVest({0: 1})
    vest.receive_chain(0, b"\x00", 1.0)
    with pytest.raises(ValueError, match="backwards"):
        vest.receive_chain(0, b"\x00", 0.5)


def test_seeded_random_faults_are_reproducible_and_near_their_rate():
    data = encode_chain([ChainCommand(0, True, 3, 3)]) * 500

    def run(seed):
        v = VirtualVest({0: 1}, parity_error_rate=0.1, loss_rate=0.1, seed=seed)
        r = v.receive_chain(0, data, 0.0)
        return r.dropped_bytes, [(e.kind, e.time) for e in r.events]

    assert run(5) == run(5)
    assert run(5) != run(6)
    dropped, _ = run(5)
    assert 0.14 * len(data) < dropped < 0.26 * len(data)


def test_from_layout_counts_startup_units_and_firmware():
    layout = builtin_layout()
    vest = VirtualVest.from_layout(layout)
    want: dict[int, int] = {}
    for a in layout.actuators:
        want[a.chain] = max(want.get(a.chain, 0), a.address + 1)
    for s in layout.startup:
        want[s.chain] = max(want.get(s.chain, 0), s.address + 1)
    assert vest.chains == want
    assert vest.firmware.name == layout.firmware


def test_bad_construction_is_rejected():
    with pytest.raises(ValueError, match="chain"):
        VirtualVest({16: 3})
    with pytest.raises(ValueError, match="units on chain 0"):
        VirtualVest({0: 65})
    with pytest.raises(ValueError, match="loss_rate"):
        VirtualVest(4, loss_rate=1.5)
    with pytest.raises(ValueError, match="chain 7 has no units"):
        VirtualVest({0: 1}).unit(7, 0)


def test_wire_symbol():
    assert wire_symbol(0x03) == 0x03  # two ones: parity 0
    assert wire_symbol(0x01) == 0x101
    assert wire_symbol(0x01, parity_ok=False) == 0x01


# --------------------------------------------------------------------------- transport


def test_virtual_transport_ble_timing_and_report():
    now = [0.0]
    tr = VirtualTransport(VirtualVest({0: 4, 1: 4}), clock=lambda: now[0], per_write=2)
    with pytest.raises(TransportError) as info:
        tr.send([BleCommand(0, 1, False)])
    assert info.value.transport == "virtual" and info.value.reason == "not open"
    with tr:
        cmds = [BleCommand(0, 3, True, 4, 1), BleCommand(1, 0, True, 2, 2), BleCommand(0, 0, False)]
        r = tr.send(cmds)
        assert tr.last_report is r and len(r.commands) == 3
        lat = r.latencies()
        assert lat[0] == pytest.approx(0.014 + B + 4 * (B + P))
        assert lat[2] == pytest.approx(2 * 0.014 + (B + P))  # second write, serialised
        assert tr.vest.unit(0, 3) == UnitState(True, 4, 1, False)
    assert not tr.is_open


def test_virtual_transport_chain_mode():
    tr = VirtualTransport(VirtualVest({0: 3}), mode="chain", clock=lambda: 2.0)
    tr.open()
    r = tr.send([BleCommand(0, 2, True, 7, 7)])
    assert r.latencies()[0] == pytest.approx(B + 3 * (B + P))
    with pytest.raises(ValueError, match="mode"):
        VirtualTransport(mode="usb")


def test_make_transport():
    t = make_transport("virtual", layout=builtin_layout())
    assert isinstance(t, VirtualTransport) and 5 in t.vest.chains
    with pytest.raises(ValueError, match="'virtual', 'ble', 'serial'"):
        make_transport("carrier-pigeon")


# --------------------------------------------------------------------------- transport fast path


class _FramedVest(VirtualVest):
    """A VirtualVest that records every BLE write: the transport must hand it real frames."""

    def __init__(self, *args, **kw):
        super().__init__(*args, **kw)
        self.frames: list[bytes] = []

    def receive_ble(self, frame, t=None):
        self.frames.append(bytes(frame))
        return super().receive_ble(frame, t)


_sends = st.lists(
    st.tuples(_commands, st.floats(0, 0.05), st.one_of(st.none(), st.floats(0, 0.05))), max_size=6
)


@settings(max_examples=80, deadline=None)
@given(
    sends=_sends,
    per_write=st.integers(1, 20),
    latency=st.sampled_from([0.0, 0.002, 0.014]),
    interval=st.sampled_from([None, 0.0, 0.001]),
    stray=st.booleans(),
)
def test_transport_fast_path_agrees_with_encoded_frames(sends, per_write, latency, interval, stray):
    units = {0: 8, 1: 3, 3: 6}  # chain 2 has no units; addresses up to 9 run past some chains' ends
    clock = [0.0]

    def transport(vest):
        tr = VirtualTransport(vest, per_write=per_write, ble_latency_s=latency,
                              ble_write_interval_s=interval, clock=lambda: clock[0])
        tr.open()
        return tr

    fast = transport(VirtualVest(units))  # valid commands: no frames encoded
    framed = transport(_FramedVest(units))  # encode_ble + receive_ble (closed form per command)
    slow = transport(_FramedVest(units, byte_level=True))  # encode_ble + the byte engine
    if stray:  # unit 2 of chain 0 left armed: its chain's commands go through the byte engine
        for tr in (fast, framed, slow):
            tr.vest.receive_chain(0, bytes([(2 << 1) | 1]), 0.0)
    for cmds, dt, later in sends:
        clock[0] += dt  # often shorter than a write's traffic: radio and line queues matter
        if later is not None:  # raw input ahead of the radio: writes may not arrive before it
            for tr in (fast, framed, slow):
                tr.vest.receive_chain(2, b"", max(tr.vest.now, clock[0] + latency + later))
        n0 = len(framed.vest.frames)
        rf, re, rs = fast.send(cmds), framed.send(cmds), slow.send(cmds)
        assert framed.vest.frames[n0:] == encode_ble(cmds, per_write)  # a subclass gets frames
        assert rf == re  # the same report, bit for bit
        assert [c.command for c in rf.commands] == [c.command for c in rs.commands] == cmds
        for cf, cs in zip(rf.commands, rs.commands, strict=True):
            assert (cf.chain, cf.data, cf.received_at, cf.sent_at) == (
                cs.chain, cs.data, cs.received_at, cs.sent_at)
            assert [(e.chain, e.address, e.kind, e.state) for e in cf.events] == [
                (e.chain, e.address, e.kind, e.state) for e in cs.events
            ]
            for ef, es in zip(cf.events, cs.events, strict=True):
                assert ef.time == pytest.approx(es.time, abs=1e-12)
            if not stray:  # closed form throughout: exactly the hop-by-hop sum of _act_time
                assert [e.time for e in cf.events] == [
                    _act_time(cf.sent_at, int(e.kind == "run"), e.address, P) for e in cf.events
                ]
        assert rf.rejected is None and rf.dropped_bytes == 0
        assert rf.finished_at == max((e.time for e in rf.events), default=None)
        assert (rf.finished_at is None) == (rs.finished_at is None)
        assert fast.last_report is rf and fast.reports[-1] is rf
        assert fast.vest.now == framed.vest.now and fast._radio_free_at == framed._radio_free_at
        assert fast.vest.snapshot() == framed.vest.snapshot() == slow.vest.snapshot()
    assert fast.vest._line_busy == framed.vest._line_busy


def test_transport_fast_path_refuses_what_encoding_refuses():
    tr = VirtualTransport(VirtualVest({0: 4}), clock=lambda: 0.0)
    tr.open()
    with pytest.raises(ProtocolError, match=r"commands\[1\] must be a BleCommand"):
        tr.send([BleCommand(0, 1, True, 3, 3), ChainCommand(1, False)])
    assert not tr.vest.unit(0, 1).running  # nothing was delivered
    r = tr.send(c for c in [BleCommand(0, 1, True, 3, 3)])  # any iterable, as encode_ble takes
    assert len(r.commands) == 1 and tr.vest.unit(0, 1) == UnitState(True, 3, 3, False)
    assert tr.send([]).commands == ()
    tr.per_write = 0
    with pytest.raises(ProtocolError, match="per_write"):
        tr.send([BleCommand(0, 1, False)])


@pytest.mark.parametrize(
    "wire",
    [
        bytes([0x01, 0x42, 0x80 | (5 << 3) | 1]),  # the bytes say unit 2, duty 5, not the fields
        bytes([0x01, 0x41]),  # a short slot: the write is rejected
        bytes([0xFF, 0x41, 0x80]),  # a pad slot: skipped
    ],
)
def test_transport_fast_path_goes_by_the_slot_bytes(wire):
    odd = _trusted_ble(0, 1, True, 3, 3, wire)  # fields and bytes disagree (never built so)
    fast = VirtualTransport(VirtualVest({0: 4}), clock=lambda: 0.0)
    framed = VirtualTransport(_FramedVest({0: 4}), clock=lambda: 0.0)
    for tr in (fast, framed):
        tr.open()
    cmds = [BleCommand(0, 3, True, 2, 2), odd]
    assert fast.send(cmds) == framed.send(cmds)
    assert fast.vest.snapshot() == framed.vest.snapshot()


# --------------------------------------------------------------------------- JSON firmware


def test_virtual_vest_decodes_the_json_firmware() -> None:
    vest = VirtualVest({1: 10, 5: 13})
    rep = vest.receive_ble_json(b'{"addr": 37, "mode": 1, "duty": 15, "freq": 2, "wave": 0}', 0.0)
    assert rep.rejected is None
    assert vest.unit(1, 7) == UnitState(True, 15, 4, False)  # index 2 << 1 | 0
    vest.receive_ble_json(b'{"addr": 150, "mode": 1, "duty": 1, "freq": 3, "wave": 1}', 0.01)
    assert vest.unit(5, 0) == UnitState(True, 1, 7, False)
    vest.receive_ble_json(b'{"addr": 37, "mode": 0, "duty": 0, "freq": 2, "wave": 0}', 0.02)
    assert not vest.unit(1, 7).running
    # missing keys read as 0 (ArduinoJson): a start with duty 0, frequency 0
    part = vest.receive_ble_json(b'{"addr": 37, "mode": 1}', 0.03)
    assert part.rejected is None and vest.unit(1, 7) == UnitState(True, 0, 0, False)


def _study_vest(**kw) -> VirtualVest:
    return VirtualVest.from_layout(builtin_layout("aerohaptix-32"), **kw)


def test_json_firmware_turns_garbage_into_a_stop_to_id_0() -> None:
    # VibraForge 84488ab adafruit_esp32_ble_peripheral.ino: deserializeJson's error is ignored, every
    # field reads 0: mode 0 = stop, addr 0 = chain 0 unit 0 (the chain-0 power converter)
    vest = _study_vest()
    vest.receive_ble_json(b'{"addr": 0, "mode": 1, "duty": 1, "freq": 3, "wave": 1}', 0.0)
    assert vest.unit(0, 0).running
    slot_frame = encode_ble([BleCommand(5, 1, True, 8, 4)])[0]  # a slots write sent to the JSON firmware
    rep = vest.receive_ble_json(slot_frame, 0.1)
    assert not vest.unit(0, 0).running and not vest.unit(5, 1).running
    assert rep.commands[0].data == b"\x00" and rep.notes and "stop to id 0" in rep.notes[0]
    for junk in (b"hello", b"[1, 2]", b"5", b" ", b'{"addr": NaN}'):
        vest.receive_ble_json(b'{"addr": 0, "mode": 1, "duty": 1, "freq": 3, "wave": 1}', vest.now)
        vest.receive_ble_json(junk, vest.now)
        assert not vest.unit(0, 0).running, junk


def test_json_firmware_ignores_ids_of_256_and_more() -> None:
    vest = _study_vest()
    rep = vest.receive_ble_json(b'{"addr": 300, "mode": 1, "duty": 5, "freq": 2, "wave": 0}', 0.0)
    assert rep.commands == () and not vest.running() and "0..255" in rep.notes[0]
    rep = vest.receive_ble_json(b'{"addr": -1, "mode": 0}', 0.0)
    assert rep.commands == ()
    # 240..255 is chain 8, a UART the board never set up: nothing reaches a unit
    rep = vest.receive_ble_json(b'{"addr": 241, "mode": 1, "duty": 5, "freq": 2, "wave": 0}', 0.0)
    assert not vest.running() and all(not c.events for c in rep.commands)
    with pytest.raises(ProtocolError, match="256"):
        encode_ble_json([BleCommand(8, 16, True, 1, 0)])


def test_json_firmware_executes_at_most_7_objects_per_write() -> None:
    vest = _study_vest()
    ids = [151, 152, 153, 154, 155, 156, 157, 158, 159]
    payload = b"\n".join(b'{"addr": %d, "mode": 1, "duty": 3, "freq": 2, "wave": 0}' % i for i in ids)
    rep = vest.receive_ble_json(payload, 0.0)
    assert len(rep.commands) == 7
    assert sorted(a for (c, a) in vest.running()) == [1, 2, 3, 4, 5, 6, 7]  # 158, 159 dropped
    # empty pieces count towards the 7 and are skipped
    actions = decode_ble_json_write(b"\n".join([b""] * 6 + [b'{"addr": 31, "mode": 1}', b'{"addr": 32, "mode": 1}']))
    assert [a.command.address for a in actions] == [1]
    # a NUL ends the write (the firmware copies it into a String); text after the object is ignored
    assert decode_ble_json_write(b'{"addr": 31, "mode": 1}\x00\n{"addr": 32, "mode": 1}')[0].command.address == 1
    assert decode_ble_json_write(b'  {"addr": 33, "mode": 1, "duty": 2} trailing')[0].command.duty == 2


def test_json_firmware_does_not_mask_the_data_byte() -> None:
    # 128 + (duty << 3) + (freq << 1) + wave, as uint8_t: duty 16 overflows to 0x80 + ...
    vest = _study_vest()
    rep = vest.receive_ble_json(b'{"addr": 151, "mode": 1, "duty": 16, "freq": 0, "wave": 0}', 0.0)
    assert rep.commands[0].data == bytes((0x03, 0x00)) and rep.commands[0].command is None
    assert rep.notes
    # mode 2 is not a start: the one byte (address << 1) + 2 is written (an address byte for unit 2)
    assert decode_ble_json_write(b'{"addr": 151, "mode": 2}')[0].wire == bytes((0x04,))
    # floats are truncated, booleans are 0/1 (ArduinoJson as<int>)
    a = decode_ble_json_write(b'{"addr": 151.9, "mode": true, "duty": 3.7, "freq": 2, "wave": false}')[0]
    assert a.command == BleCommand(5, 1, True, 3, 4)


def test_json_batches_execute_as_single_writes_do() -> None:
    cmds = [BleCommand(5, 1, True, 3, 4), BleCommand(1, 2, False), BleCommand(4, 8, True, 15, 4)]
    one, batched = _study_vest(), _study_vest()
    for w in encode_ble_json(cmds):
        one.receive_ble_json(w, one.now)
    writes = encode_ble_json(cmds, per_write=7)
    assert len(writes) == 1 and writes[0].count(b"\n") == 3  # the stop twice
    batched.receive_ble_json(writes[0], 0.0)
    assert one.snapshot() == batched.snapshot()
    with pytest.raises(ProtocolError, match="per_write"):
        encode_ble_json(cmds, per_write=8)


def test_study_units_keep_a_pending_start_across_another_units_address_byte() -> None:
    # receive_main.c @ 84488ab: an address byte for a farther unit is forwarded, state kept; since
    # ed6a47d the units clear it. Lose unit 0's data byte, then start unit 2:
    def lose_first_data_byte_at_unit_0():
        seen = {"done": False}

        def corrupt(chain, hop, sym):
            if hop == 0 and sym & 0x80 and not seen["done"]:
                seen["done"] = True
                return None
            return sym
        return corrupt

    out = {}
    for fw in ("v1-json", "v1"):
        vest = VirtualVest({0: 4}, firmware=fw, corrupt=lose_first_data_byte_at_unit_0())
        vest.receive_chain(0, bytes((0x01, 0x80 | (5 << 3))), 0.0)  # start unit 0, data byte lost
        assert vest.unit(0, 0).armed
        vest.receive_chain(0, bytes(((2 << 1) | 1, 0x80 | (9 << 3) | 4)), 0.01)  # start unit 2
        out[fw] = (vest.unit(0, 0), vest.unit(0, 2))
    # study units: unit 0 stays armed, eats unit 2's data byte; unit 2 stays armed
    assert out["v1-json"][0].running and out["v1-json"][0].duty == 9 and out["v1-json"][1].armed
    # later units: unit 0 was cleared by the address byte; unit 2 runs
    assert not out["v1"][0].running and out["v1"][1].running and out["v1"][1].duty == 9


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.sampled_from([0, 1, 4, 5]), st.integers(0, 12), st.integers(0, 15),
                          st.integers(0, 7)), min_size=1, max_size=20))
def test_virtual_transport_json_and_slots_reach_the_same_state(cmds) -> None:
    commands = [BleCommand(g, a, d > 0, d, f if d else 0) for g, a, d, f in cmds]
    states = []
    for protocol in ("slots", "json"):
        vest = VirtualVest({0: 13, 1: 13, 4: 13, 5: 13})
        t = VirtualTransport(vest, protocol=protocol, clock=lambda: 0.0)
        t.open()
        rep = t.send(commands)
        assert rep.rejected is None
        states.append({k: (s.duty, s.freq) for k, s in vest.running().items()})
        if protocol == "json":  # one write per start, two per stop
            assert len(rep.commands) == sum(1 if c.start else 2 for c in commands)
    assert states[0] == states[1]


def test_virtual_transport_rejects_unknown_protocol() -> None:
    with pytest.raises(ValueError, match="protocol"):
        VirtualTransport(protocol="morse")


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(0.0, 5.0), st.floats(0.0, 3.0), st.integers(0, 3)), min_size=1, max_size=6))
@example([(5e-324, 0.0, 0)])  # found by hypothesis: seen / 2^20 underflowed to a base of 0
def test_a_transport_clock_never_runs_back_over_flights_faster_than_real_time(plan):
    """Wall gaps, unpaced flights of any length and sends in between: every reading is >= the last."""
    from aerohaptix.vest.transports.virtual import _Shifted

    tr = VirtualTransport(VirtualVest.from_layout(builtin_layout("ideal-32")))
    wall = [0.0]
    tr.clock = lambda: wall[0]  # still "on its own wall clock": a wall we can move by hand
    tr.open()
    readings = []
    for gap, length, sends in plan:
        wall[0] += gap
        readings.append(tr.clock())
        ft = [0.0]
        with tr.flight_clock(lambda ft=ft: ft[0]):
            base = tr.clock()
            assert base % 2**20 == 0 and base >= readings[-1]
            for k in range(sends + 1):
                ft[0] = length * k / (sends + 1)
                tr.send([BleCommand(0, 1, True, 8, 2)] if k % 2 == 0 else [BleCommand(0, 1, False)])
                readings.append(tr.clock())
            ft[0] = length
            readings.append(tr.clock())
        wall[0] += 0.001  # a little real time passes after the flight
        readings.append(tr.clock())
    assert readings == sorted(readings)
    assert tr.clock() >= readings[-1] and not isinstance(tr.clock.clock, _Shifted)  # one layer, not one a flight


_json_piece = st.one_of(
    st.binary(max_size=40).filter(lambda b: b"\n" not in b),
    st.builds(lambda a, m, d, f, w: f'{{"addr": {a}, "mode": {m}, "duty": {d}, "freq": {f}, "wave": {w}}}'.encode(),
              st.integers(-5, 300), st.integers(-1, 3), st.integers(-2, 20), st.integers(-1, 5), st.integers(-1, 2)),
)


@settings(max_examples=150, deadline=None)
@given(st.lists(_json_piece, max_size=10))
def test_json_control_unit_takes_any_write_as_the_firmware_does(pieces):
    """Any write: never an exception, at most 7 pieces executed, each piece's bytes as its fields say."""
    vest = _study_vest()
    payload = b"\n".join(pieces)
    rep = vest.receive_ble_json(payload, 0.0)
    actions = decode_ble_json_write(payload)
    assert len(actions) <= 7
    assert [c.data for c in rep.commands] == [a.wire for a in actions if a.wire]
    for a in actions:
        if a.command is not None:
            assert a.wire == a.command.to_chain().wire and 0 <= a.chain < 9
        if a.note is None:  # a plain command: in range, exactly the study's object
            assert a.command is not None
