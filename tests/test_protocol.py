"""Tests for aerohaptix.protocol: chain UART and BLE codecs, firmware profiles."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aerohaptix import protocol as P
from aerohaptix.protocol import (
    BleCommand,
    ChainCommand,
    ProtocolError,
    ble_to_chain,
    decode_ble,
    decode_chain,
    encode_ble,
    encode_chain,
    firmware_profile,
    parity_bit,
)

SETTINGS = settings(max_examples=150, deadline=None)

addresses = st.integers(0, 63)
duties = st.integers(0, 15)
freqs = st.integers(0, 7)
chains = st.integers(0, 15)

chain_cmds = st.one_of(
    st.builds(ChainCommand, addresses, st.just(True), duties, freqs),
    st.builds(ChainCommand, addresses, st.just(False)),
)
ble_cmds = st.builds(BleCommand, chains, addresses, st.booleans(), duties, freqs)


# ----------------------------------------------------------------------------- parity


@given(st.integers(0, 255))
@SETTINGS
def test_parity_bit_makes_nine_bit_count_even(b: int) -> None:
    p = parity_bit(b)
    assert p in (0, 1)
    assert (bin(b).count("1") + p) % 2 == 0


def test_parity_bit_hand_cases() -> None:
    assert parity_bit(0x00) == 0
    assert parity_bit(0x01) == 1
    assert parity_bit(0x03) == 0
    assert parity_bit(0xFF) == 0
    assert parity_bit(0x7F) == 1


@pytest.mark.parametrize("bad", [-1, 256, 1.0, True, "a"])
def test_parity_bit_rejects_non_bytes(bad: object) -> None:
    with pytest.raises(ProtocolError, match="byte"):
        parity_bit(bad)  # type: ignore[arg-type]


# ----------------------------------------------------------------------------- chain


@pytest.mark.parametrize(
    ("cmds", "wire"),
    [
        ([ChainCommand(5, True, 15, 7)], b"\x0b\xff"),  # 0 000101 1, 1 1111 111
        ([ChainCommand(0, True, 0, 0)], b"\x01\x80"),
        ([ChainCommand(0, False)], b"\x00"),
        ([ChainCommand(63, False)], b"\x7e"),  # 0 111111 0
        ([ChainCommand(63, True, 1, 2)], b"\x7f\x8a"),  # 1 0001 010
        ([ChainCommand(3, True, 8, 4), ChainCommand(3, False)], b"\x07\xc4\x06"),
        ([], b""),
    ],
)
def test_encode_chain_hand_cases(cmds: list[ChainCommand], wire: bytes) -> None:
    assert encode_chain(cmds) == wire
    assert decode_chain(wire) == cmds


@given(st.lists(chain_cmds, max_size=40))
@SETTINGS
def test_chain_round_trip(cmds: list[ChainCommand]) -> None:
    wire = encode_chain(cmds)
    assert len(wire) == sum(2 if c.start else 1 for c in cmds)
    decoded = decode_chain(wire)
    assert decoded == cmds
    assert [c.wire for c in decoded] == [c.wire for c in cmds]
    assert [hash(c) for c in decoded] == [hash(c) for c in cmds]
    assert decode_chain(bytearray(wire)) == cmds


@given(st.lists(chain_cmds, min_size=1, max_size=10))
@SETTINGS
def test_chain_address_bytes_have_msb_0_data_bytes_msb_1(cmds: list[ChainCommand]) -> None:
    wire = encode_chain(cmds)
    i = 0
    for c in cmds:
        assert wire[i] & 0x80 == 0
        assert wire[i] >> 1 == c.address
        assert wire[i] & 1 == int(c.start)
        if c.start:
            assert wire[i + 1] & 0x80
            assert (wire[i + 1] >> 3) & 0xF == c.duty
            assert wire[i + 1] & 7 == c.freq
            i += 2
        else:
            i += 1


def test_decode_chain_data_byte_without_start_names_offset_and_value() -> None:
    with pytest.raises(ProtocolError, match=r"offset 1.*0x85"):
        decode_chain(b"\x00\x85")


def test_decode_chain_start_without_data_at_end() -> None:
    with pytest.raises(ProtocolError, match=r"offset 1 \(0x0b\).*end"):
        decode_chain(b"\x00\x0b")


def test_decode_chain_start_followed_by_address_byte() -> None:
    with pytest.raises(ProtocolError, match=r"offset 0 \(0x0b\).*offset 1 is 0x04"):
        decode_chain(b"\x0b\x04\x80")


def test_decode_chain_rejects_non_bytes() -> None:
    with pytest.raises(ProtocolError, match="data"):
        decode_chain("abc")  # type: ignore[arg-type]
    with pytest.raises(ProtocolError, match=r"data\[1\]"):
        decode_chain([1, 300])  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("kwargs", "field", "value"),
    [
        ({"address": 64, "start": True}, "address", "64"),
        ({"address": -1, "start": True}, "address", "-1"),
        ({"address": 1, "start": True, "duty": 16}, "duty", "16"),
        ({"address": 1, "start": True, "duty": -1}, "duty", "-1"),
        ({"address": 1, "start": True, "freq": 8}, "freq", "8"),
        ({"address": 1.5, "start": True}, "address", "1.5"),
        ({"address": True, "start": True}, "address", "True"),
        ({"address": 1, "start": 1}, "start", "1"),
        ({"address": 1, "start": "yes"}, "start", "'yes'"),
    ],
)
def test_chain_command_range_errors_name_field_and_value(
    kwargs: dict, field: str, value: str
) -> None:
    with pytest.raises(ProtocolError) as e:
        ChainCommand(**kwargs)
    assert field in str(e.value)
    assert value in str(e.value)


def test_chain_stop_with_data_is_rejected() -> None:
    with pytest.raises(ProtocolError, match=r"duty=3"):
        ChainCommand(1, False, 3, 0)


def test_chain_command_accepts_numpy_ints_and_bools() -> None:
    c = ChainCommand(np.int64(5), np.bool_(True), np.uint8(15), np.int32(7))
    assert c == ChainCommand(5, True, 15, 7)
    assert type(c.address) is int and type(c.start) is bool
    assert encode_chain([c]) == b"\x0b\xff"


def test_chain_command_is_frozen() -> None:
    c = ChainCommand(1, True, 2, 3)
    with pytest.raises(AttributeError):
        c.duty = 4  # type: ignore[misc]


def test_encode_chain_rejects_other_objects() -> None:
    with pytest.raises(ProtocolError, match=r"commands\[1\]"):
        encode_chain([ChainCommand(1, False), BleCommand(0, 1, False)])  # type: ignore[list-item]


# ----------------------------------------------------------------------------- BLE


def test_encode_ble_hand_case_layout() -> None:
    frames = encode_ble([BleCommand(5, 33, True, 15, 7), BleCommand(0, 0, False)])
    assert len(frames) == 1
    f = frames[0]
    assert len(f) == 60
    # 00 0101 0 1 | 01 100001 | 1 1111 111
    assert f[:3] == bytes([0b00010101, 0b01100001, 0b11111111])
    # stop: 00 0000 0 0 | 01 000000 | 1 0000 000
    assert f[3:6] == b"\x00\x40\x80"
    assert f[6:] == b"\xff" * 54


def test_ble_stop_keeps_given_duty_freq() -> None:
    assert BleCommand(2, 3, False, 4, 5).wire == bytes([0x08, 0x43, 0x80 | (4 << 3) | 5])


@given(st.lists(ble_cmds, max_size=60), st.integers(1, 20))
@SETTINGS
def test_ble_round_trip(cmds: list[BleCommand], per_write: int) -> None:
    frames = encode_ble(cmds, per_write=per_write)
    assert all(len(f) == 60 for f in frames)
    assert len(frames) == math.ceil(len(cmds) / per_write)
    decoded = [c for f in frames for c in decode_ble(f)]
    assert decoded == cmds
    assert [c.wire for c in decoded] == [c.wire for c in cmds]
    assert [c.to_chain().wire for c in decoded] == [c.to_chain().wire for c in cmds]
    assert all(len(decode_ble(f)) <= per_write for f in frames)


def test_encode_ble_default_is_ten_per_write() -> None:
    cmds = [BleCommand(0, i, True, 1, 2) for i in range(32)]
    frames = encode_ble(cmds)
    assert [len(decode_ble(f)) for f in frames] == [10, 10, 10, 2]
    assert encode_ble([]) == []


@pytest.mark.parametrize("per_write", [0, 21, -1, 2.0])
def test_encode_ble_per_write_range(per_write: object) -> None:
    with pytest.raises(ProtocolError, match=r"per_write.*" + str(per_write)):
        encode_ble([BleCommand(0, 0, False)], per_write=per_write)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("kwargs", "field", "value"),
    [
        ({"chain": 16, "address": 0, "start": True}, "chain", "16"),
        ({"chain": -1, "address": 0, "start": True}, "chain", "-1"),
        ({"chain": 0, "address": 64, "start": True}, "address", "64"),
        ({"chain": 0, "address": 0, "start": True, "duty": 16}, "duty", "16"),
        ({"chain": 0, "address": 0, "start": True, "freq": 8}, "freq", "8"),
        ({"chain": 0, "address": 0, "start": None}, "start", "None"),
        ({"chain": "0", "address": 0, "start": True}, "chain", "'0'"),
    ],
)
def test_ble_command_range_errors_name_field_and_value(
    kwargs: dict, field: str, value: str
) -> None:
    with pytest.raises(ProtocolError) as e:
        BleCommand(**kwargs)
    assert field in str(e.value)
    assert value in str(e.value)


@pytest.mark.parametrize("n", [1, 2, 4, 59, 61])
def test_decode_ble_rejects_length_not_multiple_of_three(n: int) -> None:
    with pytest.raises(ProtocolError, match=rf"multiple of 3.*{n} bytes"):
        decode_ble(b"\xff" * n)


def test_decode_ble_skips_padding_and_accepts_short_writes() -> None:
    assert decode_ble(b"") == []
    assert decode_ble(b"\xff\x00\x00" + b"\x04\x41\x9a") == [BleCommand(1, 1, False, 3, 2)]


@pytest.mark.parametrize(
    ("frame", "offset", "value"),
    [
        (b"\x40\x40\x80", 0, "0x40"),  # byte 1 bit 6 set
        (b"\x02\x40\x80", 0, "0x02"),  # byte 1 bit 1 set
        (b"\x00\x00\x80", 1, "0x00"),  # byte 2 without its 01 prefix
        (b"\x00\xc0\x80", 1, "0xc0"),
        (b"\xff\xff\xff\x00\x40\x00", 5, "0x00"),  # byte 3 MSB clear, second slot
    ],
)
def test_decode_ble_checks_fixed_bits(frame: bytes, offset: int, value: str) -> None:
    with pytest.raises(ProtocolError, match=rf"offset {offset} is {value}"):
        decode_ble(frame)


def test_ble_to_chain_as_the_control_unit() -> None:
    cmds = [
        BleCommand(1, 5, True, 15, 7),
        BleCommand(0, 2, False, 9, 9 % 8),
        BleCommand(1, 5, False),
    ]
    assert ble_to_chain(cmds) == {1: b"\x0b\xff\x0a", 0: b"\x04"}
    assert list(ble_to_chain(cmds)) == [1, 0]


@given(st.lists(ble_cmds, max_size=40))
@SETTINGS
def test_ble_to_chain_matches_chain_encoder(cmds: list[BleCommand]) -> None:
    out = ble_to_chain(cmds)
    assert set(out) == {c.chain for c in cmds}
    for g, wire in out.items():
        expected = [c.to_chain() for c in cmds if c.chain == g]
        assert decode_chain(wire) == expected
        assert wire == encode_chain(expected)


# ----------------------------------------------------------------------------- firmware


def test_firmware_profiles() -> None:
    v1, v2 = firmware_profile("v1"), firmware_profile("v2")
    assert v1 is P.FIRMWARE_V1 and v2 is P.FIRMWARE_V2
    assert firmware_profile() is v1
    assert v1.frequencies_hz == (123, 145, 170, 200, 235, 275, 322, 384)
    # computed from Vibration_Unit.c @ 8f9d421: PR2 127..40, 8 MHz / (16 (PR2 + 1) 32)
    assert v1.measured_frequencies_hz == (122.1, 144.7, 169.8, 197.8, 233.2, 274.1, 318.9, 381.1)
    # on for `duty` ticks of each 16-tick half: duty/16, never fully on
    assert v1.duty_fraction[0] == 0 and v1.duty_fraction[15] == 15 / 16
    assert v1.duty_fraction[6] == pytest.approx(6 / 16)
    assert v2.duty_fraction[15] == pytest.approx(0.99) and v2.duty_fraction[4] == 0.05
    assert v2.frequencies_hz[0] == 116 and v2.frequencies_hz[-1] == 357
    ratios = np.diff(np.log(v2.frequencies_hz))
    assert np.allclose(ratios, ratios[0], atol=1e-3)  # geometric
    for prof in (v1, v2):
        assert len(prof.frequencies_hz) == 8 and len(prof.duty_fraction) == 16
        assert list(prof.duty_fraction) == sorted(prof.duty_fraction)
        assert prof.max_units_per_chain == 20
        assert prof.doc
    assert "APPROXIMATE" in v2.doc
    assert v1.frequency(2) == 170 and v1.frequency(2, measured=True) == 169.8
    with pytest.raises(ProtocolError, match="freq"):
        v1.frequency(8)


def test_unknown_firmware_lists_known_names() -> None:
    with pytest.raises(ProtocolError, match=r"'v3'.*'v1', 'v1-json', 'v1-toolkit', 'v2'"):
        firmware_profile("v3")


def test_constants() -> None:
    assert P.BYTE_TIME_S == pytest.approx(95.49e-6, rel=1e-3)
    assert P.BYTE_TIME_S == P.BITS_PER_BYTE / P.BAUD_RATE
    assert P.BLE_SLOTS * P.BLE_SLOT_SIZE == 60
    assert P.BLE_DEFAULT_NAME == "QT Py ESP32-S3"
    assert P.BLE_SERVICE_UUID == "f10016f6-542b-460a-ac8b-bbb0b2010599"
    assert P.BLE_CHARACTERISTIC_UUID == "f22535de-5375-44bd-8ca9-d0ea9ff9e410"


def test_encoders_accept_iterators_and_reject_strangers() -> None:
    cmds = [BleCommand(0, 1, True, 2, 3), BleCommand(1, 1, False)]
    assert encode_ble(iter(cmds)) == encode_ble(cmds)
    assert encode_chain(c.to_chain() for c in cmds) == b"\x03\x93\x02"
    with pytest.raises(ProtocolError, match=r"commands\[1\] must be a BleCommand"):
        encode_ble(iter([cmds[0], ChainCommand(1, False)]))  # type: ignore[list-item]
    with pytest.raises(ProtocolError, match=r"commands\[0\] must be a BleCommand"):
        ble_to_chain([ChainCommand(1, False)])  # type: ignore[list-item]


# ----------------------------------------------------------------------------- BLE, JSON firmware

json_cmds = st.builds(BleCommand, st.integers(0, 7), st.integers(0, 29), st.booleans(), duties, freqs)


def test_json_writes_are_the_study_hosts_objects() -> None:
    """The exact text the study's host wrote (authors-frames README, issue 8)."""
    start = P.encode_ble_json([BleCommand(1, 7, True, 15, 4)])
    assert start == [b'{"addr": 37, "mode": 1, "duty": 15, "freq": 2, "wave": 0}']
    stop = b'{"addr": 162, "mode": 0, "duty": 0, "freq": 2, "wave": 0}'
    assert P.encode_ble_json([BleCommand(5, 12, False)]) == [stop, stop]  # a stop is sent twice
    # the power converters' start-up: duty 1, "freq": 3, "wave": 1 = frequency index 7
    assert P.encode_ble_json([BleCommand(4, 0, True, 1, 7)]) == [
        b'{"addr": 120, "mode": 1, "duty": 1, "freq": 3, "wave": 1}'
    ]
    import json

    for w in start + [stop]:
        assert list(json.loads(w)) == ["addr", "mode", "duty", "freq", "wave"]


