"""A virtual vest: an event-driven emulator of the control unit and its chains.

The emulator follows the unit firmware's five rules byte for byte (see
``docs/vest.md``):

1. a byte with wrong (even) parity is dropped silently;
2. an address byte with address != 0 is sent on with the address decreased by one
   (parity recomputed); it clears a pending start where the firmware profile says
   so (``address_clears_pending``: the units since ed6a47d do, the study's
   ``receive_main.c`` at 84488ab does not);
3. an address byte with address 0 is for this unit: stop switches the motor off
   (and clears a pending start), start arms the unit;
4. a data byte reaching a unit that is not armed is sent on unchanged;
5. a data byte reaching an armed unit sets duty and frequency, runs the motor
   and disarms.

Timing: each chain is its own 115200-baud 8E1 UART line (11 bit-times,
:data:`~aerohaptix.protocol.BYTE_TIME_S` per byte). The control unit writes the
chains one after another (``sequential_chains`` of the profile: it bit-bangs them
with EspSoftwareSerial, interrupts off, so a command's bytes start when the
previous command's are out, whatever the chain); raw chain input
(:meth:`VirtualVest.receive_chain`, a USB adapter per chain) runs per line. A unit
acts on (and forwards) a byte only once it has received it whole, plus a
per-hop processing delay :data:`HOP_PROCESSING_S`. Time is simulated: nothing
sleeps, the caller says when bytes arrive.

Two engines compute the same thing. The byte-level engine walks every byte
through every hop (with fault injection: parity errors, lost bytes, or an
arbitrary corrupting callable). When there are no faults and no unit of the
chain is armed, a well-formed command's outcome is known in closed form (only
its target unit acts, at a time given by its address), so the emulator uses
that fast path; the tests check that both engines agree. The
:class:`VirtualTransport` also skips the BLE bytes for valid
:class:`~aerohaptix.protocol.BleCommand` objects: it hands their decoded slots
to the emulator instead of encoding frames only to parse them again (same
reports; the tests check this against the encoded route too).
"""

from __future__ import annotations

import contextlib
import math
import random
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np

from aerohaptix.protocol import (
    BLE_JSON_MAX_OBJECTS,
    BLE_PER_WRITE_DEFAULT,
    BLE_PROTOCOLS,
    BLE_SLOT_SIZE,
    BLE_SLOTS,
    BYTE_TIME_S,
    MAX_ADDRESS,
    MAX_CHAIN,
    BleCommand,
    ChainCommand,
    FirmwareProfile,
    decode_ble_json_write,
    encode_ble,
    encode_ble_json,
    firmware_profile,
)
from aerohaptix.vest.transports.base import Transport, TransportError

if TYPE_CHECKING:
    from aerohaptix.vest.layout import Layout

__all__ = [
    "BLE_LATENCY_S",
    "HOP_PROCESSING_S",
    "CommandReport",
    "EmulatorReport",
    "UnitEvent",
    "UnitState",
    "VirtualTransport",
    "VirtualVest",
    "wire_symbol",
]

HOP_PROCESSING_S = 29.5e-6
"""Per-hop processing delay of a unit, calibrated so that one hop (one byte time,
95.5 us, plus this) is the 125 us per hop the paper measured (2.5 ms for 20 units)."""

BLE_LATENCY_S = 0.014
"""Bluetooth LE latency from the host's write to the control unit (the paper's
measured 14 ms)."""

_PARITY = bytes(bin(b).count("1") & 1 for b in range(256))


def wire_symbol(byte: int, *, parity_ok: bool = True) -> int:
    """The 9-bit symbol of ``byte`` on the wire: data bits plus the parity bit at bit 8.

    This is what a corrupting callable given to :class:`VirtualVest` receives and
    returns; ``parity_ok=False`` gives the symbol with a wrong parity bit.
    """
    p = _PARITY[byte & 0xFF] ^ (0 if parity_ok else 1)
    return (byte & 0xFF) | (p << 8)


class UnitState(NamedTuple):
    """What one vibration unit is doing: the motor, its duty and frequency, armed."""

    running: bool
    duty: int
    freq: int
    armed: bool


class UnitEvent(NamedTuple):
    """A unit acted on a byte at ``time``.

    ``kind``: ``"arm"`` (a start addressed to it), ``"run"`` (its data byte:
    duty and frequency applied), ``"stop"`` (a stop addressed to it) or
    ``"clear"`` (an armed unit forgot its pending start because an address byte
    for a farther unit passed). ``state`` is the unit's state after the act.
    """

    chain: int
    address: int
    time: float
    state: UnitState
    kind: str


@dataclass(frozen=True, slots=True)
class CommandReport:
    """What became of one command (or, for raw chain input, one group of bytes).

    ``command`` is the BLE command, the chain command parsed from raw bytes, or
    ``None`` for bytes that do not form a command. ``received_at``: when the
    control unit got it; ``sent_at``: when its first byte started on the line.
    """

    chain: int
    command: BleCommand | ChainCommand | None
    data: bytes
    received_at: float
    sent_at: float
    events: tuple[UnitEvent, ...]

    @property
    def applied_at(self) -> float | None:
        """When the target unit carried the command out (``None`` if it never did)."""
        t = None
        for e in self.events:
            if e.kind in ("run", "stop"):
                t = e.time if t is None or e.time > t else t
        return t


