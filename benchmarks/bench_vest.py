"""Vest benchmarks: frame diff + encode speed, emulated chain latency, command order.

Run: ``python benchmarks/bench_vest.py``. Prints markdown tables; every figure is
a ratio against a baseline measured in the same run, with the absolute value.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np

from _machine import describe
from aerohaptix.protocol import BleCommand, encode_ble
from aerohaptix.vest import Transport, Vest, VirtualTransport, VirtualVest, builtin_layout
from aerohaptix.vest.latency import (
    PAPER_CHAIN_S,
    chain_unit_latency,
    chains_in_parallel,
    compare_orders,
    full_update_latency,
)


class _Null(Transport):
    """Accepts commands and does nothing: isolates the Vest's own work."""

    name = "null"

    def __init__(self) -> None:
        self._open = False

    def open(self) -> None:
        self._open = True

    def close(self) -> None:
        self._open = False

    @property
    def is_open(self) -> bool:
        return self._open

    def send(self, commands: Sequence[BleCommand]) -> None:
        pass


class _FramedVest(VirtualVest):
    """A VirtualVest the transport must hand real frames to (its receive_ble is overridden).

    The transport then takes the byte-level route: ``encode_ble`` into 60-byte writes,
    then ``receive_ble`` parses each slot again, as before the transport's fast path.
    """

    def receive_ble(self, frame, t=None):
        return super().receive_ble(frame, t)


def _multicbf_like(n: int, frames: int, rng: np.random.Generator) -> list[np.ndarray]:
    """A sparse frame sequence as MultiCBF gives it: at most 2 actuators on, every frame a change.

    Each frame changes one thing: a level steps up or down, an active actuator
    moves to another one, one switches on or off. (In the simulated flights levels
    change on about 1 frame in 4; unchanged frames never reach ``Vest.set`` there.)
    """
    out = []
    lv = np.zeros(n, np.int64)
    for _ in range(frames):
        on = np.flatnonzero(lv)
        r = rng.random()
        if on.size == 0 or (on.size < 2 and r < 0.3):
            lv[rng.choice(np.flatnonzero(lv == 0))] = rng.integers(1, 16)
        elif r < 0.55:
            i = rng.choice(on)
            lv[i] = int(np.clip(lv[i] + rng.choice([-3, -1, 1, 3]), 1, 15))
        elif r < 0.85:
            i, j = rng.choice(on), rng.choice(np.flatnonzero(lv == 0))
            lv[j], lv[i] = lv[i], 0
        else:
            lv[rng.choice(on)] = 0
        out.append(lv.copy())
    return out


def _best_us(fn, frames, repeat=5) -> float:
    best = float("inf")
    for _ in range(repeat):
        t = time.perf_counter()
        for f in frames:
            fn(f)
        best = min(best, (time.perf_counter() - t) / len(frames))
    return best * 1e6


