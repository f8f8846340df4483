"""The bytes the AeroHaptix vest speaks: chain UART and Bluetooth LE frames.

Pure functions and frozen values, no I/O. The wire formats are those of the
lab's public firmware (see ``docs/layout-format.md`` and the project's protocol
notes):

* **Chain UART** (control unit -> units), 115200 baud 8E1. An *address byte*
  ``0AAAAAAS`` (address 0..63, S = 1 start / 0 stop) and a *data byte*
  ``1DDDDFFF`` (duty 0..15, frequency index 0..7). A start is address byte +
  data byte; a stop is the address byte alone.
* **BLE** (PC -> control unit), two control-unit firmwares (``BLE_PROTOCOLS``):

  - ``"slots"`` (the toolkit firmware): a GATT write of 3-byte slots
    ``00GGGG0M 01AAAAAA 1DDDDFFF`` (chain, start/stop, address, duty, frequency);
    a slot whose first byte is 0xFF is padding. The lab's scripts pad every write
    to 20 slots (60 bytes) with at most 10 real commands.
  - ``"json"`` (the firmware the study was flown with, VibraForge 84488ab
    ``adafruit_esp32_ble_peripheral.ino``, advertised as ``FEATHER_ESP32``): JSON
    objects ``{"addr": id, "mode": 1, "duty": d, "freq": f, "wave": w}`` with the
    global id ``id = 30 chain + address``, one per write as the study's host sent
    them (up to 7 newline-separated per write, opt-in); a stop is ``mode`` 0
    (``duty`` 0, ``freq`` 2, ``wave`` 0) and is written twice. The control unit
    packs the data byte as ``128 + (duty << 3) + (freq << 1) + wave``, so the
    frequency index of this module is ``freq << 1 | wave``; what the units make of
    it is the firmware profile's business (``v1-json``: 2-bit frequency + waveform
    bit; see ``docs/hardware.md``).

Every field is range-checked when a command is built; an out-of-range value
raises :class:`ProtocolError` naming the field and the value. Bits are never
masked. Each command caches its wire bytes at construction, so encoding a batch
is a join, not a per-bit loop.
"""

from __future__ import annotations

import math
import operator
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from typing import NamedTuple

__all__ = [
    "BAUD_RATE",
    "BITS_PER_BYTE",
    "BLE_CHARACTERISTIC_UUID",
    "BLE_DEFAULT_NAME",
    "BLE_JSON_MAX_OBJECTS",
    "BLE_JSON_NAME",
    "BLE_JSON_PER_CHAIN",
    "BLE_JSON_SERVICE_UUID",
    "BLE_PROTOCOLS",
    "BLE_PAD_SLOT",
    "BLE_SERVICE_UUID",
    "BLE_SLOTS",
    "BLE_SLOT_SIZE",
    "BLE_FRAME_SIZE",
    "BLE_PER_WRITE_DEFAULT",
    "BYTE_TIME_S",
    "FIRMWARE_PROFILES",
    "FIRMWARE_V1",
    "FIRMWARE_V1_JSON",
    "FIRMWARE_V1_TOOLKIT",
    "FIRMWARE_V2",
    "MAX_ADDRESS",
    "MAX_CHAIN",
    "MAX_DUTY",
    "MAX_FREQ",
    "BleCommand",
    "ChainCommand",
    "FirmwareProfile",
    "JsonAction",
    "ProtocolError",
    "ble_to_chain",
    "decode_ble",
    "decode_ble_json",
    "decode_ble_json_write",
    "decode_chain",
    "encode_ble",
    "encode_ble_json",
    "encode_chain",
    "firmware_profile",
    "parity_bit",
]

# --------------------------------------------------------------------------- constants

BAUD_RATE = 115200
"""Chain UART speed in baud."""
BITS_PER_BYTE = 11
"""8E1 framing: start bit, 8 data bits, even parity bit, stop bit."""
BYTE_TIME_S = BITS_PER_BYTE / BAUD_RATE
"""Time one byte takes on a chain wire (about 95.5 us)."""

