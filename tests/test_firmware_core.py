"""The control-unit firmware core (firmware/control-unit/src/cu_core.c), compiled here and driven by ctypes.

The same C file the ESP32 build compiles. Checked: both BLE protocols (the
study's JSON as its firmware splits it, and the toolkit's 3-byte slots) and
their chain bytes, the board's chain bound, the receive queue and its refusals,
the boot sweep and the dead-man timer after a reset, stop-on-disconnect, the
serial batching, re-synchronisation and alignment across the buffer, that the
Python mirror (``cu_serial.parse_serial_batch``, ``VirtualVest(watchdog_s=...)``)
gives the same results on random inputs, and the core under a bounded fuzz
with AddressSanitizer and UndefinedBehaviorSanitizer.
"""

from __future__ import annotations

import json
import re
import subprocess

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from _cu_core import (
    EV_BOOT,
    EV_DISCONNECT,
    EV_PARTIAL,
    EV_REFUSED,
    EV_WATCHDOG,
    F_ADDR,
    F_DUTY,
    F_FREQ,
    F_MODE,
    F_WAVE,
    FW_DIR,
    PROTO_JSON,
    QUEUE_LEN,
    R_CHAIN,
    R_FIELD,
    R_LENGTH,
    R_NOT_JSON,
    R_QUEUE_FULL,
    R_TOO_LONG,
    R_TOO_MANY,
    WRITE_MAX,
    Core,
    build,
    build_fuzz,
    load,
    pack_event,
)
from aerohaptix.protocol import (
    BLE_CHARACTERISTIC_UUID,
    BLE_DEFAULT_NAME,
    BLE_JSON_NAME,
    BLE_SERVICE_UUID,
    BleCommand,
    encode_ble,
    encode_ble_json,
)
from aerohaptix.vest.transports.cu_serial import parse_serial_batch
from aerohaptix.vest.transports.virtual import VirtualVest

SWEEP = bytes(a << 1 for a in range(64))  # a stop to every address 0..63
FEATHER_CHAINS = 8  # the study's Feather ESP32: 8 chain pins
QTPY_CHAINS = 4  # the QT Py ESP32-S3: 4 chain pins


@pytest.fixture(scope="module")
def lib(tmp_path_factory):
    return load(build(tmp_path_factory.mktemp("cu")))


def _chain_bytes(out):
    per: dict[int, bytes] = {}
    for chain, data in out:
        per[chain] = per.get(chain, b"") + data
    return per


def _sweeps(chains: int, times: int = 2) -> dict[int, bytes]:
    return {c: SWEEP * times for c in range(chains)}


def _json(**fields) -> bytes:
    return json.dumps(fields).encode()


def _start(gid: int, duty: int = 9, freq: int = 2, wave: int = 0) -> bytes:
    return _json(addr=gid, mode=1, duty=duty, freq=freq, wave=wave)


def _study_bytes(gid: int, mode: int, duty: int = 0, freq: int = 0, wave: int = 0) -> tuple[int, bytes]:
    """What adafruit_esp32_ble_peripheral.ino@84488ab writes for a valid command (lines 98-119)."""
    chain, unit = divmod(gid, 30)
    if mode == 1:
        return chain, bytes(((unit << 1) + 1, 128 + (duty << 3) + (freq << 1) + wave))
    return chain, bytes((unit << 1,))


# --------------------------------------------------------------------------- slots


def test_ble_write_becomes_the_authors_chain_bytes(lib):
    core = Core(lib)
    frame = encode_ble([BleCommand(1, 5, True, 9, 3), BleCommand(0, 2, False)])[0]
    assert len(frame) == 60
    assert core.ble(frame, 0) == 2
    assert core.take() == [(1, bytes([(5 << 1) | 1, 0x80 | (9 << 3) | 3])), (0, bytes([2 << 1]))]
    assert core.any_running()
    core.take_events()
    assert core.ble(frame[:59], 1) == -1  # not a multiple of 3: the whole write is refused
    assert core.take() == [] and core.stats.rejected == 1
    [ev] = core.take_events()
    assert (ev.code, ev.reason, ev.seq, ev.value) == (EV_REFUSED, R_LENGTH, 2, 59)