@dataclass(frozen=True, slots=True)
class EmulatorReport:
    """The result of one input to the emulator (or one transport send).

    ``t``: when the input was handed over; ``rejected``: why the control unit
    ignored the input (``None`` if it did not); ``dropped_bytes``: bytes lost or
    dropped for parity on the chains.
    """

    t: float
    commands: tuple[CommandReport, ...]
    rejected: str | None = None
    dropped_bytes: int = 0
    notes: tuple[str, ...] = ()
    """What the control unit did that was not a plain command (the JSON firmware's garbage rules)."""

    @property
    def events(self) -> list[UnitEvent]:
        """Every unit event of this input, in time order."""
        out = [e for c in self.commands for e in c.events]
        out.sort(key=lambda e: e.time)
        return out

    @property
    def finished_at(self) -> float | None:
        """Time of the last unit event (``None`` if no unit acted)."""
        t = None
        for c in self.commands:  # max() over the times, without building a list each frame
            for e in c.events:
                x = e.time
                if t is None or x > t:
                    t = x
        return t

    def latencies(self) -> list[float | None]:
        """Per command: time from :attr:`t` until its target unit carried it out."""
        return [None if (a := c.applied_at) is None else a - self.t for c in self.commands]

    @staticmethod
    def merge(t: float, reports: Iterable[EmulatorReport]) -> EmulatorReport:
        """One report for several inputs handed over from time ``t`` on."""
        reports = list(reports)
        rejected = "; ".join(r.rejected for r in reports if r.rejected) or None
        return EmulatorReport(
            t=t,
            commands=tuple(c for r in reports for c in r.commands),
            rejected=rejected,
            dropped_bytes=sum(r.dropped_bytes for r in reports),
            notes=tuple(n for r in reports for n in r.notes),
        )


Corruptor = Callable[[int, int, int], "int | None"]
"""``corrupt(chain, hop, symbol) -> symbol | None``: called for every byte about to be
received by unit ``hop``; return the (possibly altered) 9-bit symbol, or ``None`` to
lose the byte."""


class _Chain:
    """One UART line and its units, as parallel lists (fast to update)."""

    __slots__ = ("armed", "armed_count", "duty", "freq", "line_busy", "n", "running", "tx_busy")

    def __init__(self, n: int) -> None:
        self.n = n
        self.running = [False] * n
        self.duty = [0] * n
        self.freq = [0] * n
        self.armed = [False] * n
        self.armed_count = 0
        self.tx_busy = [0.0] * n
        self.line_busy = 0.0

    def state(self, k: int) -> UnitState:
        return UnitState(self.running[k], self.duty[k], self.freq[k], self.armed[k])