BLE_SERVICE_UUID = "f10016f6-542b-460a-ac8b-bbb0b2010599"
BLE_CHARACTERISTIC_UUID = "f22535de-5375-44bd-8ca9-d0ea9ff9e410"
BLE_DEFAULT_NAME = "QT Py ESP32-S3"
"""The control unit's default advertised name (boards are often renamed)."""
BLE_SLOTS = 20
"""Slots per write as the lab's host scripts send them."""
BLE_SLOT_SIZE = 3
"""Bytes per BLE command slot."""
BLE_FRAME_SIZE = BLE_SLOTS * BLE_SLOT_SIZE
BLE_PER_WRITE_DEFAULT = 10
"""Real commands per write as the lab's host scripts send them."""
BLE_PAD_SLOT = b"\xff\xff\xff"
BLE_PROTOCOLS: tuple[str, ...] = ("slots", "json")
"""Control-unit command formats over BLE: ``"slots"`` (3-byte slots, toolkit firmware)
and ``"json"`` (one JSON object per write, the firmware of the paper's study)."""
BLE_JSON_NAME = "FEATHER_ESP32"
"""The advertised name of the control unit the study's host code connected to."""
BLE_JSON_PER_CHAIN = 30
"""The JSON firmware splits a global id as ``chain = id // 30``, ``address = id % 30``."""
BLE_JSON_SERVICE_UUID = "f10016f6-542b-460a-ac8b-bbb0b2010597"
"""The JSON firmware's service (84488ab ``adafruit_esp32_ble_peripheral.ino`` line 10);
the characteristic is the same as the slots firmware's (line 11)."""
BLE_JSON_MAX_OBJECTS = 7
"""The JSON firmware splits a write on newlines into at most 7 objects (``maxJsonCount``,
line 27); the rest of the write is dropped."""
_JSON_MAX_ADDR = 256  # ids accepted by the JSON firmware: 0 <= addr < 256 (line 105)
_JSON_STOP_FREQ = 2  # what the study's host put in a stop's freq and wave fields
_JSON_STOP_WAVE = 0
_JSON_KEYS = ("addr", "mode", "duty", "freq", "wave")

MAX_ADDRESS = 63
MAX_DUTY = 15
MAX_FREQ = 7
MAX_CHAIN = 15


class ProtocolError(ValueError):
    """A field out of range or bytes that do not follow the wire format."""


# --------------------------------------------------------------------------- helpers

_PARITY = bytes(bin(b).count("1") & 1 for b in range(256))


def parity_bit(byte: int) -> int:
    """Even-parity bit of an 8-bit value.

    The bit that makes the number of 1s in the 9 transmitted bits (8 data bits
    plus parity) even, as the chain UART's 8E1 framing sends it.
    """
    return _PARITY[_check_int("byte", byte, 0, 255)]


def _check_int(name: str, value: object, lo: int, hi: int) -> int:
    """Return ``value`` as an ``int`` in ``lo..hi`` or raise naming ``name``."""
    if type(value) is int:
        if lo <= value <= hi:
            return value
        raise ProtocolError(f"{name} must be in {lo}..{hi}, got {value!r}")
    if isinstance(value, bool):
        raise ProtocolError(f"{name} must be an integer in {lo}..{hi}, got {value!r}")
    try:
        v = operator.index(value)  # type: ignore[arg-type]
    except TypeError:
        raise ProtocolError(
            f"{name} must be an integer in {lo}..{hi}, got {value!r}"
        ) from None
    if not lo <= v <= hi:
        raise ProtocolError(f"{name} must be in {lo}..{hi}, got {value!r}")
    return v


def _check_bool(name: str, value: object) -> bool:
    """Return ``value`` as a ``bool`` (Python or numpy bool) or raise naming ``name``."""
    if value is True or value is False:
        return value  # type: ignore[return-value]
    if getattr(getattr(value, "dtype", None), "kind", None) == "b":
        return bool(value)
    raise ProtocolError(f"{name} must be a bool, got {value!r}")


# --------------------------------------------------------------------------- chain UART