@SETTINGS
@given(st.lists(json_cmds, max_size=12))
def test_json_round_trip(cmds: list[BleCommand]) -> None:
    writes = P.encode_ble_json(cmds)
    assert len(writes) == sum(1 if c.start else 2 for c in cmds)
    back = [P.decode_ble_json(w) for w in writes]
    want = [x for c in cmds for x in ([c] if c.start else [BleCommand(c.chain, c.address, False)] * 2)]
    assert back == want


@SETTINGS
@given(st.lists(json_cmds, max_size=12), st.integers(1, 7))
def test_json_batches_decode_as_the_firmware_reads_them(cmds: list[BleCommand], per_write: int) -> None:
    writes = P.encode_ble_json(cmds, per_write)
    assert all(w.count(b"\n") < per_write for w in writes)
    got = [a for w in writes for a in P.decode_ble_json_write(w)]
    want = [x for c in cmds for x in ([c] if c.start else [BleCommand(c.chain, c.address, False)] * 2)]
    assert [a.command for a in got] == want and all(a.note is None for a in got)
    assert [a.wire for a in got] == [c.to_chain().wire for c in want]


@pytest.mark.parametrize(
    ("payload", "match"),
    [
        (b"not json", "not one JSON object"),
        (b"[1, 2]", "must be a JSON object"),
        (b'{"addr": 1, "mode": 1, "duty": 3, "freq": 2}', "keys must be"),
        (b'{"addr": 1, "mode": 1, "duty": 3, "freq": 2, "wave": 0, "x": 1}', "keys must be"),
        (b'{"addr": 480, "mode": 1, "duty": 3, "freq": 2, "wave": 0}', "addr must be in 0..479"),
        (b'{"addr": 1, "mode": 2, "duty": 3, "freq": 2, "wave": 0}', "mode must be in 0..1"),
        (b'{"addr": 1, "mode": 1, "duty": 16, "freq": 2, "wave": 0}', "duty must be in 0..15"),
        (b'{"addr": 1, "mode": 1, "duty": 3, "freq": 4, "wave": 0}', "freq must be in 0..3"),
        (b'{"addr": 1, "mode": 1, "duty": 3, "freq": 2, "wave": true}', "wave must be an integer"),
        (b'{"addr": 1.5, "mode": 1, "duty": 3, "freq": 2, "wave": 0}', "addr must be an integer"),
    ],
)
def test_json_decoder_is_strict(payload: bytes, match: str) -> None:
    with pytest.raises(ProtocolError, match=match):
        P.decode_ble_json(payload)