class VirtualVest:
    """The control unit and its chains of vibration units, emulated.

    ``units_per_chain``: an int (the same number on every chain in ``chains``),
    a sequence (units of chain 0, 1, ...) or a mapping chain -> units. Chains not
    listed have no units: bytes sent there are lost, as on an empty connector.
    Build one from a vest description with :meth:`from_layout`.

    Faults (all seeded by ``seed``, an int or a numpy ``Generator``):
    ``parity_error_rate`` and ``loss_rate`` are per byte and per hop;
    ``corrupt`` is an explicit ``corrupt(chain, hop, symbol)`` callable (see
    :data:`Corruptor`), applied before the random faults.

    ``watchdog_s``: the aerohaptix control-unit firmware's dead-man timer
    (``firmware/control-unit``): while any unit was last told to start, or since
    boot until the first sweep (units may still run from before a reset), no
    write for this long stops every address (0..63) on every chain, twice, as
    that firmware does. The emulator starts as a control unit that has just
    booted: its boot sweep is taken as done before time 0 (the units start off).
    ``None`` (default): the authors' firmware, which has none. Simulated time
    passes on inputs and on :meth:`advance`.
    """

    def __init__(
        self,
        units_per_chain: int | Sequence[int] | Mapping[int, int] = 20,
        *,
        chains: Iterable[int] | None = None,
        firmware: str | FirmwareProfile = "v1",
        hop_processing_s: float = HOP_PROCESSING_S,
        parity_error_rate: float = 0.0,
        loss_rate: float = 0.0,
        corrupt: Corruptor | None = None,
        seed: int | np.random.Generator | None = None,
        byte_level: bool = False,
        watchdog_s: float | None = None,
    ) -> None:
        self.firmware = (
            firmware if isinstance(firmware, FirmwareProfile) else firmware_profile(firmware)
        )
        if isinstance(units_per_chain, Mapping):
            counts = dict(units_per_chain)
            if chains is not None:
                raise ValueError("chains= is only for an int units_per_chain")
        elif isinstance(units_per_chain, int | np.integer):
            ids = range(MAX_CHAIN + 1) if chains is None else chains
            counts = {int(c): int(units_per_chain) for c in ids}
        else:
            if chains is not None:
                raise ValueError("chains= is only for an int units_per_chain")
            counts = dict(enumerate(int(n) for n in units_per_chain))
        self._chains: dict[int, _Chain] = {}
        for c, n in counts.items():
            if isinstance(c, bool) or not isinstance(c, int | np.integer) or not 0 <= c <= MAX_CHAIN:
                raise ValueError(f"chain must be an integer in 0..{MAX_CHAIN}, got {c!r}")
            if isinstance(n, bool) or not isinstance(n, int | np.integer) or not 0 <= n <= MAX_ADDRESS + 1:
                raise ValueError(
                    f"units on chain {c} must be an integer in 0..{MAX_ADDRESS + 1}, got {n!r}"
                )
            self._chains[int(c)] = _Chain(int(n))
        for name, rate in (("parity_error_rate", parity_error_rate), ("loss_rate", loss_rate)):
            if not 0.0 <= float(rate) <= 1.0:
                raise ValueError(f"{name} must be in 0..1, got {rate!r}")
        if not 0.0 <= float(hop_processing_s) < 1.0:
            raise ValueError(f"hop_processing_s must be in 0..1 s, got {hop_processing_s!r}")
        self.hop_processing_s = float(hop_processing_s)
        self.parity_error_rate = float(parity_error_rate)
        self.loss_rate = float(loss_rate)
        self.corrupt = corrupt
        self.byte_level = bool(byte_level)
        if isinstance(seed, np.random.Generator):
            self._rand: Callable[[], float] = seed.random
        else:
            self._rand = random.Random(seed).random
        self._line_busy: dict[int, float] = {}  # by chain, and -1: the control unit's own timeline
        self._sequential = bool(self.firmware.sequential_chains)
        self.now = 0.0
        """The latest input time seen; inputs may not go back before it."""
        self._lock = threading.RLock()  # re-entrant: a signal handler may send mid-send
        self._init_watchdog(watchdog_s)

    # ------------------------------------------------------------------ building

    @classmethod
    def from_layout(cls, layout: Layout, **options: Any) -> VirtualVest:
        """An emulator with the chains a layout uses: units = max address + 1 per chain.

        Start-up units (e.g. power converters) count. The firmware defaults to the
        layout's; ``options`` go to the constructor.
        """
        counts: dict[int, int] = {}
        for a in layout.actuators:
            counts[a.chain] = max(counts.get(a.chain, 0), a.address + 1)
        for s in getattr(layout, "startup", ()) or ():
            c, addr = _startup_field(s, "chain"), _startup_field(s, "address")
            counts[c] = max(counts.get(c, 0), addr + 1)
        options.setdefault("firmware", getattr(layout, "firmware", "v1") or "v1")
        return cls(counts, **options)

    # ------------------------------------------------------------------ inspection

    @property
    def chains(self) -> dict[int, int]:
        """Units per chain, by chain id."""
        return {c: ch.n for c, ch in self._chains.items()}

    @property
    def faults(self) -> bool:
        """Whether any fault injection is active."""
        return self.corrupt is not None or self.parity_error_rate > 0 or self.loss_rate > 0

    def unit(self, chain: int, address: int) -> UnitState:
        """The state of unit ``address`` on ``chain`` (after every byte sent so far)."""
        ch = self._chains.get(chain)
        if ch is None:
            raise ValueError(f"chain {chain!r} has no units (chains: {sorted(self._chains)})")
        if not isinstance(address, int | np.integer) or not 0 <= address < ch.n:
            raise ValueError(f"address must be in 0..{ch.n - 1} on chain {chain}, got {address!r}")
        return ch.state(int(address))

    def snapshot(self) -> dict[tuple[int, int], UnitState]:
        """Every unit's state, keyed by (chain, address)."""
        return {(c, k): ch.state(k) for c, ch in self._chains.items() for k in range(ch.n)}

    def running(self) -> dict[tuple[int, int], UnitState]:
        """The units whose motor is on, keyed by (chain, address)."""
        return {
            (c, k): ch.state(k)
            for c, ch in self._chains.items()
            for k in range(ch.n)
            if ch.running[k]
        }

    def reset(self) -> None:
        """Power-cycle: every unit stopped and disarmed, lines idle, clock kept."""
        with self._lock:
            for c, ch in list(self._chains.items()):
                self._chains[c] = _Chain(ch.n)
            self._line_busy.clear()

    # ------------------------------------------------------------------ inputs

    def receive_ble(self, frame: bytes, t: float | None = None) -> EmulatorReport:
        """The control unit receives one BLE write at time ``t`` (default: :attr:`now`).

        As the firmware does: a length that is not a multiple of 3 rejects the
        whole write (nothing is sent; ``report.rejected`` says why), a slot whose
        first byte is 0xFF is skipped, and every other slot's fields are taken by
        bit masks (``00GGGG0M 01AAAAAA 1DDDDFFF``) and queued on its chain.
        """
        data = bytes(frame)
        with self._lock:
            t = self._advance(t)
            if len(data) % BLE_SLOT_SIZE:
                return EmulatorReport(
                    t, (), rejected=f"length {len(data)} is not a multiple of 3"
                )
            items: list[tuple[int, BleCommand, bytes]] = []
            for i in range(0, len(data), BLE_SLOT_SIZE):
                b1 = data[i]
                if b1 == 0xFF:
                    continue
                b2, b3 = data[i + 1], data[i + 2]
                chain = (b1 >> 2) & 0x0F
                address = b2 & 0x3F
                start = bool(b1 & 1)
                cmd = _ble_command(chain, address, start, (b3 >> 3) & 0x0F, b3 & 0x07)
                wire = bytes(((address << 1) | 1, 0x80 | (b3 & 0x7F))) if start else bytes(
                    (address << 1,)
                )
                items.append((chain, cmd, wire))
            if self.watchdog_s is not None:
                self._feed_watchdog(items, t)
            reports: list[CommandReport] = []
            dropped = self._dispatch(items, t, reports)
            return _emulator_report(t, tuple(reports), None, dropped)

    def receive_ble_json(self, payload: bytes, t: float | None = None) -> EmulatorReport:
        """The study's JSON control unit (VibraForge 84488ab) receives one BLE write at ``t``.

        Byte for byte as that firmware does (:func:`~aerohaptix.protocol.decode_ble_json_write`):
        up to 7 newline-separated objects, the rest dropped; each object's bytes written
        to chain ``addr // 30``, one object after the other; a piece that is not a JSON
        object becomes a stop to id 0 and an ``addr`` outside 0..255 writes nothing
        (``report.notes`` says so). Bytes for a chain without units are lost.
        """
        data = bytes(payload)
        with self._lock:
            t = self._advance(t)
            actions = _JSON_WRITES.get(data)
            if actions is None:  # the same payloads come again and again: parse each once
                actions = decode_ble_json_write(data)
                if len(_JSON_WRITES) >= _SLOTS_MAX:
                    _JSON_WRITES.clear()
                _JSON_WRITES[data] = actions
            items: list[tuple[int, BleCommand, bytes]] = []
            notes: list[str] = []
            reports: list[CommandReport] = []
            fed: list[tuple[int, BleCommand, bytes]] = []
            dropped = 0
            for act in actions:
                if act.note is not None:
                    notes.append(f"{act.text[:60]!r}: {act.note}")
                if not act.wire:
                    continue
                if act.command is None:  # not a well-formed command: its bytes through the byte engine
                    if items:
                        dropped += self._dispatch(items, t, reports)
                        items = []
                    rep, d = self._send_bytes(act.chain, None, act.wire, t)
                    reports.append(rep)
                    dropped += d
                    continue
                items.append((act.chain, act.command, act.wire))
                fed.append(items[-1])
            if self.watchdog_s is not None:  # any write feeds the timer (a bare "\n" is the heartbeat)
                self._feed_watchdog(fed, t)
            if items:
                dropped += self._dispatch(items, t, reports)
            rejected = None if actions else "empty write: nothing to execute"
            return EmulatorReport(t, tuple(reports), rejected, dropped, tuple(notes))

    def _receive_write(
        self, items: Sequence[tuple[int, BleCommand, bytes]], t: float, reports: list[CommandReport]
    ) -> int:
        """One BLE write of already decoded slots (``(chain, command, chain bytes)``) at ``t``.

        What :meth:`receive_ble` does after its decoding step (the reports are
        appended to ``reports``; returns the bytes dropped): the
        :class:`VirtualTransport` uses it for writes made of valid
        :class:`BleCommand` objects, whose slots it decodes once and caches
        (:func:`_decode_slot`) instead of encoding a frame only to parse it again.
        """
        with self._lock:
            t = self._advance(t)
            if self.watchdog_s is not None:
                self._feed_watchdog(items, t)
            return self._dispatch(items, t, reports)

    def receive_chain(
        self, chain: int, data: bytes | Sequence[int], t: float | None = None
    ) -> EmulatorReport:
        """Raw bytes put on ``chain``'s line at time ``t`` (e.g. from a serial adapter).

        Any bytes are accepted (the units cope with anything); the report groups
        them into commands where they form one (a start's address byte with the
        data byte after it, or a stop), else into single-byte items.
        """
        if isinstance(chain, bool) or not isinstance(chain, int | np.integer) or not 0 <= chain <= MAX_CHAIN:
            raise ValueError(f"chain must be an integer in 0..{MAX_CHAIN}, got {chain!r}")
        raw = bytes(data)
        with self._lock:
            t = self._advance(t)
            reports: list[CommandReport] = []
            dropped = 0
            for cmd, part in _group_chain_bytes(raw):
                rep, d = self._send_bytes(int(chain), cmd, part, t, via_cu=False)
                reports.append(rep)
                dropped += d
            return EmulatorReport(t, tuple(reports), None, dropped)

    def _advance(self, t: float | None) -> float:
        if t is None:
            return self.now
        t = float(t)
        if t < self.now - 1e-12:
            raise ValueError(f"time went backwards: t={t!r} is before the last input {self.now!r}")
        if self.watchdog_s is not None and (self._cu_running or self._cu_unknown):
            self._check_watchdog(t)
        self.now = max(self.now, t)
        return t

    # ------------------------------------------------------------------ watchdog (issue 13)
    # The aerohaptix firmware's dead-man timer and stop-on-disconnect, mirrored from
    # firmware/control-unit/src/cu_core.c (the tests run both on the same inputs).

    def _init_watchdog(self, watchdog_s: float | None) -> None:
        if watchdog_s is not None and not 0.0 < float(watchdog_s) < float("inf"):
            raise ValueError(f"watchdog_s must be a positive number of seconds or None, got {watchdog_s!r}")
        self.watchdog_s = None if watchdog_s is None else float(watchdog_s)
        self.watchdog_trips = 0
        """Stop-alls made by the dead-man timer so far."""
        self.watchdog_reports: deque[EmulatorReport] = deque(maxlen=16)
        """The reports of the latest stop-alls (dead-man timer and disconnects)."""
        self._cu_last_write = 0.0
        self._cu_running: set[tuple[int, int]] = set()
        # Armed from boot until the first sweep: units may run from before a reset.
        self._cu_unknown = self.watchdog_s is not None

    def _feed_watchdog(self, items: Iterable[tuple[int, BleCommand, bytes]], t: float) -> None:
        """An accepted write at ``t``: what the control unit believes runs, and the timer fed."""
        self._cu_last_write = t
        run = self._cu_running
        for chain, cmd, _ in items:
            key = (chain, cmd.address)
            if cmd.start:
                run.add(key)
            else:
                run.discard(key)

    def _check_watchdog(self, t: float) -> None:
        assert self.watchdog_s is not None
        due = self._cu_last_write + self.watchdog_s
        if t >= due:
            self.watchdog_trips += 1
            self._stop_every_chain(max(due, self.now))

    def _stop_every_chain(self, t: float) -> EmulatorReport:
        """Stops for every address (0..63) on every chain, twice (``cu_stop_all``), chain by chain."""
        items = [
            (chain, _ble_command(chain, a, False, 0, 0), bytes((a << 1,)))
            for chain in sorted(self._chains)
            for _ in range(2)  # CU_STOP_REPEATS
            for a in range(MAX_ADDRESS + 1)
        ]
        reports: list[CommandReport] = []
        dropped = self._dispatch(items, t, reports)
        self._cu_running.clear()
        self._cu_unknown = False
        report = _emulator_report(t, tuple(reports), None, dropped)
        self.watchdog_reports.append(report)
        return report

    def advance(self, t: float) -> None:
        """Let simulated time pass to ``t`` with no input (the dead-man timer may fire)."""
        with self._lock:
            self._advance(t)

    def disconnect(self, t: float | None = None) -> EmulatorReport:
        """The central disconnected at ``t``: the aerohaptix firmware stops every chain."""
        with self._lock:
            return self._stop_every_chain(self._advance(t))

    # ------------------------------------------------------------------ engines

    def _dispatch(
        self, items: Iterable[tuple[int, BleCommand, bytes]], t: float, reports: list[CommandReport]
    ) -> int:
        """Queue each ``(chain, command, chain bytes)`` on its line at ``t``; append the reports.

        Returns the bytes dropped. A command goes through the byte engine when
        faults are on, ``byte_level`` is set, its chain has no units or a unit of
        its chain is armed; otherwise its outcome is taken in closed form (fast
        path): only the target unit acts, the address byte is whole at unit k
        after (k + 1) byte times plus k processing delays and is acted on after
        one more processing delay (the data byte one byte time later). The times
        are summed hop by hop in the byte engine's order, so both give the same
        floating-point values.
        """
        B = BYTE_TIME_S
        B2 = B * 2
        p = self.hop_processing_s
        chains = self._chains
        line_busy = self._line_busy
        seq = self._sequential
        closed_form = not (self.byte_level or self.faults)
        dropped = 0
        for chain, cmd, wire in items:
            ch = chains.get(chain)
            if ch is None or not closed_form or ch.armed_count:
                rep, d = self._send_bytes(chain, cmd, wire, t)
                reports.append(rep)
                dropped += d
                closed_form = not (self.byte_level or self.faults)
                continue
            busy = line_busy.get(chain, 0.0)
            if seq:  # the control unit's one timeline: after its previous command, whatever the chain
                cu = line_busy.get(-1, 0.0)
                busy = cu if cu > busy else busy
            s = t if t > busy else busy
            end = s + B * len(wire)
            line_busy[chain] = end
            if seq:
                line_busy[-1] = end
            a = cmd.address
            events: tuple[UnitEvent, ...] = ()
            if a < ch.n:
                ta = s + B + p  # _act_time(s, 0, a, p), unrolled
                if cmd.start:
                    td = s + B2 + p  # _act_time(s, 1, a, p)
                    for _ in range(a):
                        ta = ta + B + p
                        td = td + B + p
                    running, duty, freq = ch.running, ch.duty, ch.freq
                    d, f = cmd.duty, cmd.freq
                    armed_state = _STATES[(running[a] << 8) | 0x80 | (duty[a] << 3) | freq[a]]
                    running[a] = True
                    duty[a] = d
                    freq[a] = f
                    events = (
                        _tuple_new(UnitEvent, (chain, a, ta, armed_state, "arm")),
                        _tuple_new(UnitEvent, (chain, a, td, _STATES[0x100 | (d << 3) | f], "run")),
                    )
                else:
                    for _ in range(a):
                        ta = ta + B + p
                    ch.running[a] = False
                    ch.duty[a] = 0
                    events = (_tuple_new(UnitEvent, (chain, a, ta, _STATES[ch.freq[a]], "stop")),)
            reports.append(_command_report(chain, cmd, wire, t, s, events))
        return dropped

    def _send_bytes(
        self,
        chain: int,
        cmd: BleCommand | ChainCommand | None,
        wire: bytes,
        t: float,
        via_cu: bool = True,
    ) -> tuple[CommandReport, int]:
        """Byte-level engine: every byte through every hop, with faults.

        ``via_cu``: the bytes come from the control unit (which writes the chains one
        after another when the profile says so), not from an adapter on this line.
        """
        B = BYTE_TIME_S
        p = self.hop_processing_s
        seq = via_cu and self._sequential
        busy = self._line_busy.get(chain, 0.0)
        if seq:  # the control unit's timeline too (the line itself may be busy with adapter bytes)
            busy = max(busy, self._line_busy.get(-1, 0.0))
        s = t if t > busy else busy
        end = s + B * len(wire)
        self._line_busy[chain] = end
        if seq:
            self._line_busy[-1] = end
        ch = self._chains.get(chain)
        if ch is None:
            return CommandReport(chain, cmd, wire, t, s, ()), 0
        # (time the byte is whole at the next receiver, 9-bit symbol)
        incoming = [(s + B * (i + 1), b | (_PARITY[b] << 8)) for i, b in enumerate(wire)]
        events: list[UnitEvent] = []
        dropped = 0
        corrupt = self.corrupt
        per, plost = self.parity_error_rate, self.loss_rate
        rand = self._rand
        clears = self.firmware.address_clears_pending
        running, duty, freq, armed, txb = ch.running, ch.duty, ch.freq, ch.armed, ch.tx_busy
        for k in range(ch.n):
            out = []
            for tr, sym in incoming:
                if corrupt is not None:
                    sym = corrupt(chain, k, sym)
                    if sym is None:
                        dropped += 1
                        continue
                if plost and rand() < plost:
                    dropped += 1
                    continue
                if per and rand() < per:
                    sym ^= 0x100
                byte = sym & 0xFF
                if (sym >> 8) & 1 != _PARITY[byte]:  # rule 1
                    dropped += 1
                    continue
                ta = tr + p
                if byte & 0x80:
                    if armed[k]:  # rule 5
                        running[k] = True
                        duty[k] = (byte >> 3) & 0x0F
                        freq[k] = byte & 0x07
                        armed[k] = False
                        ch.armed_count -= 1
                        events.append(UnitEvent(chain, k, ta, ch.state(k), "run"))
                        continue
                    fwd = byte  # rule 4
                else:
                    if byte >> 1:  # rule 2
                        if armed[k] and clears:
                            armed[k] = False
                            ch.armed_count -= 1
                            events.append(UnitEvent(chain, k, ta, ch.state(k), "clear"))
                        fwd = byte - 2
                    else:  # rule 3
                        if byte & 1:
                            if not armed[k]:
                                armed[k] = True
                                ch.armed_count += 1
                            events.append(UnitEvent(chain, k, ta, ch.state(k), "arm"))
                        else:
                            running[k] = False
                            duty[k] = 0
                            if armed[k]:
                                armed[k] = False
                                ch.armed_count -= 1
                            events.append(UnitEvent(chain, k, ta, ch.state(k), "stop"))
                        continue
                st = ta if ta > txb[k] else txb[k]
                txb[k] = st + B
                out.append((st + B, fwd | (_PARITY[fwd] << 8)))
            incoming = out
            if not incoming:
                break
        events.sort(key=lambda e: e.time)
        return CommandReport(chain, cmd, wire, t, s, tuple(events)), dropped