def test_commands_go_to_the_chains_one_after_another_in_write_order(lib):
    """No grouping or reordering per chain: the board bit-bangs each command before the next."""
    core = Core(lib, chains=QTPY_CHAINS)
    cmds = [BleCommand(3, 1, True, 4, 1), BleCommand(0, 0, False), BleCommand(3, 2, False),
            BleCommand(1, 7, True, 15, 0)]
    core.ble(encode_ble(cmds)[0], 0)
    assert core.take() == [(c.chain, c.to_chain().wire) for c in cmds]
    boot = 2 * 64 * QTPY_CHAINS
    assert core.stats.chain_bytes == boot + sum(len(c.to_chain().wire) for c in cmds)


def test_chain_5_on_a_4_chain_board_is_refused_and_the_rest_runs(lib):
    """The toolkit firmware indexes its 4-entry chain array with the 4-bit field; this core refuses."""
    core = Core(lib, chains=QTPY_CHAINS)
    core.take_events()
    frame = encode_ble([BleCommand(5, 3, True, 8, 2), BleCommand(0, 1, False), BleCommand(15, 0, False)])[0]
    assert core.ble(frame, 0) == 1
    assert core.take() == [(0, bytes([1 << 1]))]
    [ev] = core.take_events()
    assert (ev.code, ev.reason, ev.index, ev.value, ev.executed, ev.dropped) == (EV_PARTIAL, R_CHAIN, 0, 5, 1, 2)
    assert core.stats.refused_cmds == 2
    assert core.ble(encode_ble([BleCommand(4, 0, True, 3, 0)])[0], 1) == -1  # refused whole: nothing ran
    assert core.take() == [] and core.take_events()[0].code == EV_REFUSED


def test_heartbeat_writes_feed_the_timer_and_touch_no_unit(lib):
    """A write that carries no command (slots: FF FF FF; JSON: a newline) is a no-op for the authors'
    firmware too, so a host may send it to either; here it feeds the dead-man timer."""
    for protocol, beat in ((0, b"\xff\xff\xff"), (0, b""), (PROTO_JSON, b"\n"), (PROTO_JSON, b"")):
        core = Core(lib, protocol=protocol, watchdog_ms=1000, chains=FEATHER_CHAINS)
        start = encode_ble([BleCommand(1, 2, True, 5, 1)])[0] if protocol == 0 else _start(32)
        assert core.ble(start, 0) == 1
        core.take()
        for t in range(900, 5000, 900):
            assert core.ble(beat, t) == 0
            core.poll(t + 899)
        assert core.take() == [] and core.stats.watchdog_trips == 0 and core.any_running()


# --------------------------------------------------------------------------- JSON (the study's firmware)


def test_json_write_becomes_the_study_firmware_chain_bytes(lib):
    """The host's own encoder, as the study's host wrote: one object a write, stops twice."""
    core = Core(lib, protocol=PROTO_JSON, chains=FEATHER_CHAINS)
    writes = encode_ble_json([BleCommand(1, 5, True, 9, 5), BleCommand(4, 0, True, 1, 7),
                              BleCommand(1, 5, False)])
    assert len(writes) == 4
    for w in writes:
        assert core.ble(w, 0) == 1
    expected = []
    for w in writes:
        obj = json.loads(w)
        expected.append(_study_bytes(obj["addr"], obj["mode"], obj["duty"], obj["freq"], obj["wave"]))
    assert core.take() == expected
    assert [c for c, _ in expected] == [1, 4, 1, 1]
    assert core.take_events() == []


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cmds=st.lists(st.tuples(st.integers(0, 239), st.integers(0, 1), st.integers(0, 15), st.integers(0, 3),
                               st.integers(0, 1), st.permutations(range(5)), st.sampled_from(["", " ", "\t"]),
                               st.booleans()),
                     min_size=1, max_size=7))
def test_json_any_valid_batch_runs_as_the_study_firmware(lib, cmds):
    """Up to 7 objects a write, keys in any order, any spacing, unknown keys ignored: the study's bytes."""
    core = Core(lib, protocol=PROTO_JSON, chains=FEATHER_CHAINS)
    lines = []
    for gid, mode, duty, freq, wave, order, sp, extra in cmds:
        items = list(zip(("addr", "mode", "duty", "freq", "wave"), (gid, mode, duty, freq, wave), strict=True))
        items = [items[k] for k in order] + ([("note", {"x": [1, "a\\"]})] if extra else [])
        lines.append(sp + "{" + ("," + sp).join(f'"{k}"{sp}:{sp}{json.dumps(v)}' for k, v in items) + "}" + sp)
    payload = "\n".join(lines).encode()
    if len(payload) > WRITE_MAX:  # longer than a GATT attribute can be: refused, said so
        assert core.ble(payload, 0) == -1 and core.take() == []
        assert core.take_events()[0].reason == R_TOO_LONG
        return
    assert core.ble(payload, 0) == len(cmds)
    assert core.take() == [_study_bytes(g, m, d, f, w) for g, m, d, f, w, *_ in cmds]
    assert core.take_events() == []


