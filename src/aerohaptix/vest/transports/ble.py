"""Bluetooth LE transport: the vest's control unit over a GATT characteristic.

The control unit (an ESP32 board) speaks one of two firmwares' formats, chosen by
``protocol`` (see ``docs/hardware.md``): ``"slots"`` (the toolkit firmware,
advertised as ``QT Py ESP32-S3`` unless it was renamed) takes 60-byte writes of
3-byte command slots; ``"json"`` (the firmware the paper's study was flown with,
advertised as ``FEATHER_ESP32``) takes one JSON object per write, global ids, and
gets every stop twice, as the study's host code sent them. Both are written
*with response* on one characteristic. :class:`BleTransport` keeps a synchronous
control loop free of radio latency:

* it runs its own asyncio loop in a background thread;
* :meth:`BleTransport.send` only records the wanted state and returns at once;
* pending updates coalesce to the latest command per ``(chain, address)``, so a
  slow or stalled link never grows a backlog (stops go out before starts);
* a writer coroutine turns the pending set into frames of at most ``per_write``
  commands and writes them one after the other;
* on a disconnect or a write error it reconnects with exponential back-off and
  first re-sends the full current state (every running unit), because the units
  never answer and the host is the only one who knows what should be running;
* :meth:`BleTransport.close` sends a stop to every unit it ever started (best
  effort, bounded in time) before it lets go of the radio.

``bleak`` is imported only inside the code that talks to a radio, so the package
imports (and the transport can be tested with a stand-in client) without it.
"""

from __future__ import annotations

import asyncio
import logging
import threading
import time
from collections import deque
from collections.abc import Awaitable, Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

from aerohaptix.protocol import (
    BLE_CHARACTERISTIC_UUID,
    BLE_DEFAULT_NAME,
    BLE_JSON_MAX_OBJECTS,
    BLE_JSON_NAME,
    BLE_JSON_PER_CHAIN,
    BLE_JSON_SERVICE_UUID,
    BLE_PER_WRITE_DEFAULT,
    BLE_PROTOCOLS,
    BLE_SERVICE_UUID,
    BLE_SLOTS,
    BleCommand,
    ProtocolError,
    encode_ble,
    encode_ble_json,
)
from aerohaptix.vest.transports.base import Transport, TransportError

__all__ = [
    "BleDeviceRecord",
    "BleStats",
    "BleTransport",
    "scan_devices",
]

_log = logging.getLogger(__name__)

_Key = tuple[int, int]
ClientFactory = Callable[[Any, Callable[[Any], None]], Any]
"""``client_factory(target, disconnected_callback) -> client`` with the BleakClient
surface used here: ``connect()``, ``disconnect()``, ``is_connected`` and
``write_gatt_char(uuid, data, response=True)`` (the coroutines awaited)."""
Scanner = Callable[..., Awaitable[Any]]
"""``await scanner(name=..., service_uuid=..., timeout=...)`` -> a connect target
(a ``BLEDevice`` or an address) or ``None`` when nothing matched."""

_AUTO_NAME: Any = object()
"""Default of ``name``: the advertised name of the chosen protocol's firmware."""
_MAX_BACKOFF_HISTORY = 32
_HURRY_PAUSE_S = 0.05
"""Pause between reconnect attempts while close() waits for its stops (no back-off)."""


class BleDeviceRecord(NamedTuple):
    """One advertising device seen by :func:`scan_devices`."""

    name: str | None
    address: str
    rssi: int | None


@dataclass(frozen=True)
class BleStats:
    """A snapshot of what the BLE transport has done so far."""

    connected: bool
    frames_written: int
    commands_written: int
    reconnects: int
    connect_attempts: int
    write_errors: int
    pending: int
    last_error: str | None
    backoff_delays: tuple[float, ...]
    """The most recent back-off waits before reconnect attempts, in seconds."""
    mtu: int | None


# --------------------------------------------------------------------------- helpers


def _error(reason: str) -> TransportError:
    return TransportError("ble", reason)