_RECEIVE_BLE = VirtualVest.receive_ble


def _act_time(s: float, i: int, address: int, p: float) -> float:
    """When unit ``address`` acts on byte ``i`` of a group whose first byte starts at ``s``.

    Summed hop by hop in the same order as the byte engine: whole at unit 0
    after ``i + 1`` byte times, then per hop one processing delay and one byte
    time. The closed form in :meth:`VirtualVest._dispatch` unrolls this; the tests
    check its times equal this function's exactly.
    """
    B = BYTE_TIME_S
    t = s + B * (i + 1) + p
    for _ in range(address):
        t = t + B
        t = t + p
    return t


_tuple_new = tuple.__new__

# every UnitState, indexed by (running << 8) | (armed << 7) | (duty << 3) | freq: the
# closed-form engine hands out these shared (immutable) values instead of new ones
_STATES: tuple[UnitState, ...] = tuple(
    UnitState(bool(k >> 8), (k >> 3) & 0x0F, k & 0x07, bool(k & 0x80)) for k in range(512)
)

_CR_SET = tuple(CommandReport.__dict__[f].__set__ for f in
                ("chain", "command", "data", "received_at", "sent_at", "events"))
_ER_SET = tuple(EmulatorReport.__dict__[f].__set__ for f in ("t", "commands", "rejected", "dropped_bytes",
                                                             "notes"))