def test_json_eight_objects_in_a_write_seven_executed_and_the_drop_reported(lib):
    core = Core(lib, protocol=PROTO_JSON, chains=FEATHER_CHAINS)
    core.take_events()
    write = b"\n".join(_start(g) for g in range(8))
    assert core.ble(write, 0) == 7
    assert [c for c, _ in core.take()] == [0] * 7
    [ev] = core.take_events()
    assert (ev.code, ev.reason, ev.index, ev.executed, ev.dropped, ev.value) == (EV_PARTIAL, R_TOO_MANY, 7, 7, 1, 1)
    assert core.stats.dropped_objects == 1
    # an empty segment counts among the 7, as splitJsons counts it; a trailing newline makes none
    assert core.ble(b"\n".join([_start(1), b"", *(_start(g) for g in range(2, 8))]) + b"\n", 1) == 6
    assert core.take_events()[0].dropped == 1
    assert core.ble(b"\n".join(_start(g) for g in range(7)) + b"\n", 2) == 7
    assert core.take_events() == []


@pytest.mark.parametrize("payload", [
    encode_ble([BleCommand(0, 3, True, 9, 2)])[0],  # a slot frame sent to the JSON firmware
    b"hello", b"{", b'{"addr": 1, "mode": 1', b"[1, 2]", b'{"addr": 1, "mode": 1}x',
    b'{"addr": 1 "mode": 1}', b"{}{}", b"\x00", b'{"addr": 1, "mode": 0}\x00junk',
])
def test_json_a_non_json_write_is_refused_not_a_stop_to_id_0(lib, payload):
    """The study firmware ignores the parse error and writes a stop to id 0 (a power converter)."""
    core = Core(lib, protocol=PROTO_JSON, chains=FEATHER_CHAINS, watchdog_ms=1000)
    core.take_events()
    assert core.ble(payload, 0) == -1
    assert core.take() == []
    [ev] = core.take_events()
    assert (ev.code, ev.reason, ev.executed) == (EV_REFUSED, R_NOT_JSON, 0)
    assert core.stats.rejected == 1 and core.stats.writes == 0


def test_json_a_bad_segment_does_not_take_the_others_down(lib):
    core = Core(lib, protocol=PROTO_JSON, chains=FEATHER_CHAINS)
    core.take_events()
    write = b"\n".join([b"garbage", _json(addr=31, mode=0, duty=0, freq=2, wave=0), _start(300)])
    assert core.ble(write, 0) == 1
    assert core.take() == [_study_bytes(31, 0)]  # the stop ran
    [ev] = core.take_events()
    assert (ev.code, ev.reason, ev.index, ev.executed, ev.dropped) == (EV_PARTIAL, R_NOT_JSON, 0, 1, 2)


@pytest.mark.parametrize(("obj", "field", "value"), [
    ({"addr": 256, "mode": 1}, F_ADDR, 256),  # the study firmware's addr < 256
    ({"addr": -1, "mode": 0}, F_ADDR, -1),
    ({"addr": 10**30, "mode": 0}, F_ADDR, 2**31 - 1),  # saturated in the report
    ({"addr": 3, "mode": 2}, F_MODE, 2),  # the study writes (3 << 1) + 2: a stop to unit 4
    ({"addr": 3, "mode": 1, "duty": 16, "freq": 2, "wave": 0}, F_DUTY, 16),  # unmasked: 0x100 -> 0x00
    ({"addr": 3, "mode": 1, "duty": 1, "freq": 4, "wave": 0}, F_FREQ, 4),
    ({"addr": 3, "mode": 1, "duty": 1, "freq": 2, "wave": 2}, F_WAVE, 2),
    ({"addr": 3, "mode": 1, "duty": 2.5}, F_DUTY, -(2**31)),
    ({"addr": 3, "mode": 1, "duty": "3"}, F_DUTY, -(2**31)),
    ({"addr": 3, "mode": True}, F_MODE, -(2**31)),
    ({"mode": 1, "duty": 3}, F_ADDR, -(2**31)),  # the study reads a missing addr as 0
    ({"addr": 3, "duty": 3}, F_MODE, -(2**31)),  # and a missing mode as a stop
])
def test_json_a_field_out_of_range_is_refused_naming_it(lib, obj, field, value):
    core = Core(lib, protocol=PROTO_JSON, chains=FEATHER_CHAINS)
    core.take_events()
    assert core.ble(json.dumps(obj).encode(), 0) == -1
    assert core.take() == []
    [ev] = core.take_events()
    assert (ev.code, ev.reason, ev.field, ev.value, ev.index) == (EV_REFUSED, R_FIELD, field, value, 0)