@dataclass(frozen=True, slots=True)
class ChainCommand:
    """One command on a chain: start a unit (with duty and frequency) or stop it.

    ``address`` is the hop count from the control unit (0 = first unit). A stop
    carries no data byte, so a stop with a non-zero duty or frequency is
    rejected rather than silently losing them.
    """

    address: int
    start: bool
    duty: int = 0
    freq: int = 0
    _chain_wire: bytes = field(default=b"", init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        a = _check_int("address", self.address, 0, MAX_ADDRESS)
        s = _check_bool("start", self.start)
        d = _check_int("duty", self.duty, 0, MAX_DUTY)
        f = _check_int("freq", self.freq, 0, MAX_FREQ)
        if not s and (d or f):
            raise ProtocolError(
                f"a stop carries no data byte: duty and freq must be 0, got duty={d!r} freq={f!r}"
            )
        setattr_ = object.__setattr__
        setattr_(self, "address", a)
        setattr_(self, "start", s)
        setattr_(self, "duty", d)
        setattr_(self, "freq", f)
        if s:
            wire = bytes(((a << 1) | 1, 0x80 | (d << 3) | f))
        else:
            wire = bytes((a << 1,))
        setattr_(self, "_chain_wire", wire)

    @property
    def wire(self) -> bytes:
        """The chain bytes of this command (1 byte for a stop, 2 for a start)."""
        return self._chain_wire


def encode_chain(commands: Iterable[ChainCommand]) -> bytes:
    """Chain UART bytes for ``commands``, in order.

    Parity is added by the UART, not here; see :func:`parity_bit`.
    """
    if not isinstance(commands, list | tuple):
        commands = list(commands)
    try:
        return b"".join([c._chain_wire for c in commands])
    except AttributeError:
        for i, c in enumerate(commands):
            if not isinstance(c, ChainCommand):
                raise ProtocolError(
                    f"commands[{i}] must be a ChainCommand, got {c!r}"
                ) from None
        raise


def decode_chain(data: bytes) -> list[ChainCommand]:
    """Parse chain bytes back into commands, strictly.

    A data byte without a pending start, a start followed by anything but its
    data byte, or a start at the end without one, raises :class:`ProtocolError`
    naming the byte offset and value.
    """
    data = _as_bytes("data", data)
    out: list[ChainCommand] = []
    pending = -1  # offset of a start still waiting for its data byte
    for i, b in enumerate(data):
        if b & 0x80:  # data byte
            if pending < 0:
                raise ProtocolError(
                    f"data byte without a pending start at offset {i}: 0x{b:02x}"
                )
            a = data[pending] >> 1
            out.append(_trusted_chain(a, True, (b >> 3) & 0x0F, b & 0x07))
            pending = -1
        else:
            if pending >= 0:
                raise ProtocolError(
                    f"start at offset {pending} (0x{data[pending]:02x}) not followed by "
                    f"its data byte: offset {i} is 0x{b:02x}"
                )
            if b & 1:
                pending = i
            else:
                out.append(_trusted_chain(b >> 1, False, 0, 0))
    if pending >= 0:
        raise ProtocolError(
            f"start at offset {pending} (0x{data[pending]:02x}) without its data byte "
            "at the end of the data"
        )
    return out


def _as_bytes(name: str, data: object) -> bytes:
    if isinstance(data, bytes):
        return data
    if isinstance(data, bytearray | memoryview):
        return bytes(data)
    if isinstance(data, Sequence) and not isinstance(data, str):
        for i, b in enumerate(data):
            _check_int(f"{name}[{i}]", b, 0, 255)
        return bytes(data)  # type: ignore[arg-type]
    raise ProtocolError(f"{name} must be bytes, got {type(data).__name__}: {data!r}")


# --------------------------------------------------------------------------- BLE


@dataclass(frozen=True, slots=True)
class BleCommand:
    """One BLE command slot: start or stop unit ``address`` on ``chain``.

    A stop's data byte carries duty and frequency 0 (0x80) unless given; the
    control unit ignores them for a stop.
    """

    chain: int
    address: int
    start: bool
    duty: int = 0
    freq: int = 0
    _ble_wire: bytes = field(default=b"", init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        g = _check_int("chain", self.chain, 0, MAX_CHAIN)
        a = _check_int("address", self.address, 0, MAX_ADDRESS)
        s = _check_bool("start", self.start)
        d = _check_int("duty", self.duty, 0, MAX_DUTY)
        f = _check_int("freq", self.freq, 0, MAX_FREQ)
        setattr_ = object.__setattr__
        setattr_(self, "chain", g)
        setattr_(self, "address", a)
        setattr_(self, "start", s)
        setattr_(self, "duty", d)
        setattr_(self, "freq", f)
        setattr_(self, "_ble_wire", bytes(((g << 2) | s, 0x40 | a, 0x80 | (d << 3) | f)))

    @property
    def wire(self) -> bytes:
        """The 3 bytes of this command's BLE slot."""
        return self._ble_wire

    def to_chain(self) -> ChainCommand:
        """The chain command the control unit makes of this slot."""
        if self.start:
            return _trusted_chain(self.address, True, self.duty, self.freq)
        return _trusted_chain(self.address, False, 0, 0)


def encode_ble(commands: Sequence[BleCommand], per_write: int = BLE_PER_WRITE_DEFAULT) -> list[bytes]:
    """BLE writes for ``commands``: 60-byte frames of 20 slots, padded with 0xFF.

    At most ``per_write`` (1..20) real commands go in one frame, in order. No
    commands give no frames.
    """
    if type(per_write) is not int or not 1 <= per_write <= BLE_SLOTS:
        per_write = _check_int("per_write", per_write, 1, BLE_SLOTS)
    if not isinstance(commands, list | tuple):
        commands = list(commands)
    try:
        wires = [c._ble_wire for c in commands]
    except AttributeError:
        for i, c in enumerate(commands):
            if not isinstance(c, BleCommand):
                raise ProtocolError(f"commands[{i}] must be a BleCommand, got {c!r}") from None
        raise
    n = len(wires)
    frames = []
    for k in range(0, n, per_write):
        chunk = wires[k : k + per_write]
        frames.append(b"".join(chunk) + BLE_PAD_SLOT * (BLE_SLOTS - len(chunk)))
    return frames


def decode_ble(frame: bytes) -> list[BleCommand]:
    """Parse one BLE write into commands, as the control unit reads it.

    A length that is not a multiple of 3 is rejected (as the firmware does);
    slots whose first byte is 0xFF are skipped; the fixed bits of each byte are
    checked and a mismatch names the byte offset and value.
    """
    frame = _as_bytes("frame", frame)
    n = len(frame)
    if n % BLE_SLOT_SIZE:
        raise ProtocolError(f"frame length must be a multiple of 3, got {n} bytes")
    out: list[BleCommand] = []
    for i in range(0, n, BLE_SLOT_SIZE):
        b1, b2, b3 = frame[i], frame[i + 1], frame[i + 2]
        if b1 == 0xFF:
            continue
        if b1 & 0xC2:
            raise ProtocolError(
                f"byte 1 of a slot must match 00GGGG0M: offset {i} is 0x{b1:02x}"
            )
        if b2 & 0xC0 != 0x40:
            raise ProtocolError(
                f"byte 2 of a slot must match 01AAAAAA: offset {i + 1} is 0x{b2:02x}"
            )
        if not b3 & 0x80:
            raise ProtocolError(
                f"byte 3 of a slot must match 1DDDDFFF: offset {i + 2} is 0x{b3:02x}"
            )
        out.append(
            _trusted_ble(b1 >> 2, b2 & 0x3F, bool(b1 & 1), (b3 >> 3) & 0x0F, b3 & 0x07,
                         frame[i : i + 3])
        )
    return out


def ble_to_chain(commands: Iterable[BleCommand]) -> dict[int, bytes]:
    """Chain bytes per chain, as the control unit makes them from BLE commands.

    Commands keep their order within each chain; chains appear in the order of
    their first command. A stop becomes the lone address byte.
    """
    per_chain: dict[int, list[bytes]] = {}
    for i, c in enumerate(commands):
        if not isinstance(c, BleCommand):
            raise ProtocolError(f"commands[{i}] must be a BleCommand, got {c!r}")
        if c.start:
            chain_bytes = bytes(((c.address << 1) | 1, c._ble_wire[2]))
        else:
            chain_bytes = bytes((c.address << 1,))
        per_chain.setdefault(c.chain, []).append(chain_bytes)
    return {g: b"".join(parts) for g, parts in per_chain.items()}


def _trusted_chain(a: int, s: bool, d: int, f: int) -> ChainCommand:
    """A ChainCommand from fields already known to be in range (decoders)."""
    c = object.__new__(ChainCommand)
    set_ = object.__setattr__
    set_(c, "address", a)
    set_(c, "start", s)
    set_(c, "duty", d)
    set_(c, "freq", f)
    set_(c, "_chain_wire", bytes(((a << 1) | 1, 0x80 | (d << 3) | f)) if s else bytes((a << 1,)))
    return c


def _trusted_ble(g: int, a: int, s: bool, d: int, f: int, wire: bytes) -> BleCommand:
    """A BleCommand from fields already known to be in range (decoders)."""
    c = object.__new__(BleCommand)
    set_ = object.__setattr__
    set_(c, "chain", g)
    set_(c, "address", a)
    set_(c, "start", s)
    set_(c, "duty", d)
    set_(c, "freq", f)
    set_(c, "_ble_wire", wire)
    return c


# --------------------------------------------------------------------------- BLE, JSON firmware


def _json_object(c: BleCommand) -> bytes:
    """The JSON object the study's host wrote for ``c`` (``json.dumps`` of its dict, key order kept)."""
    gid = c.chain * BLE_JSON_PER_CHAIN + c.address
    if c.start:
        return (f'{{"addr": {gid}, "mode": 1, "duty": {c.duty}, "freq": {c.freq >> 1}, '
                f'"wave": {c.freq & 1}}}').encode()
    return (f'{{"addr": {gid}, "mode": 0, "duty": 0, "freq": {_JSON_STOP_FREQ}, '
            f'"wave": {_JSON_STOP_WAVE}}}').encode()


def encode_ble_json(commands: Iterable[BleCommand], per_write: int = 1) -> list[bytes]:
    """BLE writes of the JSON control-unit firmware.

    ``{"addr": id, "mode": 1, "duty": d, "freq": f >> 1, "wave": f & 1}`` for a start
    with frequency index ``f`` (``id = 30 chain + address``), and for a stop
    ``{"addr": id, "mode": 0, "duty": 0, "freq": 2, "wave": 0}`` **twice**, exactly as
    the study's host code sent them (``json.dumps`` of the same dict). ``per_write``
    (1..7): objects per write, joined by ``"\n"`` (the firmware splits a write on
    newlines and executes at most 7); 1, the default, is what the study's host sent.
    An address >= 30 cannot be expressed (the firmware splits ids by 30) and an id
    >= 256 is ignored by the firmware: both raise :class:`ProtocolError`.
    """
    if type(per_write) is not int or not 1 <= per_write <= BLE_JSON_MAX_OBJECTS:
        per_write = _check_int("per_write", per_write, 1, BLE_JSON_MAX_OBJECTS)
    objs: list[bytes] = []
    for i, c in enumerate(commands):
        if not isinstance(c, BleCommand):
            raise ProtocolError(f"commands[{i}] must be a BleCommand, got {c!r}")
        if c.address >= BLE_JSON_PER_CHAIN:
            raise ProtocolError(
                f"address must be < {BLE_JSON_PER_CHAIN} for the JSON firmware (id = 30 chain + "
                f"address), got {c.address!r}"
            )
        if c.chain * BLE_JSON_PER_CHAIN + c.address >= _JSON_MAX_ADDR:
            raise ProtocolError(
                f"chain {c.chain} address {c.address} is id {c.chain * BLE_JSON_PER_CHAIN + c.address}; "
                f"the JSON firmware ignores ids >= {_JSON_MAX_ADDR}"
            )
        o = _json_object(c)
        objs.append(o)
        if not c.start:
            objs.append(o)
    if per_write == 1:
        return objs
    return [b"\n".join(objs[k : k + per_write]) for k in range(0, len(objs), per_write)]


class JsonAction(NamedTuple):
    """What the JSON control unit does with one object of a write (see :func:`decode_ble_json_write`).

    ``text``: the object as split from the write; ``chain`` and ``wire`` (the chain
    bytes it writes, ``b""`` when it writes nothing); ``command``: the
    :class:`BleCommand` those bytes are, or ``None`` when they are not a well-formed
    command (a duty >= 16 overflowing the data byte, a ``mode`` other than 0/1,
    an id >= 256); ``note`` says what was odd (``None`` for a plain command).
    """

    text: bytes
    chain: int
    wire: bytes
    command: BleCommand | None
    note: str | None


def _arduino_int(v: object) -> int:
    """ArduinoJson 6 ``as<int>()``: numbers truncated towards zero, bools 0/1, anything else 0.

    A number outside the 32-bit range reads as 0 (assumption: ArduinoJson's overflow check).
    """
    if isinstance(v, bool):
        return int(v)
    if isinstance(v, int):
        return v if -(2**31) <= v < 2**31 else 0
    if isinstance(v, float):
        if v != v or not -(2.0**31) <= v < 2.0**31:
            return 0
        return int(v)
    return 0


def _no_constant(name: str) -> object:
    raise ValueError(f"{name} is not JSON")


_JSON_DECODER = None


def decode_ble_json_write(payload: bytes) -> list[JsonAction]:
    """One write as the study's JSON control unit (VibraForge 84488ab) carries it out, object by object.

    As ``adafruit_esp32_ble_peripheral.ino`` does: the payload is cut at a NUL byte
    (it is copied into an Arduino ``String``), split on ``"\n"`` into at most 7 pieces
    (the rest of the write is dropped), empty pieces are skipped, and each other
    piece is parsed with ArduinoJson, whose errors are ignored: a piece that is not
    a JSON object reads as all fields 0, **a stop to id 0** (the chain-0 power
    converter). Missing keys read as 0; trailing text after the object is ignored.
    ``addr`` outside 0..255 writes nothing. Chain ``addr // 30``, address
    ``addr % 30``; ``mode == 1`` writes the address byte ``(address << 1) + 1`` and
    the data byte ``(128 + (duty << 3) + (freq << 1) + wave) & 0xFF`` (not masked:
    a duty of 16 or more overflows into other fields); any other ``mode`` writes the
    one byte ``((address << 1) + mode) & 0xFF``.
    """
    import json

    global _JSON_DECODER
    if _JSON_DECODER is None:
        _JSON_DECODER = json.JSONDecoder(parse_constant=_no_constant)
    raw = _as_bytes("payload", payload)
    nul = raw.find(0)
    if nul >= 0:
        raw = raw[:nul]
    pieces: list[bytes] = []
    start, n = 0, len(raw)
    while start < n and len(pieces) < BLE_JSON_MAX_OBJECTS:
        end = raw.find(b"\n", start)
        if end < 0:
            end = n
        pieces.append(raw[start:end])
        start = end + 1
    out: list[JsonAction] = []
    for piece in pieces:
        if not piece:
            continue
        note = None
        try:
            text = piece.decode("latin-1")
            obj, _ = _JSON_DECODER.raw_decode(text, len(text) - len(text.lstrip(" \t\r")))
        except ValueError:
            obj, note = {}, "not JSON: read as all fields 0 (a stop to id 0)"
        if not isinstance(obj, dict):
            obj, note = {}, note or "not a JSON object: read as all fields 0 (a stop to id 0)"
        addr, mode, duty, freq, wave = (_arduino_int(obj.get(k)) for k in _JSON_KEYS)
        if not 0 <= addr < _JSON_MAX_ADDR:
            out.append(JsonAction(piece, -1, b"", None, f"addr {addr} is not in 0..255: nothing written"))
            continue
        chain, address = divmod(addr, BLE_JSON_PER_CHAIN)
        if mode == 1:
            b0 = ((address << 1) + 1) & 0xFF
            b1 = (128 + (duty << 3) + (freq << 1) + wave) & 0xFF
            wire = bytes((b0, b1))
            ok = 0 <= duty <= MAX_DUTY and 0 <= freq <= 3 and 0 <= wave <= 1
            cmd = BleCommand(chain, address, True, duty, (freq << 1) | wave) if ok else None
            if not ok:
                note = note or f"duty {duty}, freq {freq}, wave {wave} overflow the data byte: 0x{b1:02x}"
        else:
            wire = bytes((((address << 1) + mode) & 0xFF,))
            cmd = BleCommand(chain, address, False) if mode == 0 else None
            if mode != 0:
                note = note or f"mode {mode} is neither 0 nor 1: the byte 0x{wire[0]:02x} is written"
        out.append(JsonAction(piece, chain, wire, cmd, note))
    return out


def decode_ble_json(payload: bytes) -> BleCommand:
    """Parse one JSON-firmware write into the command the control unit carries out.

    Strict: one JSON object with exactly the keys ``addr``, ``mode``, ``duty``,
    ``freq``, ``wave`` (integers; ``addr`` 0..479, ``mode`` 0/1, ``duty`` 0..15,
    ``freq`` 0..3, ``wave`` 0/1); anything else raises :class:`ProtocolError`
    naming the field and the value. A stop (``mode`` 0) ignores the other fields.
    """
    import json

    raw = _as_bytes("payload", payload)
    try:
        obj = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as err:
        raise ProtocolError(f"payload is not one JSON object: {raw[:80]!r} ({err})") from None
    if not isinstance(obj, dict):
        raise ProtocolError(f"payload must be a JSON object, got {obj!r}")
    keys = tuple(obj)
    if set(keys) != set(_JSON_KEYS):
        raise ProtocolError(f"payload keys must be {', '.join(_JSON_KEYS)}; got {', '.join(keys)}")
    gid = _check_int("addr", obj["addr"], 0, (MAX_CHAIN + 1) * BLE_JSON_PER_CHAIN - 1)
    mode = _check_int("mode", obj["mode"], 0, 1)
    duty = _check_int("duty", obj["duty"], 0, MAX_DUTY)
    freq = _check_int("freq", obj["freq"], 0, MAX_FREQ >> 1)
    wave = _check_int("wave", obj["wave"], 0, 1)
    chain, address = divmod(gid, BLE_JSON_PER_CHAIN)
    if not mode:
        return BleCommand(chain, address, False)
    return BleCommand(chain, address, True, duty, (freq << 1) | wave)


# --------------------------------------------------------------------------- firmware


@dataclass(frozen=True)
class FirmwareProfile:
    """What a vest's firmware (control unit and units) makes of the bytes, and how the host should drive it.

    Units: ``frequencies_hz``: nominal frequency per 3-bit index 0..7 (as the
    firmware's comments name them); ``measured_frequencies_hz``: what the unit's timer
    settings give (computed from them, not measured on a board); ``waveforms``: the
    waveform per index (``"square"``/``"sine"``) when the unit reads a waveform bit,
    else ``None`` (square only); ``duty_fraction``: on-time per level 0..15 as a
    fraction of the half period; ``address_clears_pending``: whether an address byte
    forwarded to a farther unit clears this unit's pending start (the resync rule).
    ``max_units_per_chain``: units one chain may carry (the paper: 20).

    Control unit: ``max_chains``: chains its firmware can address (0..max_chains-1);
    ``board``: the board and where that limit comes from; ``sequential_chains``: the
    chains are written one after another (every published control unit bit-bangs them
    with EspSoftwareSerial, interrupts off, ``write()`` returning when the bytes are
    out), not in parallel; ``ble_protocol`` (one of
    :data:`BLE_PROTOCOLS`), ``ble_name`` and ``ble_service_uuid``: what it reads over BLE
    and advertises; ``json_max_objects``: JSON objects it executes per write.

    Host: ``keepalive_hz``: the :class:`~aerohaptix.vest.Vest`'s default keep-alive
    rate; ``changes_only``: the host writes only changes, as the study's host did
    (no stop-all at open, at close a stop only to what runs, start-up units left on,
    commands in layout order).
    """

    name: str
    frequencies_hz: tuple[float, ...]
    measured_frequencies_hz: tuple[float, ...]
    duty_fraction: tuple[float, ...]
    max_units_per_chain: int = 20
    max_chains: int = MAX_CHAIN + 1
    doc: str = ""
    ble_protocol: str = "slots"
    ble_name: str = BLE_DEFAULT_NAME
    ble_service_uuid: str = BLE_SERVICE_UUID
    waveforms: tuple[str, ...] | None = None
    address_clears_pending: bool = True
    board: str = ""
    json_max_objects: int = 0
    keepalive_hz: float = 2.0
    changes_only: bool = False
    sequential_chains: bool = True

    def __post_init__(self) -> None:
        for fname, n in (
            ("frequencies_hz", MAX_FREQ + 1),
            ("measured_frequencies_hz", MAX_FREQ + 1),
            ("duty_fraction", MAX_DUTY + 1),
        ):
            v = tuple(float(x) for x in getattr(self, fname))
            if len(v) != n or not all(math.isfinite(x) for x in v):
                raise ProtocolError(f"{fname} must be {n} finite numbers, got {v!r}")
            object.__setattr__(self, fname, v)
        if not all(0.0 <= x <= 1.0 for x in self.duty_fraction):
            raise ProtocolError(f"duty_fraction must lie in 0..1, got {self.duty_fraction!r}")
        if self.waveforms is not None and (
            len(self.waveforms) != MAX_FREQ + 1 or not set(self.waveforms) <= {"square", "sine"}
        ):
            raise ProtocolError(f"waveforms must be 8 of 'square'/'sine' or None, got {self.waveforms!r}")
        _check_int("max_units_per_chain", self.max_units_per_chain, 1, MAX_ADDRESS + 1)
        _check_int("max_chains", self.max_chains, 1, MAX_CHAIN + 1)
        _check_int("json_max_objects", self.json_max_objects, 0, BLE_JSON_MAX_OBJECTS)
        if self.ble_protocol not in BLE_PROTOCOLS:
            raise ProtocolError(f"ble_protocol must be one of {BLE_PROTOCOLS}, got {self.ble_protocol!r}")
        if not 0.0 <= float(self.keepalive_hz) < float("inf"):
            raise ProtocolError(f"keepalive_hz must be a finite number >= 0, got {self.keepalive_hz!r}")

    def frequency(self, index: int, *, measured: bool = False) -> float:
        """Frequency in Hz of frequency index ``index`` (0..7)."""
        i = _check_int("freq", index, 0, MAX_FREQ)
        return (self.measured_frequencies_hz if measured else self.frequencies_hz)[i]

    def waveform(self, index: int) -> str:
        """The waveform frequency index ``index`` (0..7) drives: ``"square"`` or ``"sine"``."""
        i = _check_int("freq", index, 0, MAX_FREQ)
        return "square" if self.waveforms is None else self.waveforms[i]


def _geometric(lo: float, hi: float, n: int) -> tuple[float, ...]:
    return tuple(lo * (hi / lo) ** (k / (n - 1)) for k in range(n))


# The units of VibraForge 8f9d421 (Vibration_Unit.c, since f7a058f): Timer2 at Fosc/4 = 8 MHz,
# prescaler 1:16, a 32-tick cycle: f = 8 MHz / (16 (PR2 + 1) 32); on for `duty` ticks of each
# 16-tick half.
_FOSC4_HZ = 8_000_000.0
_V1_PR2 = (127, 107, 91, 78, 66, 56, 48, 40)
# The study's units (receive_main.c @ 84488ab): PR2 per 2-bit frequency, "for 90, 140, 180 240hz";
# square: prescaler 1:16 (T2CON 0b110), a 31-tick cycle; sine: prescaler 1:4 (T2CON 0b101), 128 steps.
_STUDY_PR2 = (173, 111, 92, 64)
_STUDY_NOMINAL_HZ = (90.0, 140.0, 180.0, 240.0)


def _study_hz(index: int) -> float:
    pr = _STUDY_PR2[index >> 1]
    if index & 1:  # sine
        return round(_FOSC4_HZ / (4 * (pr + 1) * 128), 1)
    return round(_FOSC4_HZ / (16 * (pr + 1) * 31), 1)


FIRMWARE_V1 = FirmwareProfile(
    name="v1",
    frequencies_hz=(123.0, 145.0, 170.0, 200.0, 235.0, 275.0, 322.0, 384.0),
    measured_frequencies_hz=tuple(round(_FOSC4_HZ / (16 * (pr + 1) * 32), 1) for pr in _V1_PR2),
    duty_fraction=tuple(d / 16 for d in range(16)),
    max_units_per_chain=20,
    max_chains=8,
    board="an 8-chain control unit speaking slots: the aerohaptix firmware (firmware/control-unit) "
          "on a Feather ESP32 (the toolkit's own slots firmware addresses chains 0..3 only: v1-toolkit)",
    doc=(
        "v1 units (VibraForge 8f9d421 Vibration_Unit.c): frequency index 0..7 = 123..384 Hz "
        "nominal (the timer settings give 122..381 Hz); duty 0..15 is the on-time of each "
        "half period in 16ths (duty/16); 0 is silent; a forwarded address byte clears a "
        "pending start. Slots over BLE, 8 chains."
    ),
)

FIRMWARE_V1_TOOLKIT = FirmwareProfile(
    name="v1-toolkit",
    frequencies_hz=FIRMWARE_V1.frequencies_hz,
    measured_frequencies_hz=FIRMWARE_V1.measured_frequencies_hz,
    duty_fraction=FIRMWARE_V1.duty_fraction,
    max_units_per_chain=20,
    max_chains=4,
    board="the toolkit's slots control unit, VibraForge 8f9d421 BLE_peripheral_QTPyS3.ino and "
          "BLE_peripheral_ESP32V2.ino: serial_group[4] indexed by the unbounded chain field",
    doc="v1 units behind the lab's published slots control-unit firmware (QT Py ESP32-S3): chains 0..3.",
)

FIRMWARE_V1_JSON = FirmwareProfile(
    name="v1-json",
    frequencies_hz=tuple(_STUDY_NOMINAL_HZ[i >> 1] for i in range(8)),
    measured_frequencies_hz=tuple(_study_hz(i) for i in range(8)),
    waveforms=tuple("sine" if i & 1 else "square" for i in range(8)),
    # square drive: a 31-tick cycle, on for `duty` ticks of each half (15 and 16 ticks): 2 duty / 31
    duty_fraction=tuple(2 * d / 31 for d in range(16)),
    address_clears_pending=False,
    max_units_per_chain=20,
    max_chains=8,
    ble_protocol="json",
    ble_name=BLE_JSON_NAME,
    ble_service_uuid=BLE_JSON_SERVICE_UUID,
    json_max_objects=BLE_JSON_MAX_OBJECTS,
    keepalive_hz=0.0,
    changes_only=True,
    board="Adafruit Feather ESP32 (VibraForge 84488ab adafruit_esp32_ble_peripheral.ino): 8 "
          "EspSoftwareSerial chains on pins 26, 25, 5, 19, 21, 14, 32, 15",
    doc=(
        "The vest as the paper's study flew it (VibraForge 84488ab): the control unit reads "
        "JSON objects (advertised as FEATHER_ESP32, service ...0597; ids split by 30, ids < "
        "256) and the units (receive_main.c) read the data byte's bit 0 as the waveform "
        "(0 square, 1 sine), bits 2..1 as the frequency (PR2 173/111/92/64, commented "
        "90/140/180/240 Hz; the timer gives square 92.7/144.0/173.4/248.0 Hz, sine "
        "89.8/139.5/168.0/240.4 Hz) and bits 6..3 as the duty (square: on 2 duty / 31 of the "
        "period); a forwarded address byte does NOT clear a pending start. Frequency index = "
        "freq << 1 | wave: the study's 'freq': 2, 'wave': 0 is index 4 (square, 180 Hz "
        "nominal, 173.4 Hz from the timer)."
    ),
)

_V2_FREQS = tuple(round(f, 1) for f in _geometric(116.0, 357.0, 8))

FIRMWARE_V2 = FirmwareProfile(
    name="v2",
    frequencies_hz=_V2_FREQS,
    measured_frequencies_hz=_V2_FREQS,
    duty_fraction=tuple(
        p / 100 for p in (0, 1, 2, 3, 5, 6, 9, 12, 16, 21, 27, 35, 46, 59, 77, 99)
    ),
    max_units_per_chain=20,
    max_chains=8,
    board=FIRMWARE_V1.board,
    doc=(
        "The toolkit's 2025 firmware branch: exponential duty table (percent of the "
        "half period 0, 1, 2, 3, 5, 6, 9, 12, 16, 21, 27, 35, 46, 59, 77, 99). Only "
        "the frequency range (about 116..357 Hz) is published; the 8 values here are "
        "a geometric interpolation between those ends and are APPROXIMATE, both "
        "nominal and 'measured'."
    ),
)

FIRMWARE_PROFILES: dict[str, FirmwareProfile] = {
    "v1": FIRMWARE_V1, "v1-json": FIRMWARE_V1_JSON, "v1-toolkit": FIRMWARE_V1_TOOLKIT, "v2": FIRMWARE_V2,
}


def firmware_profile(name: str = "v1") -> FirmwareProfile:
    """The firmware profile called ``name``: "v1" (default), "v1-json" (the study's), "v1-toolkit" or "v2"."""
    try:
        return FIRMWARE_PROFILES[name]
    except (KeyError, TypeError):
        known = ", ".join(repr(k) for k in FIRMWARE_PROFILES)
        raise ProtocolError(f"unknown firmware {name!r}; known: {known}") from None