def _command_report(
    chain: int, command: BleCommand | ChainCommand | None, data: bytes, received_at: float,
    sent_at: float, events: tuple[UnitEvent, ...],
) -> CommandReport:
    """``CommandReport(...)`` without the frozen dataclass's ``__init__`` (same fields, 3x faster)."""
    r = _object_new(CommandReport)
    s0, s1, s2, s3, s4, s5 = _CR_SET
    s0(r, chain)
    s1(r, command)
    s2(r, data)
    s3(r, received_at)
    s4(r, sent_at)
    s5(r, events)
    return r


def _emulator_report(
    t: float, commands: tuple[CommandReport, ...], rejected: str | None, dropped_bytes: int
) -> EmulatorReport:
    """``EmulatorReport(...)`` without the frozen dataclass's ``__init__``."""
    r = _object_new(EmulatorReport)
    s0, s1, s2, s3, s4 = _ER_SET
    s0(r, t)
    s1(r, commands)
    s2(r, rejected)
    s3(r, dropped_bytes)
    s4(r, ())
    return r


_object_new = object.__new__


def _startup_field(s: object, name: str) -> int:
    if isinstance(s, Mapping):
        return int(s[name])
    return int(getattr(s, name))


_BLE_CACHE: dict[tuple[int, int, bool, int, int], BleCommand] = {}


