"""Build the control-unit firmware core (firmware/control-unit/src/cu_core.c) with the host compiler.

Used by the firmware tests: the same C file the board compiles, loaded with
ctypes (``build`` + ``load`` + :class:`Core`), and the fuzz driver
(firmware/control-unit/test/fuzz_core.c) built as a program under
AddressSanitizer and UndefinedBehaviorSanitizer (``build_fuzz``). Both call
``pytest.skip`` when no C compiler is installed.
"""

from __future__ import annotations

import ctypes
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FW_DIR = ROOT / "firmware" / "control-unit"
CORE_DIR = FW_DIR / "src"
FUZZ_SRC = FW_DIR / "test" / "fuzz_core.c"
WARNINGS = ["-std=c99", "-Wall", "-Wextra", "-Werror", "-pedantic"]

PROTO_SLOTS, PROTO_JSON = 0, 1
EV_BOOT, EV_REFUSED, EV_PARTIAL, EV_WATCHDOG, EV_DISCONNECT = 1, 2, 3, 4, 5
(R_NONE, R_QUEUE_FULL, R_TOO_LONG, R_LENGTH, R_CHAIN, R_NOT_JSON, R_FIELD, R_TOO_MANY,
 R_SERIAL) = range(9)
F_NONE, F_ADDR, F_MODE, F_DUTY, F_FREQ, F_WAVE = range(6)
QUEUE_LEN = 8
WRITE_MAX = 512
EVENT_SIZE = 12


class CuEvent(ctypes.Structure):
    _fields_ = [("code", ctypes.c_uint8), ("reason", ctypes.c_uint8), ("seq", ctypes.c_uint16),
                ("index", ctypes.c_uint8), ("field", ctypes.c_uint8), ("executed", ctypes.c_uint8),
                ("dropped", ctypes.c_uint8), ("value", ctypes.c_int32)]

    def as_tuple(self) -> tuple[int, ...]:
        return tuple(getattr(self, n) for n, _ in self._fields_)


WRITE_FN = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_uint8, ctypes.POINTER(ctypes.c_uint8), ctypes.c_size_t)
EVENT_FN = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.POINTER(CuEvent))
LOCK_FN = ctypes.CFUNCTYPE(None, ctypes.c_void_p, ctypes.c_int)


class CuHooks(ctypes.Structure):
    _fields_ = [("write", WRITE_FN), ("event", EVENT_FN), ("lock", LOCK_FN), ("ctx", ctypes.c_void_p)]


class CuConfig(ctypes.Structure):
    _fields_ = [("watchdog_ms", ctypes.c_uint32), ("serial_gap_ms", ctypes.c_uint32),
                ("serial_resync", ctypes.c_uint8), ("protocol", ctypes.c_uint8),
                ("chain_count", ctypes.c_uint8)]


class CuStats(ctypes.Structure):
    _fields_ = [(n, ctypes.c_uint32) for n in
                ("writes", "rejected", "commands", "skipped_bytes", "watchdog_trips", "disconnects",
                 "refused_cmds", "dropped_objects", "queue_refused", "boot_trips", "chain_bytes")]


def _cc() -> str:
    cc = shutil.which("gcc") or shutil.which("cc") or shutil.which("clang")
    if cc is None:
        pytest.skip("no C compiler: the firmware core is not built here")
    return cc


def _run(cmd: list[str]) -> None:
    res = subprocess.run(cmd, capture_output=True, text=True, check=False)
    assert res.returncode == 0, f"{' '.join(cmd)}\n{res.stderr}"


def build(out_dir: Path) -> Path:
    """The core as a shared library (-O2, warnings as errors)."""
    lib = out_dir / "libcu_core.so"
    _run([_cc(), *WARNINGS, "-O2", "-shared", "-fPIC", "-o", str(lib), str(CORE_DIR / "cu_core.c")])
    return lib


def build_fuzz(out_dir: Path) -> Path:
    """The fuzz driver and the core as one program under ASan and UBSan (any finding aborts)."""
    exe = out_dir / "fuzz_core"
    _run([_cc(), *WARNINGS, "-O1", "-g", "-fno-omit-frame-pointer",
          "-fsanitize=address,undefined", "-fno-sanitize-recover=all",
          "-I", str(CORE_DIR), "-o", str(exe), str(FUZZ_SRC), str(CORE_DIR / "cu_core.c")])
    return exe


