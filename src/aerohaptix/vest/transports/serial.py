"""Serial transport: a USB-UART adapter on one chain, or a control unit on USB.

Two wirings, chosen by ``mode``:

* ``"chain"``: a USB-UART adapter wired straight into one chain of units (the
  control unit left out). The port runs 115200 baud 8E1, as the units expect,
  and carries chain bytes (:func:`aerohaptix.protocol.encode_chain`). Only one
  chain is reachable, so a command for any other chain raises
  :class:`SerialChainError` naming it: nothing is silently dropped.
* ``"control-unit"``: a control unit on a USB serial port that takes the same
  60-byte frames it takes over BLE (:func:`aerohaptix.protocol.encode_ble`),
  written as-is; 8N1 unless ``parity`` says otherwise.

Every write is bounded by ``write_timeout`` so a stuck adapter cannot stall a
control loop; serial errors become :class:`TransportError`. ``port`` may be a
device path (``/dev/ttyUSB0``, ``COM3``) or any pyserial URL (``loop://``,
``socket://host:port``, ``rfc2217://...``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from aerohaptix.protocol import (
    BAUD_RATE,
    BLE_FRAME_SIZE,
    BLE_PER_WRITE_DEFAULT,
    BLE_SLOTS,
    MAX_CHAIN,
    BleCommand,
    ProtocolError,
    encode_ble,
    encode_chain,
)
from aerohaptix.vest.transports.base import Transport, TransportError

__all__ = ["SERIAL_MODES", "SerialChainError", "SerialTransport"]

SERIAL_MODES = ("chain", "control-unit")
"""The wirings :class:`SerialTransport` supports."""

_PARITIES = {"N": "N", "E": "E", "O": "O", "none": "N", "even": "E", "odd": "O"}


class SerialChainError(TransportError, ValueError):
    """A command for a chain the serial adapter is not wired to."""


def _import_serial() -> Any:
    try:
        import serial
    except ImportError as err:  # pragma: no cover - pyserial is a dependency
        raise TransportError(
            "serial", f"pyserial is not installed ({err}); install it with `pip install pyserial`"
        ) from err
    return serial


class SerialTransport(Transport):
    """The vest over a serial port: one chain (``mode="chain"``) or a control unit.

    ``chain`` is the chain the adapter is wired to (chain mode only).
    ``per_write`` (1..20) commands go in each write (each frame, in control-unit
    mode). ``parity`` (``"N"``, ``"E"``, ``"O"``) defaults to even for a chain
    and none for a control unit. :meth:`close` stops every unit this transport
    ever started before it closes the port.
    """

    name = "serial"

    def __init__(
        self,
        port: str,
        *,
        mode: str = "chain",
        chain: int = 0,
        baudrate: int = BAUD_RATE,
        per_write: int = BLE_PER_WRITE_DEFAULT,
        write_timeout: float = 0.5,
        parity: str | None = None,
        close_repeats: int = 3,
        repeat_gap_s: float = 0.02,
    ) -> None:
        if not isinstance(port, str) or not port:
            raise ValueError(f"port must be a device path or pyserial URL, got {port!r}")
        if mode not in SERIAL_MODES:
            raise ValueError(f"mode must be one of {', '.join(SERIAL_MODES)}, got {mode!r}")
        if type(chain) is not int or not 0 <= chain <= MAX_CHAIN:
            raise ValueError(f"chain must be an integer in 0..{MAX_CHAIN}, got {chain!r}")
        if mode == "control-unit" and chain != 0:
            raise ValueError(
                f"chain={chain} applies only to mode 'chain'; a control unit addresses "
                "chains itself"
            )
        if type(baudrate) is not int or baudrate <= 0:
            raise ValueError(f"baudrate must be a positive integer, got {baudrate!r}")
        if type(per_write) is not int or not 1 <= per_write <= BLE_SLOTS:
            raise ValueError(f"per_write must be an integer in 1..{BLE_SLOTS}, got {per_write!r}")
        if not isinstance(write_timeout, int | float) or not write_timeout > 0:
            raise ValueError(f"write_timeout must be a positive number of seconds, got {write_timeout!r}")
        if parity is None:
            parity = "E" if mode == "chain" else "N"
        if parity not in _PARITIES:
            raise ValueError(f"parity must be one of N, E, O, got {parity!r}")
        self.port = port
        self.mode = mode
        self.chain = chain
        self.baudrate = baudrate
        self.per_write = per_write
        self.write_timeout = float(write_timeout)
        self.parity = _PARITIES[parity]
        if type(close_repeats) is not int or not 1 <= close_repeats <= 10:
            raise ValueError(f"close_repeats must be an integer in 1..10, got {close_repeats!r}")
        if not isinstance(repeat_gap_s, int | float) or not 0.0 <= repeat_gap_s <= 1.0:
            raise ValueError(f"repeat_gap_s must be in 0..1 s, got {repeat_gap_s!r}")
        self.close_repeats = close_repeats
        self.repeat_gap_s = float(repeat_gap_s)
        self._ser: Any = None
        self._started: set[tuple[int, int]] = set()
        self.bytes_written = 0
        """Bytes written to the port so far."""

    @property
    def is_open(self) -> bool:
        """True while the port is open."""
        return self._ser is not None and bool(getattr(self._ser, "is_open", False))

    @property
    def serial_settings(self) -> dict[str, Any]:
        """The open port's pyserial settings (baudrate, bytesize, parity, stopbits, ...)."""
        if not self.is_open:
            raise TransportError("serial", f"{self.port} is not open")
        return dict(self._ser.get_settings())

    def open(self) -> None:
        """Open the port (8 data bits, 1 stop bit, the configured parity)."""
        if self.is_open:
            return
        serial = _import_serial()
        try:
            self._ser = serial.serial_for_url(
                self.port,
                baudrate=self.baudrate,
                bytesize=serial.EIGHTBITS,
                parity=self.parity,
                stopbits=serial.STOPBITS_ONE,
                timeout=0,
                write_timeout=self.write_timeout,
                exclusive=True if "://" not in self.port else None,
            )
        except (serial.SerialException, OSError, ValueError, *_termios_errors()) as err:
            self._ser = None  # termios.error: the tty refused its settings (pyserial lets it through)
            raise TransportError("serial", f"cannot open {self.port}: {err}") from err

    def send(self, commands: Sequence[BleCommand]) -> None:
        """Write ``commands`` now; every write is bounded by ``write_timeout``.

        In chain mode a batch with a command for another chain raises
        :class:`SerialChainError`; only the batch's stops for this chain are
        written (so a stop-all still reaches the units that can hear it).
        """
        cmds = list(commands)
        for i, c in enumerate(cmds):
            if not isinstance(c, BleCommand):
                raise ProtocolError(f"commands[{i}] must be a BleCommand, got {c!r}")
        if not self.is_open:
            raise TransportError("serial", f"{self.port} is not open")
        if self.mode == "chain":
            wrong = next((c for c in cmds if c.chain != self.chain), None)
            if wrong is not None:
                # Refuse the batch, but let its stops for this chain out first:
                # a stop never hurts, and a stop-all must not be lost to one bad chain.
                own_stops = [c for c in cmds if c.chain == self.chain and not c.start]
                if own_stops:
                    self._write_commands(own_stops)
                raise SerialChainError(
                    "serial",
                    f"command for chain {wrong.chain} (address {wrong.address}) but "
                    f"{self.port} is wired to chain {self.chain} only (mode 'chain'); "
                    "nothing but this chain's stops was sent; use a control unit "
                    "(--serial-mode control-unit or BLE) to reach several chains",
                )
        self._write_commands(cmds)

    def _write_commands(self, cmds: Sequence[BleCommand]) -> None:
        for k in range(0, len(cmds), self.per_write):
            chunk = cmds[k : k + self.per_write]
            if self.mode == "chain":
                self._write(encode_chain([c.to_chain() for c in chunk]))
            else:
                for frame in encode_ble(chunk, self.per_write):
                    self._write(frame)
            for c in chunk:
                if c.start:
                    self._started.add((c.chain, c.address))

    def _write(self, data: bytes) -> None:
        serial = _import_serial()
        try:
            n = self._ser.write(data)
        except serial.SerialTimeoutException as err:
            raise TransportError(
                "serial",
                f"write to {self.port} timed out after {self.write_timeout:g} s "
                "(adapter unplugged or output blocked?)",
            ) from err
        except (serial.SerialException, OSError) as err:
            raise TransportError("serial", f"write to {self.port} failed: {err}") from err
        if n is not None and n != len(data):
            raise TransportError("serial", f"short write to {self.port}: {n} of {len(data)} bytes")
        self.bytes_written += len(data)
        self._log_write("chain" if self.mode == "chain" else "slots", data)

    def close(self) -> None:
        """Stop every unit ever started (``close_repeats`` times), then close the port.

        The units never answer, so the stops cannot be verified; they are
        repeated instead, each after the line has drained and been idle for
        ``repeat_gap_s``: a control unit cuts its serial input into batches at
        idle gaps and drops a batch that stray or lost bytes left with a length
        that is not a multiple of 3, so a later batch gets through. (In chain
        mode the units re-synchronise on every address byte.) The port is closed
        whatever happens; if the stops could not be written,
        :class:`TransportError` is raised afterwards (units may still be running).
        """
        ser = self._ser
        if ser is None:
            return
        failed: TransportError | None = None
        try:
            if self._started and self.is_open:
                stops = [BleCommand(g, a, False) for g, a in sorted(self._started)]
                for _ in range(self.close_repeats):
                    try:
                        self._pause()
                        self.send(stops)
                    except TransportError as err:
                        failed = err
                        break
                if failed is None:
                    self._pause()
        finally:
            self._ser = None
            try:
                ser.close()
            except Exception:  # noqa: BLE001 - closing is best effort
                pass
        if failed is not None:
            raise TransportError(
                "serial",
                f"closed {self.port}, but the stops for {len(self._started)} unit(s) could not "
                f"be written ({failed.reason}); those units may still be running",
            ) from failed

    def _pause(self) -> None:
        """Silence long enough for the control unit to end its batch.

        ``repeat_gap_s`` plus the wire time of a full frame; no ``flush()``, which
        has no timeout and would hang on a stuck adapter.
        """
        if self.repeat_gap_s and self.mode == "control-unit":
            import time

            time.sleep(self.repeat_gap_s + BLE_FRAME_SIZE * 11 / self.baudrate)

    def __repr__(self) -> str:
        extra = f", chain={self.chain}" if self.mode == "chain" else ""
        return f"SerialTransport({self.port!r}, mode={self.mode!r}{extra}, open={self.is_open})"


def _termios_errors() -> tuple[type[BaseException], ...]:
    try:
        import termios
    except ImportError:  # pragma: no cover - Windows
        return ()
    return (termios.error,)