def test_json_a_stop_runs_whatever_its_data_fields_and_missing_ones_read_as_0(lib):
    core = Core(lib, protocol=PROTO_JSON, chains=FEATHER_CHAINS)
    assert core.ble(_json(addr=61, mode=0, duty=99, freq=-7, wave=5), 0) == 1  # a stop is never refused
    assert core.ble(_json(addr=62, mode=1), 1) == 1  # duty, freq, wave missing: 0, as the study reads them
    assert core.ble(b'{"addr": 5, "mode": 1, "addr": 63, "duty": 4}', 2) == 1  # a repeated key: the last
    assert core.take() == [_study_bytes(61, 0), _study_bytes(62, 1), _study_bytes(63, 1, 4)]


def test_json_ids_beyond_the_boards_chains_are_refused(lib):
    """id // 30 is the chain: 240..255 (chain 8) on the Feather's 8 chains; 120 (chain 4) on the QT Py's 4."""
    for chains, gid, chain in ((FEATHER_CHAINS, 240, 8), (FEATHER_CHAINS, 255, 8), (QTPY_CHAINS, 150, 5),
                               (QTPY_CHAINS, 120, 4)):
        core = Core(lib, protocol=PROTO_JSON, chains=chains)
        core.take_events()
        assert core.ble(_start(gid), 0) == -1 and core.take() == []
        [ev] = core.take_events()
        assert (ev.reason, ev.field, ev.value) == (R_CHAIN, F_ADDR, chain)
        assert core.ble(_start(chains * 30 - 1), 1) == 1  # the last id of the last chain runs


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(text=st.one_of(
    st.text(st.characters(codec="utf-8", exclude_characters="\n\x00"), max_size=40),
    st.recursive(st.none() | st.booleans() | st.integers(-300, 300) | st.floats(allow_nan=False)
                 | st.text(max_size=5),
                 lambda kids: st.lists(kids, max_size=3)
                 | st.dictionaries(st.sampled_from(["addr", "mode", "duty", "freq", "wave", "x"]), kids,
                                   max_size=6),
                 max_leaves=8).map(json.dumps),
))
def test_json_segments_are_accepted_exactly_when_python_reads_a_valid_command(lib, text):
    """Our parser against Python's json: a segment runs iff it is one object whose fields are valid."""
    core = Core(lib, protocol=PROTO_JSON, chains=FEATHER_CHAINS)
    core.take_events()
    payload = text.encode()
    done = core.ble(payload, 0)
    try:
        obj = json.loads(text)
    except ValueError:
        obj = None
    if not text.strip(" \t\r"):
        assert done == 0  # blank (JSON's whitespace only): nothing to do
        return
    ok = isinstance(obj, dict) and all(k in obj and type(obj[k]) is int for k in ("addr", "mode"))
    if ok:
        ok = 0 <= obj["addr"] < FEATHER_CHAINS * 30 and obj["mode"] in (0, 1)
    if ok and obj["mode"] == 1:
        limits = {"duty": 15, "freq": 3, "wave": 1}
        ok = all(type(obj.get(k, 0)) is int and 0 <= obj.get(k, 0) <= hi for k, hi in limits.items())
    if ok and obj["mode"] == 0:
        ok = all(type(obj.get(k, 0)) is int for k in ("duty", "freq", "wave"))
    if "NaN" in text or "Infinity" in text:
        ok = False  # Python reads these; JSON has no such numbers
    assert done == (1 if ok else -1), (text, obj)
    if ok:
        g = obj["addr"]
        assert core.take() == [_study_bytes(g, obj["mode"], obj.get("duty", 0), obj.get("freq", 0),
                                            obj.get("wave", 0))]