def test_study_profile_reads_the_data_byte_as_receive_main_c_at_84488ab() -> None:
    js = firmware_profile("v1-json")
    # bits 2..1 frequency (PR2 173/111/92/64, commented 90/140/180/240 Hz), bit 0 waveform
    assert js.frequencies_hz == (90, 90, 140, 140, 180, 180, 240, 240)
    assert [js.waveform(i) for i in range(8)] == ["square", "sine"] * 4
    # from the timer: square 8 MHz / (16 (PR2+1) 31), sine 8 MHz / (4 (PR2+1) 128)
    fosc4 = 8e6
    for f, pr in enumerate((173, 111, 92, 64)):
        assert js.frequency(2 * f, measured=True) == pytest.approx(fosc4 / (16 * (pr + 1) * 31), abs=0.05)
        assert js.frequency(2 * f + 1, measured=True) == pytest.approx(fosc4 / (4 * (pr + 1) * 128), abs=0.05)
    assert js.frequency(4, measured=True) == 173.4  # the study's "freq": 2, "wave": 0
    assert js.duty_fraction[15] == pytest.approx(30 / 31) and js.duty_fraction[8] == pytest.approx(16 / 31)
    assert not js.address_clears_pending and firmware_profile("v1").address_clears_pending
    assert js.max_chains == 8 and firmware_profile("v1-toolkit").max_chains == 4
    assert js.keepalive_hz == 0 and js.changes_only and js.json_max_objects == 7


def test_json_cannot_express_addresses_from_30() -> None:
    with pytest.raises(ProtocolError, match="address must be < 30"):
        P.encode_ble_json([BleCommand(0, 30, True, 1, 2)])


def test_firmware_profiles_say_which_protocol() -> None:
    assert firmware_profile("v1").ble_protocol == "slots"
    assert firmware_profile("v2").ble_protocol == "slots"
    js = firmware_profile("v1-json")
    assert js.ble_protocol == "json" and js.ble_name == "FEATHER_ESP32"
    assert js.ble_service_uuid.endswith("0597") and firmware_profile("v1").ble_service_uuid.endswith("0599")
    with pytest.raises(ProtocolError, match="ble_protocol"):
        P.FirmwareProfile("x", (1,) * 8, (1,) * 8, (0.0,) * 16, ble_protocol="morse")