def _ble_command(chain: int, address: int, start: bool, duty: int, freq: int) -> BleCommand:
    key = (chain, address, start, duty, freq)
    cmd = _BLE_CACHE.get(key)
    if cmd is None:
        cmd = _BLE_CACHE[key] = BleCommand(chain, address, start, duty, freq)
    return cmd


_SLOTS: dict[bytes, tuple[int, BleCommand, bytes]] = {}
_SLOTS_MAX = 1 << 16
_JSON_WRITES: dict[bytes, list] = {}  # payload -> decode_ble_json_write(payload) (immutable actions)


def _decode_slot(slot: bytes) -> tuple[int, BleCommand, bytes] | None:
    """``(chain, command, chain bytes)`` of one 3-byte BLE slot, as :meth:`VirtualVest.receive_ble` reads it.

    Cached by slot bytes (a :class:`BleCommand`'s ``wire``), so a command the
    host sends again costs one dictionary look-up. ``None`` for anything but a
    3-byte command slot (which only a tampered command could carry).
    """
    item = _SLOTS.get(slot)
    if item is None:
        if type(slot) is not bytes or len(slot) != BLE_SLOT_SIZE or slot[0] == 0xFF:
            return None
        b1, b2, b3 = slot
        chain = (b1 >> 2) & 0x0F
        address = b2 & 0x3F
        start = bool(b1 & 1)
        cmd = _ble_command(chain, address, start, (b3 >> 3) & 0x0F, b3 & 0x07)
        wire = bytes(((address << 1) | 1, 0x80 | (b3 & 0x7F))) if start else bytes((address << 1,))
        if len(_SLOTS) >= _SLOTS_MAX:
            _SLOTS.clear()
        item = _SLOTS[slot] = (chain, cmd, wire)
    return item