# --------------------------------------------------------------------------- the receive queue


def test_a_write_arriving_while_one_is_pending_waits_its_turn(lib):
    """The board's radio task hands writes over; the old glue dropped one that came while one was pending."""
    core = Core(lib, protocol=PROTO_JSON, chains=FEATHER_CHAINS)
    core.take_events()
    seqs = [core.receive(_start(g)) for g in (1, 2, 3)]
    assert seqs == [1, 2, 3] and core.take() == []  # nothing runs in the radio task
    core.poll(5)
    assert core.take() == [_study_bytes(g, 1, 9, 2) for g in (1, 2, 3)]
    assert core.stats.writes == 3 and core.take_events() == [] and core.locked == 0


def test_a_write_the_queue_cannot_keep_is_refused_with_an_event(lib):
    core = Core(lib, protocol=PROTO_JSON, chains=FEATHER_CHAINS)
    core.take_events()
    seqs = [core.receive(_start(g)) for g in range(QUEUE_LEN + 2)]
    assert seqs == [*range(1, QUEUE_LEN + 1), 0, 0]
    assert core.receive(b" " * (WRITE_MAX + 1)) == 0
    core.poll(1)
    assert len(core.take()) == QUEUE_LEN
    full, long_ = core.take_events()
    assert (full.code, full.reason, full.seq, full.dropped, full.value) == (EV_REFUSED, R_QUEUE_FULL, 9, 2, 2)
    assert (long_.code, long_.reason, long_.seq, long_.value) == (EV_REFUSED, R_TOO_LONG, 11, WRITE_MAX + 1)
    assert core.stats.queue_refused == 3
    assert core.receive(_start(5)) == 12  # room again
    assert core.ble(b" " * (WRITE_MAX + 1), 2) == -1  # the one-task path reports it at once
    assert core.take_events()[0].reason == R_TOO_LONG


def test_disconnect_drops_queued_writes_and_sweeps(lib):
    core = Core(lib, protocol=PROTO_JSON, chains=2)
    core.take_events()
    core.receive(_start(3))
    core.disconnect(10)
    assert _chain_bytes(core.take()) == _sweeps(2)
    [ev] = core.take_events()
    assert (ev.code, ev.dropped) == (EV_DISCONNECT, 1)
    core.poll(11)
    assert core.take() == [] and not core.any_running()  # the host is gone: its start never runs


def test_event_packs_into_12_little_endian_bytes(lib):
    core = Core(lib, protocol=PROTO_JSON, chains=FEATHER_CHAINS)
    core.take_events()
    for _ in range(299):
        core.ble(b"\n", 0)
    core.ble(_json(addr=3, mode=1, duty=-70000), 1)
    [ev] = core.take_events()
    assert pack_event(lib, ev) == bytes([EV_REFUSED, R_FIELD, 300 & 0xFF, 300 >> 8, 0, F_DUTY, 0, 1]) + (
        (-70000) & 0xFFFFFFFF).to_bytes(4, "little")


# --------------------------------------------------------------------------- boot and the dead-man timer


def test_boot_stops_every_address_on_every_chain_with_the_host_silent(lib):
    """Issue 23: after a reset the old core stopped nothing (it knew of no unit) and its timer never ran."""
    core = Core(lib, chains=QTPY_CHAINS, watchdog_ms=2000, boot_ms=100)
    assert _chain_bytes(core.boot_out) == _sweeps(QTPY_CHAINS)  # at boot, before any write
    assert [(e.code, e.value) for e in core.boot_events] == [(EV_BOOT, QTPY_CHAINS)]
    assert core.any_running()  # unknown since boot: the timer is armed
    for t in range(200, 2100, 100):
        core.poll(t)
    assert core.take() == []
    core.poll(2100)  # 2 s after boot, the host still silent: sweep again
    assert _chain_bytes(core.take()) == _sweeps(QTPY_CHAINS)
    assert core.stats.watchdog_trips == 1 and core.stats.boot_trips == 1
    [ev] = core.take_events()
    assert (ev.code, ev.value) == (EV_WATCHDOG, 1)
    for t in (2200, 10_000, 100_000):
        core.poll(t)
    assert core.take() == [] and not core.any_running()