def _backend_reason(err: BaseException) -> str:
    """A readable reason for a failure of the Bluetooth stack itself."""
    text = f"{type(err).__name__}: {err}".strip()
    name = type(err).__name__
    low = text.lower()
    if (
        isinstance(err, FileNotFoundError | PermissionError | ConnectionRefusedError)
        or "dbus" in low
        or "bluez" in low
        or "adapter" in low
        or "backend" in low
        or "powered" in low
        or name == "BleakDBusError"
    ):
        return (
            f"no usable Bluetooth adapter or backend ({text}); on Linux, BlueZ must be "
            "running (`systemctl status bluetooth`), an adapter present and powered "
            "(`bluetoothctl show`), and the user allowed to use it (see docs/hardware.md)"
        )
    return text


def _import_bleak() -> Any:
    try:
        import bleak
    except ImportError as err:  # pragma: no cover - bleak is a dependency
        raise _error(f"bleak is not installed ({err}); install it with `pip install bleak`") from err
    return bleak


def _run_sync(make_coro: Callable[[], Awaitable[Any]]) -> Any:
    """Run a coroutine to completion from synchronous code, even inside a running loop."""
    try:
        asyncio.get_running_loop()
    except RuntimeError:
        return asyncio.run(make_coro())  # type: ignore[arg-type]
    box: dict[str, Any] = {}

    def worker() -> None:
        try:
            box["value"] = asyncio.run(make_coro())  # type: ignore[arg-type]
        except BaseException as err:  # noqa: BLE001 - re-raised in the caller
            box["error"] = err

    t = threading.Thread(target=worker, name="aerohaptix-ble-scan", daemon=True)
    t.start()
    t.join()
    if "error" in box:
        raise box["error"]
    return box.get("value")


def _matches(
    dev_name: str | None,
    adv_uuids: Sequence[str],
    name: str | None,
    service_uuid: str | None,
) -> bool:
    if name is None and service_uuid is None:
        return True
    if name is not None and dev_name == name:
        return True
    if service_uuid is not None:
        sid = service_uuid.lower()
        return any(u.lower() == sid for u in adv_uuids)
    return False


async def _bleak_discover(timeout: float) -> dict[str, tuple[Any, Any]]:
    bleak = _import_bleak()
    return await bleak.BleakScanner.discover(timeout=timeout, return_adv=True)


async def _bleak_find(*, name: str | None, service_uuid: str | None, timeout: float) -> Any:
    """The first advertising device whose name or service UUID matches."""
    bleak = _import_bleak()

    def match(device: Any, adv: Any) -> bool:
        dev_name = getattr(adv, "local_name", None) or getattr(device, "name", None)
        return _matches(dev_name, list(getattr(adv, "service_uuids", None) or ()), name, service_uuid)

    return await bleak.BleakScanner.find_device_by_filter(match, timeout=timeout)


def scan_devices(
    timeout: float = 5.0,
    name: str | None = None,
    service_uuid: str | None = None,
    *,
    discover: Callable[[float], Awaitable[dict[str, tuple[Any, Any]]]] | None = None,
) -> list[BleDeviceRecord]:
    """List advertising BLE devices (for ``aerohaptix vest scan``), strongest first.

    With ``name`` and/or ``service_uuid`` only devices matching either are listed
    (the rule :class:`BleTransport` connects by). ``discover`` replaces bleak's
    ``BleakScanner.discover(timeout, return_adv=True)`` (for tests). A missing
    adapter or Bluetooth stack raises :class:`TransportError` with a readable
    reason instead of the backend's own exception.
    """
    if not isinstance(timeout, int | float) or not timeout > 0:
        raise ValueError(f"timeout must be a positive number of seconds, got {timeout!r}")
    disc = discover or _bleak_discover
    try:
        found = _run_sync(lambda: disc(float(timeout)))
    except TransportError:
        raise
    except Exception as err:
        raise _error(f"BLE scan failed: {_backend_reason(err)}") from err
    records: list[BleDeviceRecord] = []
    for address, entry in dict(found or {}).items():
        device, adv = entry
        dev_name = getattr(adv, "local_name", None) or getattr(device, "name", None)
        uuids = list(getattr(adv, "service_uuids", None) or ())
        if not _matches(dev_name, uuids, name, service_uuid):
            continue
        rssi = getattr(adv, "rssi", None)
        records.append(
            BleDeviceRecord(dev_name, str(getattr(device, "address", address)), rssi)
        )
    records.sort(key=lambda r: (r.rssi is None, -(r.rssi or 0), r.address))
    return records