class Core:
    """One cu_state in C memory; chain bytes the core writes are in :attr:`out`, events in :attr:`events`.

    ``boot_ms``: the time ``cu_init`` runs (its boot sweep lands in :attr:`boot_out`, its event
    in :attr:`boot_events`).
    """

    def __init__(self, lib: ctypes.CDLL, *, watchdog_ms: int = 2000, gap_ms: int = 2, resync: bool = True,
                 protocol: int = PROTO_SLOTS, chains: int = 16, boot_ms: int = 0):
        self.lib = lib
        self.chains = chains
        self.buf = ctypes.create_string_buffer(lib.cu_state_size())
        self.out: list[tuple[int, bytes]] = []
        self.events: list[CuEvent] = []
        self.locked = 0

        def _write(ctx, chain, data, n):
            self.out.append((int(chain), ctypes.string_at(data, n)))

        def _event(ctx, ev):
            self.events.append(CuEvent.from_buffer_copy(ctypes.string_at(ev, ctypes.sizeof(CuEvent))))

        def _lock(ctx, take):
            self.locked += 1 if take else -1
            assert self.locked in (0, 1), "lock taken twice or released unheld"

        self._hooks = CuHooks(WRITE_FN(_write), EVENT_FN(_event), LOCK_FN(_lock), None)  # keep references
        cfg = CuConfig(watchdog_ms, gap_ms, 1 if resync else 0, protocol, chains)
        lib.cu_init(self.buf, ctypes.byref(cfg), ctypes.byref(self._hooks), ctypes.c_uint32(boot_ms))
        self.boot_out = self.take()
        self.boot_events = self.take_events()

    def ble(self, data: bytes, now_ms: int) -> int:
        """One write processed at once (``cu_ble_write``): commands executed or -1."""
        return self.lib.cu_ble_write(self.buf, data, len(data), ctypes.c_uint32(now_ms))

    def receive(self, data: bytes) -> int:
        """One write handed over by the radio task (``cu_ble_receive``): its sequence number or 0."""
        return self.lib.cu_ble_receive(self.buf, data, len(data))

    def serial(self, data: bytes, now_ms: int) -> None:
        self.lib.cu_serial_input(self.buf, data, len(data), ctypes.c_uint32(now_ms))

    def poll(self, now_ms: int) -> None:
        self.lib.cu_poll(self.buf, ctypes.c_uint32(now_ms))

    def disconnect(self, now_ms: int) -> None:
        self.lib.cu_disconnect(self.buf, ctypes.c_uint32(now_ms))

    def any_running(self) -> bool:
        return bool(self.lib.cu_any_running(self.buf))

    @property
    def stats(self) -> CuStats:
        return self.lib.cu_get_stats(self.buf).contents

    def take(self) -> list[tuple[int, bytes]]:
        out, self.out = self.out, []
        return out

    def take_events(self) -> list[CuEvent]:
        ev, self.events = self.events, []
        return ev


def pack_event(lib: ctypes.CDLL, ev: CuEvent) -> bytes:
    out = (ctypes.c_uint8 * EVENT_SIZE)()
    lib.cu_event_pack(ctypes.byref(ev), out)
    return bytes(out)


def load(lib_path: Path) -> ctypes.CDLL:
    lib = ctypes.CDLL(str(lib_path))
    lib.cu_state_size.restype = ctypes.c_size_t
    lib.cu_ble_write.restype = ctypes.c_int
    lib.cu_ble_write.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_size_t, ctypes.c_uint32]
    lib.cu_ble_receive.restype = ctypes.c_uint16
    lib.cu_ble_receive.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_size_t]
    lib.cu_serial_input.argtypes = [ctypes.c_void_p, ctypes.c_char_p, ctypes.c_size_t, ctypes.c_uint32]
    lib.cu_poll.argtypes = [ctypes.c_void_p, ctypes.c_uint32]
    lib.cu_disconnect.argtypes = [ctypes.c_void_p, ctypes.c_uint32]
    lib.cu_any_running.argtypes = [ctypes.c_void_p]
    lib.cu_init.argtypes = [ctypes.c_void_p, ctypes.POINTER(CuConfig), ctypes.POINTER(CuHooks), ctypes.c_uint32]
    lib.cu_get_stats.argtypes = [ctypes.c_void_p]
    lib.cu_get_stats.restype = ctypes.POINTER(CuStats)
    lib.cu_event_pack.argtypes = [ctypes.POINTER(CuEvent), ctypes.POINTER(ctypes.c_uint8)]
    return lib