@pytest.mark.parametrize("boot_sweep_lost", [False, True])
def test_units_left_running_by_a_reset_are_stopped_within_the_timeout(lib, boot_sweep_lost):
    """Units keep their own power through a control-unit reset: two left on, the host silent."""
    vest = VirtualVest(20, chains=range(FEATHER_CHAINS))
    before = Core(lib, protocol=PROTO_JSON, chains=FEATHER_CHAINS)
    before.ble(_start(17), 0)
    before.ble(_start(95, duty=15), 0)  # chain 3, unit 5
    for chain, data in before.take():
        vest.receive_chain(chain, data, 0.0)
    assert len(vest.running()) == 2
    core = Core(lib, protocol=PROTO_JSON, chains=FEATHER_CHAINS, watchdog_ms=2000, boot_ms=1000)  # the reset
    if not boot_sweep_lost:
        for chain, data in core.boot_out:
            vest.receive_chain(chain, data, 1.0)
        vest.advance(1.1)
        assert vest.running() == {}
    for t in range(1000, 12_000, 50):
        core.poll(t)
        for chain, data in core.take():
            vest.receive_chain(chain, data, t / 1000)
    vest.advance(12.0)
    assert vest.running() == {} and core.stats.watchdog_trips == 1


def test_dead_man_timer_stops_every_chain_and_keep_alive_feeds_it(lib):
    core = Core(lib, watchdog_ms=1000, chains=6)
    core.ble(encode_ble([BleCommand(0, 0, True, 1, 2), BleCommand(4, 7, True, 12, 2)])[0], 0)
    core.take()
    core.poll(500)
    assert core.take() == [] and core.any_running()
    core.ble(encode_ble([BleCommand(4, 7, True, 12, 2)])[0], 900)  # a keep-alive write
    assert len(core.take()) == 1
    for t in (999, 1500, 1899):
        core.poll(t)
    assert core.take() == []
    core.poll(1900)  # 1000 ms after the last write
    assert _chain_bytes(core.take()) == _sweeps(6)  # every address on every chain, twice
    assert not core.any_running() and core.stats.watchdog_trips == 1 and core.stats.boot_trips == 0
    core.poll(5000)  # nothing runs: the timer stays quiet
    assert core.take() == [] and core.stats.watchdog_trips == 1


def test_a_write_refused_whole_does_not_feed_the_timer(lib):
    core = Core(lib, protocol=PROTO_JSON, chains=FEATHER_CHAINS, watchdog_ms=1000)
    core.ble(_start(4), 0)
    core.ble(b"garbage", 600)
    core.poll(999)
    assert core.stats.watchdog_trips == 0
    core.poll(1000)
    assert core.stats.watchdog_trips == 1


def test_timer_survives_the_millisecond_counter_wrapping(lib):
    start = 2**32 - 300
    core = Core(lib, watchdog_ms=1000, boot_ms=start)
    core.ble(encode_ble([BleCommand(2, 3, True, 5, 1)])[0], start)
    core.take()
    core.poll(500)  # 800 ms later, after the wrap
    assert core.take() == []
    core.poll(700)  # 1000 ms later
    assert core.take() and not core.any_running()


def test_disconnect_stops_every_chain_and_timer_can_be_off(lib):
    core = Core(lib, watchdog_ms=0, chains=4)
    core.ble(encode_ble([BleCommand(3, 2, True, 8, 2)])[0], 0)
    core.take()
    core.poll(10**9 % 2**32)
    assert core.take() == [] and core.any_running()  # watchdog_ms = 0: no dead-man timer
    core.disconnect(10)
    assert _chain_bytes(core.take()) == _sweeps(4)
    assert not core.any_running() and core.stats.disconnects == 1


# --------------------------------------------------------------------------- USB serial


@pytest.mark.parametrize("stray", [b"\x00", b"\xff", b"UU"])
def test_serial_stray_bytes_cost_one_batch_at_most(lib, stray):
    strict = Core(lib, resync=False)
    ours = Core(lib, resync=True)
    frame = encode_ble([BleCommand(0, 1, False), BleCommand(1, 1, False)])[0]
    for core in (strict, ours):
        core.serial(stray + frame, 0)  # glued to the frame: one batch
        core.serial(frame, 10)  # after an idle gap: the next batch
        core.poll(20)
    assert strict.stats.rejected == 1 and len(strict.take()) == 2  # strict drops the first batch
    assert ours.stats.rejected == 0 and len(ours.take()) == 4  # resync keeps its slots