def _group_chain_bytes(raw: bytes) -> list[tuple[ChainCommand | None, bytes]]:
    """Split raw chain bytes into commands where they form one, else single bytes."""
    out: list[tuple[ChainCommand | None, bytes]] = []
    i, n = 0, len(raw)
    while i < n:
        b = raw[i]
        if not b & 0x80:
            if b & 1:
                if i + 1 < n and raw[i + 1] & 0x80:
                    d = raw[i + 1]
                    out.append((ChainCommand(b >> 1, True, (d >> 3) & 0x0F, d & 0x07), raw[i : i + 2]))
                    i += 2
                    continue
                out.append((None, raw[i : i + 1]))
            else:
                out.append((ChainCommand(b >> 1, False), raw[i : i + 1]))
        else:
            out.append((None, raw[i : i + 1]))
        i += 1
    return out


def _decoded(commands: Sequence[BleCommand]) -> list[tuple[int, BleCommand, bytes]] | None:
    """Each command's decoded slot, or ``None`` unless every one is a :class:`BleCommand`.

    A ``BleCommand`` is range-checked when built, so its slot is a valid one;
    anything else takes the encoding path, which reports it.
    """
    out = []
    get = _SLOTS.get
    for c in commands:
        if type(c) is not BleCommand:
            return None
        item = get(c._ble_wire)
        if item is None:
            item = _decode_slot(c._ble_wire)
            if item is None:
                return None
        out.append(item)
    return out


_FLIGHT_GRID_S = float(2**20)
"""Unpaced flights start on multiples of this (s) of the virtual transport's clock (:meth:`VirtualTransport.flight_clock`)."""


class _Shifted:
    """``clock() + shift``: a wall clock moved on past a flight that ran faster than real time."""

    def __init__(self, clock: Callable[[], float], shift: float) -> None:
        self.clock, self.shift = clock, shift

    def __call__(self) -> float:
        return self.clock() + self.shift


def _shifted(clock: Callable[[], float], shift: float) -> Callable[[], float]:
    """``clock`` moved on by ``shift`` s (never back), one layer however many flights moved it."""
    shift = max(shift, 0.0)
    if isinstance(clock, _Shifted):
        return _Shifted(clock.clock, clock.shift + shift)
    return _Shifted(clock, shift)