# --------------------------------------------------------------------------- transport


class BleTransport(Transport):
    """The vest's control unit over Bluetooth LE, written from a background thread.

    Find the unit by ``address`` (connect straight to it) or else by advertised
    ``name`` or ``service_uuid`` (either matches; the default name is the chosen
    firmware's: ``QT Py ESP32-S3`` for ``protocol="slots"``, ``FEATHER_ESP32`` for
    ``"json"``; the default ``service_uuid`` is the firmware's too: ``...0599`` for slots,
    ``...0597`` for JSON). ``per_write`` (1..20) real commands go in each 60-byte write
    (slots); with ``"json"`` each command is its own write, a stop two, unless
    ``json_per_write`` (1..7) packs that many objects per write (newline-separated; the
    firmware executes at most 7). ``keep_on``: ``(chain, address)`` of units that
    :meth:`close` leaves on under ``"json"`` (the power converters, as the study did). With ``reconnect`` a lost link is retried
    with exponential back-off between ``backoff = (first, max)`` seconds and the
    current state restored; without it the first loss makes :meth:`send` raise.
    ``client_factory(target, disconnected_callback)`` and ``scanner`` replace
    bleak's ``BleakClient`` and device search (tests use stand-ins).
    ``connect_timeout``, ``write_timeout`` and ``close_timeout`` bound each
    connect, each write and the stop flush in :meth:`close`.
    """

    name = "ble"

    def __init__(
        self,
        *,
        name: str | None = _AUTO_NAME,
        address: str | None = None,
        protocol: str = "slots",
        service_uuid: str | None = _AUTO_NAME,
        characteristic_uuid: str = BLE_CHARACTERISTIC_UUID,
        per_write: int = BLE_PER_WRITE_DEFAULT,
        reconnect: bool = True,
        backoff: tuple[float, float] = (0.5, 8.0),
        scan_timeout: float = 5.0,
        connect_timeout: float = 10.0,
        write_timeout: float = 2.0,
        close_timeout: float = 2.0,
        client_factory: ClientFactory | None = None,
        scanner: Scanner | None = None,
        json_per_write: int = 1,
        keep_on: Iterable[tuple[int, int]] = (),
    ) -> None:
        if protocol not in BLE_PROTOCOLS:
            raise ValueError(f"protocol must be one of {', '.join(BLE_PROTOCOLS)}, got {protocol!r}")
        if name is _AUTO_NAME:
            name = BLE_JSON_NAME if protocol == "json" else BLE_DEFAULT_NAME
        if service_uuid is _AUTO_NAME:
            service_uuid = BLE_JSON_SERVICE_UUID if protocol == "json" else BLE_SERVICE_UUID
        if type(json_per_write) is not int or not 1 <= json_per_write <= BLE_JSON_MAX_OBJECTS:
            raise ValueError(f"json_per_write must be an integer in 1..{BLE_JSON_MAX_OBJECTS}, got {json_per_write!r}")
        self.json_per_write = json_per_write
        self.keep_on = frozenset((int(c), int(a)) for c, a in keep_on)
        """Units close() leaves on with the JSON protocol (the study's power converters were never stopped)."""
        if name is None and address is None and service_uuid is None:
            raise ValueError("BleTransport needs a name, an address or a service_uuid to find the vest")
        for label, value in (("name", name), ("address", address), ("service_uuid", service_uuid)):
            if value is not None and (not isinstance(value, str) or not value):
                raise ValueError(f"{label} must be a non-empty string or None, got {value!r}")
        if not isinstance(characteristic_uuid, str) or not characteristic_uuid:
            raise ValueError(f"characteristic_uuid must be a non-empty string, got {characteristic_uuid!r}")
        if type(per_write) is not int or not 1 <= per_write <= BLE_SLOTS:
            raise ValueError(f"per_write must be an integer in 1..{BLE_SLOTS}, got {per_write!r}")
        try:
            lo, hi = (float(b) for b in backoff)
        except (TypeError, ValueError):
            raise ValueError(f"backoff must be (first, max) seconds, got {backoff!r}") from None
        if not (0 < lo <= hi):
            raise ValueError(f"backoff must satisfy 0 < first <= max, got {backoff!r}")
        for label, value in (
            ("scan_timeout", scan_timeout),
            ("connect_timeout", connect_timeout),
            ("write_timeout", write_timeout),
            ("close_timeout", close_timeout),
        ):
            if not isinstance(value, int | float) or not value > 0:
                raise ValueError(f"{label} must be a positive number of seconds, got {value!r}")
        self.device_name = name
        self.address = address
        self.protocol = protocol
        self.service_uuid = service_uuid
        self.characteristic_uuid = characteristic_uuid
        self.per_write = per_write
        self.reconnect = bool(reconnect)
        self.backoff = (lo, hi)
        self.scan_timeout = float(scan_timeout)
        self.connect_timeout = float(connect_timeout)
        self.write_timeout = float(write_timeout)
        self.close_timeout = float(close_timeout)
        self._client_factory = client_factory
        self._scanner = scanner

        # re-entrant: Vest closes transports from signal handlers, which may run
        # while the interrupted main thread is inside send() holding this lock
        self._lock = threading.RLock()
        self._cond = threading.Condition(self._lock)
        self._wanted: dict[_Key, BleCommand] = {}
        self._pending: dict[_Key, BleCommand] = {}
        self._started: set[_Key] = set()
        self._in_flight = 0
        self._reset_run_state()

    def _reset_run_state(self) -> None:
        self._thread: threading.Thread | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._wake: asyncio.Event | None = None
        self._stop_evt: asyncio.Event | None = None
        self._hurry: asyncio.Event | None = None  # set by close(): reconnect now, no back-off
        self._opened = threading.Event()
        self._open_error: BaseException | None = None
        self._client: Any = None
        self._connected = False
        self._running = False
        self._stopping = False
        self._failed: str | None = None
        self._frames = 0
        self._commands = 0
        # (perf_counter time the write was acknowledged, command): what reached the control unit, for
        # the frame loop's "felt" (take_delivered); bounded so an unread log cannot grow without end
        self._delivered: deque[tuple[float, BleCommand]] = deque(maxlen=4096)
        self._reconnects = 0
        self._attempts = 0
        self._write_errors = 0
        self._last_error: str | None = None
        self._delays: deque[float] = deque(maxlen=_MAX_BACKOFF_HISTORY)
        self._mtu: int | None = None

    # ------------------------------------------------------------------ public API

    @property
    def is_open(self) -> bool:
        """True between a successful :meth:`open` and :meth:`close`."""
        return self._running and self._opened.is_set() and self._open_error is None

    @property
    def stats(self) -> BleStats:
        """Frames and commands written, reconnects, the last error, and so on."""
        with self._lock:
            return BleStats(
                connected=self._connected,
                frames_written=self._frames,
                commands_written=self._commands,
                reconnects=self._reconnects,
                connect_attempts=self._attempts,
                write_errors=self._write_errors,
                pending=len(self._pending) + self._in_flight,
                last_error=self._last_error,
                backoff_delays=tuple(self._delays),
                mtu=self._mtu,
            )

    def open(self) -> None:
        """Find the control unit, connect, and start the writer thread.

        Blocks for at most about ``scan_timeout + connect_timeout``; a device not
        found, a refused connection or a missing Bluetooth stack raise
        :class:`TransportError`. Reconnects after this happen in the background.
        """
        if self.is_open:
            return
        if self._thread is not None:
            if self._thread.is_alive():
                raise _error("the BLE transport is still shutting down; try again")
            # reopening after a failed open or a close: start afresh (units it
            # ever started are still remembered, so close() stops them again)
            with self._lock:
                self._pending.clear()
                self._in_flight = 0
            self._reset_run_state()
        if self._client_factory is None or (self._scanner is None and self.address is None):
            _import_bleak()
        self._running = True
        self._thread = threading.Thread(target=self._thread_main, name="aerohaptix-ble", daemon=True)
        self._thread.start()
        bound = self.scan_timeout + self.connect_timeout + 5.0
        if not self._opened.wait(bound):
            self._request_stop()
            self._thread.join(2.0)
            self._running = False
            raise _error(f"opening the BLE link did not finish within {bound:.1f} s")
        if self._open_error is not None:
            self._thread.join(2.0)
            self._running = False
            err = self._open_error
            if isinstance(err, TransportError):
                raise err
            raise _error(f"cannot connect to the vest: {_backend_reason(err)}") from err

    def send(self, commands: Sequence[BleCommand]) -> None:
        """Record ``commands`` as the wanted state; the writer thread sends them.

        Never waits for the radio. A command replaces any still-unsent command for
        the same ``(chain, address)``. Raises :class:`TransportError` when the
        transport is not open or the link is lost for good (``reconnect=False``).
        """
        cmds = list(commands)
        for i, c in enumerate(cmds):
            if not isinstance(c, BleCommand):
                raise ProtocolError(f"commands[{i}] must be a BleCommand, got {c!r}")
            if self.protocol == "json" and c.address >= BLE_JSON_PER_CHAIN:
                raise ProtocolError(f"commands[{i}]: address must be < {BLE_JSON_PER_CHAIN} for the "
                                    f"JSON firmware (id = 30 chain + address), got {c.address}")
        if self._failed is not None:
            raise _error(f"the BLE link is lost: {self._failed}")
        if not self.is_open:
            raise _error("the BLE transport is not open")
        if not cmds:
            return
        with self._lock:
            for c in cmds:
                key = (c.chain, c.address)
                self._wanted[key] = c
                self._pending.pop(key, None)  # the newest command goes to the back: order as sent
                self._pending[key] = c
                if c.start:
                    self._started.add(key)
        self._poke()

    def flush(self, timeout: float | None = None) -> bool:
        """Wait until every recorded command has been written (True) or ``timeout`` passes."""
        with self._cond:
            return self._cond.wait_for(
                lambda: (not self._pending and not self._in_flight)
                or self._failed is not None
                or not self._running,
                timeout,
            ) and not self._pending and not self._in_flight

    def close(self) -> None:
        """Stop every unit this transport ever started, then disconnect.

        Bounded by ``close_timeout``: a link that is down is retried at once
        (no back-off wait) while the stops are pending. If they cannot be
        written in time, the transport still shuts down, :attr:`stats` keeps the
        number still pending, and :class:`TransportError` is raised: units may
        still be running and the caller must know. Calling it twice is harmless.
        """
        if self._thread is None or not self._running:
            return
        with self._lock:
            for key in self._started:
                if self.protocol == "json" and (key in self.keep_on or not self._wanted[key].start):
                    continue  # JSON: a stop only to what still runs (each is two writes); converters stay on
                stop = BleCommand(key[0], key[1], False)
                self._wanted[key] = stop
                self._pending[key] = stop
        self._poke()
        loop, hurry = self._loop, self._hurry
        if loop is not None and hurry is not None:
            try:
                loop.call_soon_threadsafe(hurry.set)
            except RuntimeError:  # loop already closed
                pass
        confirmed = self.flush(self.close_timeout)
        n = len(self._pending) + self._in_flight
        reason = self._last_error or "no link"
        self._request_stop()
        self._thread.join(self.close_timeout + self.write_timeout + 1.0)
        self._running = False
        if not confirmed:
            _log.warning(
                "BLE close: stop commands for %d unit(s) not confirmed within %.1f s (%s)",
                n,
                self.close_timeout,
                reason,
            )
            raise _error(
                f"stop commands for {n} unit(s) not confirmed within {self.close_timeout:g} s "
                f"({reason}); those units may still be running"
            )

    def __repr__(self) -> str:
        target = self.address or self.device_name or self.service_uuid
        return f"BleTransport({target!r}, open={self.is_open})"

    # ------------------------------------------------------------------ thread side

    def _poke(self) -> None:
        loop, wake = self._loop, self._wake
        if loop is None or wake is None:
            return
        try:
            loop.call_soon_threadsafe(wake.set)
        except RuntimeError:  # loop already closed
            pass

    def _request_stop(self) -> None:
        self._stopping = True
        loop, evt, wake = self._loop, self._stop_evt, self._wake
        if loop is None:
            return
        try:
            if evt is not None:
                loop.call_soon_threadsafe(evt.set)
            if wake is not None:
                loop.call_soon_threadsafe(wake.set)
        except RuntimeError:
            pass

    def _thread_main(self) -> None:
        loop = asyncio.new_event_loop()
        self._loop = loop
        try:
            loop.run_until_complete(self._run())
        except BaseException as err:  # noqa: BLE001 - recorded, the thread must end cleanly
            self._open_error = self._open_error or err
            self._last_error = f"{type(err).__name__}: {err}"
        finally:
            self._opened.set()
            try:
                tasks = [t for t in asyncio.all_tasks(loop) if not t.done()]
                for t in tasks:
                    t.cancel()
                if tasks:
                    loop.run_until_complete(asyncio.gather(*tasks, return_exceptions=True))
                loop.run_until_complete(loop.shutdown_asyncgens())
            finally:
                loop.close()
                with self._cond:
                    self._running = False
                    self._cond.notify_all()

    def _on_disconnect(self, client: Any = None) -> None:
        """bleak's disconnected_callback; may be called from any thread."""
        loop = self._loop
        if loop is None:
            return
        try:
            loop.call_soon_threadsafe(self._mark_lost, client, "device disconnected")
        except RuntimeError:
            pass

    def _mark_lost(self, client: Any, reason: str) -> None:
        if client is not None and client is not self._client:
            return
        if self._stopping and not self._connected:
            return
        with self._lock:
            if self._connected:
                self._last_error = reason
            self._connected = False
        if self._wake is not None:
            self._wake.set()

    async def _find_target(self) -> Any:
        if self._scanner is None and self.address is not None:
            return self.address
        scanner = self._scanner or _bleak_find
        target = await scanner(
            name=self.device_name, service_uuid=self.service_uuid, timeout=self.scan_timeout
        )
        if target is None:
            what = " or ".join(
                s
                for s in (
                    f"named {self.device_name!r}" if self.device_name else "",
                    f"advertising service {self.service_uuid}" if self.service_uuid else "",
                )
                if s
            )
            raise _error(
                f"no BLE device {what} found within {self.scan_timeout:g} s; is the vest "
                "powered and advertising? (`aerohaptix vest scan` lists what is in range)"
            )
        return target

    def _make_client(self, target: Any) -> Any:
        if self._client_factory is not None:
            return self._client_factory(target, self._on_disconnect)
        bleak = _import_bleak()
        return bleak.BleakClient(
            target, disconnected_callback=self._on_disconnect, timeout=self.connect_timeout
        )

    async def _connect(self) -> None:
        with self._lock:
            self._attempts += 1
        target = await self._find_target()
        client = self._make_client(target)
        self._client = client
        try:
            await asyncio.wait_for(client.connect(), self.connect_timeout)
        except TimeoutError:
            raise _error(f"connecting to {target!r} timed out after {self.connect_timeout:g} s") from None
        self._check_characteristic(client)
        mtu = getattr(client, "mtu_size", None)
        with self._lock:
            self._connected = True
            self._mtu = mtu if isinstance(mtu, int) else None
        if self.protocol == "slots" and isinstance(mtu, int) and mtu - 3 < 60:
            _log.warning("BLE MTU is %d; 60-byte writes need at least 63 (the unit asks for 128)", mtu)

    def _check_characteristic(self, client: Any) -> None:
        services = getattr(client, "services", None)
        getter = getattr(services, "get_characteristic", None)
        if getter is None:
            return
        try:
            char = getter(self.characteristic_uuid)
        except Exception:  # noqa: BLE001 - a backend that cannot tell; the write will
            return
        if char is None:
            raise _error(
                f"the device has no characteristic {self.characteristic_uuid}; is it an "
                "AeroHaptix/VibraForge control unit?"
            )

    async def _drop_client(self) -> None:
        client, self._client = self._client, None
        with self._lock:
            self._connected = False
        if client is None:
            return
        try:
            await asyncio.wait_for(client.disconnect(), 2.0)
        except Exception as err:  # noqa: BLE001 - best effort
            _log.debug("BLE disconnect failed: %s", err)

    def _take_batch(self) -> list[BleCommand]:
        with self._lock:
            if not self._pending:
                return []
            items = list(self._pending.items())
            if self.protocol == "json":  # the order they were sent in, as the study's host wrote them
                chosen = items[: self.per_write]
            else:
                stops = [kv for kv in items if not kv[1].start]
                starts = [kv for kv in items if kv[1].start]
                chosen = (stops + starts)[: self.per_write]
            for key, _ in chosen:
                del self._pending[key]
            self._in_flight = len(chosen)
            return [c for _, c in chosen]

    def _requeue(self, batch: Sequence[BleCommand]) -> None:
        """Put back commands whose write failed, unless a newer one is already pending."""
        with self._lock:
            for c in batch:
                self._pending.setdefault((c.chain, c.address), c)
            self._in_flight = 0

    def _restore(self) -> None:
        """After a reconnect: everything running (and anything unsent) goes first."""
        with self._lock:
            restored = {
                k: c for k, c in self._wanted.items() if c.start or k in self._pending
            }
            for k, c in self._pending.items():  # keys never in _wanted cannot exist; be safe
                restored.setdefault(k, c)
            self._pending = restored

    async def _sleep_or_stop(self, delay: float) -> None:
        """Back-off wait, cut short by a stop request or by close() (stops are pending)."""
        assert self._stop_evt is not None and self._hurry is not None
        if self._hurry.is_set():  # closing: retry soon, but never in a tight loop
            try:
                await asyncio.wait_for(self._stop_evt.wait(), min(delay, _HURRY_PAUSE_S))
            except TimeoutError:
                pass
            return
        waits = [asyncio.ensure_future(e.wait()) for e in (self._stop_evt, self._hurry)]
        try:
            await asyncio.wait(waits, timeout=delay, return_when=asyncio.FIRST_COMPLETED)
        finally:
            for w in waits:
                w.cancel()

    async def _run(self) -> None:
        self._wake = asyncio.Event()
        self._stop_evt = asyncio.Event()
        self._hurry = asyncio.Event()
        try:
            await self._connect()
        except BaseException as err:
            self._open_error = err
            await self._drop_client()
            self._opened.set()
            return
        self._opened.set()
        lo, hi = self.backoff
        delay = lo
        try:
            while not self._stopping:
                if not self._connected:
                    if self._client is not None:
                        await self._drop_client()
                    if not self.reconnect:
                        with self._cond:
                            self._failed = self._last_error or "disconnected"
                            self._cond.notify_all()
                        return
                    with self._lock:
                        self._delays.append(delay)
                    await self._sleep_or_stop(delay)
                    if self._stopping:
                        break
                    try:
                        await self._connect()
                    except Exception as err:  # noqa: BLE001 - retried with back-off
                        with self._lock:
                            self._last_error = f"reconnect failed: {_backend_reason(err)}"
                        await self._drop_client()
                        delay = min(delay * 2.0, hi)
                        continue
                    with self._lock:
                        self._reconnects += 1
                    delay = lo
                    self._restore()
                    continue
                batch = self._take_batch()
                if not batch:
                    await self._wake.wait()
                    self._wake.clear()
                    continue
                await self._write(batch)
        finally:
            await self._drop_client()

    async def _write(self, batch: list[BleCommand]) -> None:
        client = self._client
        try:
            if not client.is_connected:
                raise ConnectionError("device not connected")
            if self.protocol == "json":  # one object per write (or json_per_write), each stop twice
                frames = encode_ble_json(batch, self.json_per_write)
            else:
                frames = encode_ble(batch, self.per_write)
            for frame in frames:
                await asyncio.wait_for(
                    client.write_gatt_char(self.characteristic_uuid, frame, response=True),
                    self.write_timeout,
                )
                self._log_write(self.protocol, frame)
                with self._lock:
                    self._frames += 1
        except Exception as err:  # noqa: BLE001 - any failure means: reconnect and retry
            self._requeue(batch)
            reason = (
                f"write timed out after {self.write_timeout:g} s"
                if isinstance(err, TimeoutError)
                else f"write failed: {type(err).__name__}: {err}"
            )
            with self._cond:
                self._write_errors += 1
                self._last_error = reason
                self._connected = False
                self._cond.notify_all()
            return
        t_ack = time.perf_counter()
        with self._cond:
            self._commands += len(batch)
            self._in_flight = 0
            self._delivered.extend((t_ack, c) for c in batch)
            self._cond.notify_all()

    def take_delivered(self) -> list[tuple[float, BleCommand]]:
        """The commands the control unit acknowledged since the last call, with when (``time.perf_counter``).

        A write with response returns once the control unit has the bytes; the
        chain then forwards them in about 0.13 ms per hop (docs/vest.md), which
        this time does not include.  The frame loop uses it for what the person
        feels when flying the real vest.
        """
        with self._lock:
            out = list(self._delivered)
            self._delivered.clear()
        return out