@pytest.mark.parametrize("piece", [1, 7, 64, 1200])
@pytest.mark.parametrize(("resync", "stray"), [(True, b""), (True, b"\x55"), (True, b"\x00\xff"), (False, b"")])
def test_serial_400_slots_across_the_buffer_boundary_all_run(lib, piece, resync, stray):
    """Issue 23: 1,200 bytes in one batch through a 1,024-byte buffer ran 399 of 400 slots."""
    cmds = [BleCommand(c % 4, a % 30, bool(a % 2), (a % 2) * (a % 16), a % 8) for c, a in
            zip(range(400), range(7, 407), strict=True)]
    data = stray + b"".join(c.wire for c in cmds)
    core = Core(lib, resync=resync, chains=4)
    for i in range(0, len(data), piece):
        core.serial(data[i:i + piece], 0)  # all at once: one batch
    core.poll(50)
    assert core.take() == [(c.chain, c.to_chain().wire) for c in cmds]
    assert core.stats.commands == 400 and core.stats.skipped_bytes == len(stray)
    assert core.stats.writes == 1 and core.stats.rejected == 0


_commands = st.builds(BleCommand, st.integers(0, 15), st.integers(0, 63), st.booleans(),
                      st.integers(0, 15), st.integers(0, 7))
_byte_streams = st.lists(
    st.one_of(
        st.binary(min_size=0, max_size=8),  # stray bytes
        st.lists(_commands, min_size=1, max_size=20).map(lambda cs: encode_ble(cs, 20)[0]),
        st.lists(_commands, min_size=1, max_size=20).flatmap(  # a frame with one byte lost
            lambda cs: st.integers(0, 59).map(lambda k, f=encode_ble(cs, 20)[0]: f[:k] + f[k + 1:])),
    ),
    min_size=1, max_size=6,
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(batch_parts=_byte_streams, resync=st.booleans())
def test_python_mirror_parses_batches_as_the_c_core(lib, batch_parts, resync):
    """Same batch into C and into cu_serial + the emulator: the same chain bytes."""
    data = b"".join(batch_parts)
    core = Core(lib, resync=resync)
    core.serial(data, 0)
    core.poll(100)
    c_bytes = _chain_bytes(core.take())
    batch = parse_serial_batch(data, resync=resync)
    py_bytes: dict[int, bytes] = {}
    if not batch.rejected:
        vest = VirtualVest(64, chains=range(16))
        for cr in vest.receive_ble(batch.slots, 0.0).commands:
            py_bytes[cr.chain] = py_bytes.get(cr.chain, b"") + cr.data
    assert c_bytes == py_bytes
    assert (core.stats.rejected == 1) == (batch.rejected is not None)
    assert core.stats.skipped_bytes == batch.skipped


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(steps=st.lists(st.tuples(
    st.integers(1, 1500),  # ms since the previous step
    st.lists(st.builds(BleCommand, st.integers(0, 3), st.integers(0, 9), st.booleans(),
                       st.integers(1, 15), st.integers(0, 7)), max_size=4),
), min_size=1, max_size=12))
def test_emulator_watchdog_mirrors_the_c_core(lib, steps):
    """Writes (or silence) at random times: the C core's chain bytes drive the same units off.

    The core also trips once after boot with the host silent (``boot_trips``): so does the
    emulator (armed from boot until its first sweep)."""
    core = Core(lib, watchdog_ms=1000, chains=4)
    emu = VirtualVest(10, chains=range(4), watchdog_s=1.0)
    replay = VirtualVest(10, chains=range(4))  # fed the C core's chain bytes
    t_ms = 0
    for dt, cmds in steps:
        for tick in range(t_ms + 1, t_ms + dt + 1, 50):
            core.poll(tick)
        t_ms += dt
        core.poll(t_ms)
        emu.advance(t_ms / 1000)
        if cmds:
            frame = encode_ble(cmds, 20)[0]
            core.ble(frame, t_ms)
            emu.receive_ble(frame, t_ms / 1000)
        for chain, data in core.take():
            replay.receive_chain(chain, data, t_ms / 1000)
        assert set(emu.running()) == set(replay.running())
    assert emu.watchdog_trips == core.stats.watchdog_trips


def test_emulator_trips_after_boot_with_the_host_silent_as_the_core(lib):
    core = Core(lib, watchdog_ms=1000, chains=4)
    emu = VirtualVest(10, chains=range(4), watchdog_s=1.0)
    core.poll(1000)
    emu.advance(1.0)
    assert emu.watchdog_trips == core.stats.watchdog_trips == 1


# --------------------------------------------------------------------------- sanitizers


def _fuzz(exe, seed: int, iterations: int) -> str:
    res = subprocess.run([str(exe), str(seed), str(iterations)], capture_output=True, text=True, timeout=300,
                         check=False)
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-4000:]
    assert "runtime error" not in res.stderr and "ERROR: AddressSanitizer" not in res.stderr, res.stderr[-4000:]
    return res.stdout