class VirtualTransport(Transport):
    """A transport that delivers to a :class:`VirtualVest` instead of hardware.

    ``mode="ble"``: commands are encoded into BLE writes (``per_write`` real
    commands each) and each write reaches the control unit ``ble_latency_s``
    after it is sent (default 14 ms, the paper's measured Bluetooth latency).
    Writes with response are serialised: the next write goes out
    ``ble_write_interval_s`` after the previous one (default: ``ble_latency_s``,
    a conservative assumption). ``mode="chain"``: commands go straight onto the
    chain lines at send time, as a USB serial adapter on a chain would put them.
    ``protocol`` (``mode="ble"`` only): ``"slots"`` (3-byte slots, the toolkit
    firmware) or ``"json"`` (one JSON object per write, each stop written twice, the
    study's firmware; decoded by :meth:`VirtualVest.receive_ble_json`).

    ``clock`` gives the send time (default: seconds since the transport was
    made, by ``time.perf_counter``); pass a simulated clock for reproducible
    times. Every send returns its :class:`EmulatorReport`, also kept in
    :attr:`last_report` and the last ``history`` reports in :attr:`reports`.

    Commands that are all :class:`BleCommand` objects, sent to a plain
    :class:`VirtualVest`, skip the frame bytes (each slot is decoded once and
    cached); the result is the same as through :func:`encode_ble` and
    :meth:`VirtualVest.receive_ble`, which anything else goes through.
    """

    name = "virtual"

    def __init__(
        self,
        vest: VirtualVest | None = None,
        *,
        ble_latency_s: float = BLE_LATENCY_S,
        ble_write_interval_s: float | None = None,
        per_write: int = BLE_PER_WRITE_DEFAULT,
        mode: str = "ble",
        clock: Callable[[], float] | None = None,
        history: int = 256,
        protocol: str = "slots",
        json_per_write: int = 1,
    ) -> None:
        if mode not in ("ble", "chain"):
            raise ValueError(f"mode must be 'ble' or 'chain', got {mode!r}")
        if protocol not in BLE_PROTOCOLS:
            raise ValueError(f"protocol must be one of {', '.join(BLE_PROTOCOLS)}, got {protocol!r}")
        self.protocol = protocol
        if type(json_per_write) is not int or not 1 <= json_per_write <= BLE_JSON_MAX_OBJECTS:
            raise ValueError(f"json_per_write must be an integer in 1..{BLE_JSON_MAX_OBJECTS}, got {json_per_write!r}")
        self.json_per_write = json_per_write
        if not 0.0 <= float(ble_latency_s) < 10.0:
            raise ValueError(f"ble_latency_s must be in 0..10 s, got {ble_latency_s!r}")
        if isinstance(per_write, bool) or not isinstance(per_write, int) or not 1 <= per_write <= 20:
            raise ValueError(f"per_write must be an integer in 1..20, got {per_write!r}")
        self.vest = vest if vest is not None else VirtualVest()
        self.mode = mode
        self.ble_latency_s = float(ble_latency_s)
        self.ble_write_interval_s = (
            self.ble_latency_s if ble_write_interval_s is None else float(ble_write_interval_s)
        )
        self.per_write = per_write
        self.on_wall_clock = clock is None
        """The transport runs on its own wall clock (no ``clock`` given): :meth:`flight_clock` may replace it."""
        if clock is None:
            t0 = time.perf_counter()
            clock = lambda: time.perf_counter() - t0  # noqa: E731
        self.clock = clock
        self.last_report: EmulatorReport | None = None
        self.reports: deque[EmulatorReport] = deque(maxlen=history)
        self._radio_free_at = 0.0
        self._open = False
        self._lock = threading.RLock()  # re-entrant: a signal handler may send mid-send

    @contextlib.contextmanager
    def flight_clock(self, flight_t: Callable[[], float]) -> Iterator[None]:
        """Within the block, send times are a flight's own time ``flight_t()`` (s from 0), not the wall clock.

        For a flight run faster than real time (unpaced): on the wall clock the
        emulated wire, and so what a simulated operator feels, would depend on how
        fast the machine ran.  The flight's time 0 is the next whole multiple of
        2^20 s (12 days) past the latest time the emulator has seen: the clock never
        runs back, and the flight's times are the same floats on every run (from a
        base that moved with the wall clock, the rounding of ``base + t`` would
        move too).  After the block the wall clock goes on from where the flight
        left it.  A transport made with its own ``clock`` keeps it (the block
        changes nothing).
        """
        if not self.on_wall_clock:
            yield
            return
        with self._lock:
            prev = self.clock
            seen = max(float(prev()), self._radio_free_at, self.vest.now)
            base = math.ceil(seen / _FLIGHT_GRID_S) * _FLIGHT_GRID_S
            if base < seen:  # seen / grid underflowed (a tiny seen): the next multiple up
                base += _FLIGHT_GRID_S
            self.clock = lambda: base + flight_t()
        try:
            yield
        finally:
            with self._lock:
                end = max(float(self.clock()), self._radio_free_at, self.vest.now)
                self.clock = _shifted(prev, end - float(prev()))

    @property
    def is_open(self) -> bool:
        return self._open

    def open(self) -> None:
        self._open = True

    def close(self) -> None:
        self._open = False

    def send(self, commands: Sequence[BleCommand]) -> EmulatorReport:
        """Deliver ``commands`` to the emulator; returns what each unit did and when."""
        if not self._open:
            raise TransportError(self.name, "not open")
        if not isinstance(commands, list | tuple):
            commands = list(commands)
        with self._lock:
            now = max(float(self.clock()), self.vest.now if self.mode == "chain" else 0.0)
            vest = self.vest
            log = self.wire_log
            if self.mode == "ble" and self.protocol == "json":
                reports = []
                for payload in encode_ble_json(commands, self.json_per_write):
                    w = max(now, self._radio_free_at)
                    self._radio_free_at = w + self.ble_write_interval_s
                    arrival = max(w + self.ble_latency_s, self.vest.now)
                    if log is not None:
                        log.write(self.name, "json", payload, w)
                    reports.append(self.vest.receive_ble_json(payload, arrival))
                report = EmulatorReport.merge(now, reports)
            elif (
                self.mode == "ble"
                and log is None
                and getattr(vest.receive_ble, "__func__", None) is _RECEIVE_BLE
                and type(self.per_write) is int
                and 1 <= self.per_write <= BLE_SLOTS
                and (items := _decoded(commands)) is not None
            ):
                # valid commands to a plain VirtualVest: what encode_ble + receive_ble
                # would do, without encoding frames only to decode them again
                pw = self.per_write
                interval, latency = self.ble_write_interval_s, self.ble_latency_s
                out: list[CommandReport] = []
                dropped = 0
                for k in range(0, len(items), pw):
                    free = self._radio_free_at
                    w = free if free > now else now  # max(now, free)
                    self._radio_free_at = w + interval
                    arrival = w + latency
                    vnow = vest.now
                    arrival = vnow if vnow > arrival else arrival  # max(arrival, vest.now)
                    dropped += vest._receive_write(items[k : k + pw], arrival, out)
                report = _emulator_report(now, tuple(out), None, dropped)
            elif self.mode == "ble":
                reports = []
                for frame in encode_ble(commands, self.per_write):
                    w = max(now, self._radio_free_at)
                    self._radio_free_at = w + self.ble_write_interval_s
                    arrival = max(w + self.ble_latency_s, self.vest.now)
                    if log is not None:
                        log.write(self.name, "slots", frame, w)
                    reports.append(self.vest.receive_ble(frame, arrival))
                report = EmulatorReport.merge(now, reports)
            else:
                per_chain: dict[int, list[BleCommand]] = {}
                for c in commands:
                    per_chain.setdefault(c.chain, []).append(c)
                reports = []
                for chain, cmds in per_chain.items():
                    raw = b"".join(c.to_chain().wire for c in cmds)
                    if log is not None:
                        log.write(self.name, "chain", raw, now)
                    reports.append(self.vest.receive_chain(chain, raw, now))
                report = EmulatorReport.merge(now, reports)
            self.last_report = report
            self.reports.append(report)
            return report