def main() -> None:
    print(describe())
    layout = builtin_layout()
    n = len(layout)
    rng = np.random.default_rng(0)
    full = [rng.integers(1, 16, n) for _ in range(2000)]  # every actuator changes
    sparse = []  # MultiCBF-like: two actuators on, moving around
    for _ in range(2000):
        lv = np.zeros(n, np.int64)
        lv[rng.choice(n, 2, replace=False)] = rng.integers(1, 16, 2)
        sparse.append(lv)

    acts = layout.actuators

    def naive(levels):  # the straightforward loop: build and encode every actuator, every frame
        cmds = []
        for a, lv in zip(acts, levels.tolist(), strict=True):
            if lv:
                cmds.append(BleCommand(a.chain, a.address, True, lv, 2))
            else:
                cmds.append(BleCommand(a.chain, a.address, False))
        return encode_ble(cmds)

    vest = Vest(layout, _Null(), keepalive_hz=0, install_signal_handlers=False)
    vest.open()

    def vest_set(levels):
        return encode_ble(vest.set(levels))

    rows = []
    for label, frames in (("full 32-actuator frame", full), ("sparse frame (2 on)", sparse)):
        base = _best_us(naive, frames)
        ours = _best_us(vest_set, frames)
        rows.append((label, ours, base))
    only_set = _best_us(vest.set, full)
    vest.close()

    emu = Vest(layout, VirtualTransport(VirtualVest.from_layout(layout), clock=lambda: 0.0),
               keepalive_hz=0, install_signal_handlers=False)
    emu.open()
    with_emulator = _best_us(emu.set, full[:300], repeat=3)
    emu.close()

    # Vest.set with the virtual vest in the loop, as the simulator runs it: a 50 Hz clock
    multicbf = _multicbf_like(n, 3000, rng)
    in_loop = {}
    for label, vv, proto in (("fast path", VirtualVest, "slots"), ("encoded frames", _FramedVest, "slots"),
                             ("JSON", VirtualVest, "json")):
        best = float("inf")
        for _ in range(7):
            clock = [0.0]
            v = Vest(layout, VirtualTransport(vv.from_layout(layout), clock=lambda c=clock: c[0], protocol=proto),
                     keepalive_hz=0, install_signal_handlers=False, firmware="v1-json" if proto == "json" else "v1")
            v.open()
            t = time.perf_counter()
            for k, f in enumerate(multicbf):
                clock[0] = 0.02 * k
                v.set(f)
            best = min(best, (time.perf_counter() - t) / len(multicbf))
            v.close()
        in_loop[label] = best * 1e6

    print("## Vest.set: diff + encode per frame\n")
    print("| frame | Vest.set + encode_ble (us) | naive loop (us) | ratio |")
    print("|---|---:|---:|---:|")
    for label, ours, base in rows:
        print(f"| {label} | {ours:.1f} | {base:.1f} | {ours / base:.3f} |")
    print(f"\nVest.set alone (full frame, commands only): {only_set:.1f} us; "
          f"with the emulator as transport: {with_emulator:.1f} us per full frame.\n")

    print("## Vest.set with the VirtualTransport in the loop (MultiCBF-like sparse frames)\n")
    print("| transport path | us per changed frame | ratio |")
    print("|---|---:|---:|")
    base = in_loop["encoded frames"]
    print(f"| fast path (commands to the emulator, no frames) | {in_loop['fast path']:.1f} | "
          f"{in_loop['fast path'] / base:.3f} |")
    print(f"| encoded frames (encode_ble + receive_ble, the byte-level route) | {base:.1f} | 1.000 |")
    print(f"| JSON (the study's firmware, the default vest: encode_ble_json + the firmware's parse, "
          f"a write per command) | {in_loop['JSON']:.1f} | {in_loop['JSON'] / base:.3f} |")
    print()

    lat20 = chain_unit_latency(19)
    lat20_stop = chain_unit_latency(19, start=False)
    print("## Emulated chain latency, 20th unit\n")
    print("| command | emulated (ms) | paper (ms) | ratio |")
    print("|---|---:|---:|---:|")
    print(f"| start (2 bytes) | {lat20 * 1e3:.3f} | {PAPER_CHAIN_S * 1e3:.3f} | {lat20 / PAPER_CHAIN_S:.3f} |")
    print(f"| stop (1 byte) | {lat20_stop * 1e3:.3f} | {PAPER_CHAIN_S * 1e3:.3f} | "
          f"{lat20_stop / PAPER_CHAIN_S:.3f} |")

    cmp = compare_orders(layout, protocol="slots")
    cmp20 = compare_orders(layout, per_write=20, protocol="slots")
    cmpj = compare_orders(layout, protocol="json")  # the study's firmware: one command a write
    print("\n## Full 32-actuator update over 4 chains: worst-unit latency\n")
    print("| per write | part | farthest-first (ms) | naive (ms) | ratio |")
    print("|---:|---|---:|---:|---:|")
    for pw, c in ((10, cmp), (20, cmp20), ("1 (json)", cmpj)):
        o, nv = c.optimised, c.naive
        print(f"| {pw} | send -> unit (BLE included) | {o.worst_s * 1e3:.3f} | {nv.worst_s * 1e3:.3f} | "
              f"{o.worst_s / nv.worst_s:.3f} |")
        print(f"| {pw} | chain part (write arrival -> unit) | {o.worst_wire_s * 1e3:.3f} | "
              f"{nv.worst_wire_s * 1e3:.3f} | {o.worst_wire_s / nv.worst_wire_s:.3f} |")

    # issue 19: every control unit writes its chains one after another (EspSoftwareSerial); the
    # figures before it assumed parallel lines; and the JSON firmware takes up to 7 objects a write
    ideal = builtin_layout("ideal-32")
    seq, par = full_update_latency(ideal), chains_in_parallel(ideal)
    j1 = full_update_latency(layout, protocol="json", order="naive")
    j7 = full_update_latency(layout, protocol="json", order="naive", json_per_write=7)
    print("\n## Chains one after another (the firmware) against in parallel (the old model), and JSON batching\n")
    print("| full update | figure | this model (ms) | baseline (ms) | ratio |")
    print("|---|---|---:|---:|---:|")
    print(f"| ideal-32, slots, 10 a write, farthest-first | chain part: one after another vs parallel | "
          f"{seq.worst_wire_s * 1e3:.3f} | {par.worst_wire_s * 1e3:.3f} | {seq.worst_wire_s / par.worst_wire_s:.3f} |")
    print(f"| ideal-32, slots, 10 a write, farthest-first | send -> last unit | {seq.worst_s * 1e3:.3f} | "
          f"{par.worst_s * 1e3:.3f} | {seq.worst_s / par.worst_s:.3f} |")
    print(f"| aerohaptix-32, JSON, layout order | 7 objects a write ({j7.writes} writes) vs 1 ({j1.writes}) | "
          f"{j7.worst_s * 1e3:.3f} | {j1.worst_s * 1e3:.3f} | {j7.worst_s / j1.worst_s:.3f} |")


if __name__ == "__main__":
    main()