@pytest.fixture(scope="module")
def fuzz_exe(tmp_path_factory):
    return build_fuzz(tmp_path_factory.mktemp("cu_fuzz"))


def test_core_under_asan_and_ubsan_bounded_fuzz(fuzz_exe):
    """Both protocols, the queue, serial, timer and disconnect on mutated inputs; chain bytes checked."""
    out = _fuzz(fuzz_exe, 1, 4000)
    assert "iterations 4000" in out
    stats = dict(line.split(" ", 1) for line in out.strip().splitlines())
    for key in ("json_executed", "json_refused", "slots_executed", "slots_refused", "serial_executed",
                "queue_refused", "watchdog_trips", "partial_events"):
        assert int(stats[key]) > 0, (key, out)  # the fuzz reached every path it is meant to


@pytest.mark.slow
def test_core_under_asan_and_ubsan_long_fuzz(fuzz_exe):
    for seed in (2, 3):
        _fuzz(fuzz_exe, seed, 50_000)


def test_fuzz_driver_catches_a_bad_chain_byte(fuzz_exe, tmp_path):
    """The driver's checks can fail: its self-test mode feeds a forbidden chain write."""
    res = subprocess.run([str(fuzz_exe), "selftest"], capture_output=True, text=True, timeout=60, check=False)
    assert res.returncode != 0 and "chain" in res.stderr



# --------------------------------------------------------------------------- the board glue's constants


def _profile_block(ino: str, board: str) -> str:
    feather, _, qtpy = ino.partition("#else\n#define PROFILE_NAME")
    block = feather[feather.index("#if defined(AEROHAPTIX_BOARD_FEATHER_ESP32)\n#define PROFILE_NAME"):]
    return block if board == "feather" else "#define PROFILE_NAME" + qtpy[: qtpy.index("#endif")]


@pytest.mark.parametrize(("board", "name", "service", "protocol", "pins"), [
    # adafruit_esp32_ble_peripheral.ino@84488ab lines 10, 20, 199 (the study's vest)
    ("feather", "FEATHER_ESP32", "f10016f6-542b-460a-ac8b-bbb0b2010597", "CU_PROTO_JSON",
     [26, 25, 5, 19, 21, 14, 32, 15]),
    # QTPyS3.ino@8f9d421: name, service ...0599, pins 18, 17, 9, 8
    ("qtpy", "QT Py ESP32-S3", "f10016f6-542b-460a-ac8b-bbb0b2010599", "CU_PROTO_SLOTS", [18, 17, 9, 8]),
])
def test_board_glue_profiles_say_what_the_authors_boards_say(board, name, service, protocol, pins):
    """The glue cannot be compiled here; its profile constants at least match the authors' and the host's."""
    ino = (FW_DIR / "control-unit.ino").read_text()
    block = _profile_block(ino, board)
    assert f'#define PROFILE_NAME "{name}"' in block
    assert f'#define SERVICE_UUID "{service}"' in block
    assert f"kProtocol = {protocol};" in block
    found = re.search(r"kChainPin\[\] = \{([^}]*)\}", block)
    assert found and [int(p) for p in found.group(1).split(",")] == pins
    assert f'#define CHARACTERISTIC_UUID "{BLE_CHARACTERISTIC_UUID}"' in ino
    assert name == (BLE_JSON_NAME if board == "feather" else BLE_DEFAULT_NAME)
    if board == "qtpy":
        assert service == BLE_SERVICE_UUID
