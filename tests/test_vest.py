"""The Vest: minimal diffs, ordering, keep-alive and the stop-all guarantees."""

from __future__ import annotations

import itertools
import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aerohaptix.protocol import BYTE_TIME_S, BleCommand, encode_ble
from aerohaptix.vest import (
    Layout,
    LevelError,
    Transport,
    TransportError,
    Vest,
    VestError,
    VirtualTransport,
    VirtualVest,
    builtin_layout,
    order_commands,
)
from aerohaptix.vest.latency import full_update_latency

# the authors' vest behind a slots control unit: the generic vest semantics (stop-all at open and
# close, keep-alive, farthest-first); the study's JSON firmware's own rules are tested below
LAYOUT = Layout.from_dict({**builtin_layout().to_dict(), "firmware": "v1"})
STUDY = builtin_layout()
N = len(LAYOUT)
SRC = str(Path(__file__).resolve().parents[1] / "src")


def _vest(**kw):
    clock = [0.0]
    emu = VirtualVest.from_layout(LAYOUT, **kw.pop("emu", {}))
    tr = VirtualTransport(emu, clock=lambda: clock[0])
    kw.setdefault("keepalive_hz", 0)
    kw.setdefault("install_signal_handlers", False)
    return Vest(LAYOUT, tr, **kw), emu, clock


def _running_actuators(emu):
    """{actuator index: (duty, freq)} of the layout's actuators that run on the emulator."""
    out = {}
    for i, a in enumerate(LAYOUT.actuators):
        s = emu.unit(a.chain, a.address)
        if s.running:
            out[i] = (s.duty, s.freq)
    return out


@settings(max_examples=40, deadline=None)
@given(
    frames=st.lists(
        st.tuples(st.lists(st.integers(0, 15), min_size=N, max_size=N), st.integers(0, 7)),
        min_size=1,
        max_size=6,
    ),
    sparse=st.booleans(),
)
def test_set_sends_exactly_the_changes(frames, sparse):
    vest, emu, clock = _vest()
    with vest:
        prev = np.zeros(N, int)
        prev_f = np.full(N, 2)
        for k, (levels, f) in enumerate(frames):
            lv = np.array(levels)
            if sparse:  # mostly unchanged frames, the usual case
                lv = np.where(np.arange(N) % 5 == k % 5, lv, prev)
            clock[0] = 1.0 + k
            sent = vest.set(lv, freq=f)
            changed = {i for i in range(N) if lv[i] != prev[i] or (lv[i] > 0 and f != prev_f[i])}
            by_place = {(a.chain, a.address): i for i, a in enumerate(LAYOUT.actuators)}
            got = {by_place[(c.chain, c.address)] for c in sent}
            assert got == changed and len(sent) == len(changed)
            for c in sent:
                i = by_place[(c.chain, c.address)]
                assert c.start == (lv[i] > 0)
                if c.start:
                    assert (c.duty, c.freq) == (lv[i], f)
            assert np.array_equal(vest.levels, lv)
            want = {i: (int(lv[i]), f if lv[i] else 0) for i in range(N) if lv[i]}
            got_run = _running_actuators(emu)
            assert {i: d for i, (d, _) in got_run.items()} == {i: d for i, (d, _) in want.items()}
            prev, prev_f = lv, np.full(N, f)
    assert _running_actuators(emu) == {}


def test_mapping_frequency_and_noop():
    vest, emu, _ = _vest(frequency=3)
    with vest:
        a = LAYOUT.actuators[5]
        sent = vest.set({a.id: 9})
        assert sent == [BleCommand(a.chain, a.address, True, 9, 3)]
        assert vest.set({a.id: 9}) == []  # nothing changed: nothing sent
        sent = vest.set({a.id: 9}, freq=6)  # a frequency change resends
        assert sent == [BleCommand(a.chain, a.address, True, 9, 6)]
        assert emu.unit(a.chain, a.address).freq == 6
        sent = vest.set({a.id: 0})
        assert sent == [BleCommand(a.chain, a.address, False)]
        assert vest.set({a.id: 0}, freq=1) == []  # a stopped actuator ignores frequency
        # per-actuator frequency
        f = np.arange(N) % 8
        vest.set(np.full(N, 4), freq=f)
        assert [emu.unit(x.chain, x.address).freq for x in LAYOUT.actuators] == list(f)


def test_startup_units_are_on_while_open():
    vest, emu, _ = _vest()
    with vest:
        for s in LAYOUT.startup:
            assert emu.unit(s.chain, s.address) == (True, s.duty, s.freq, False)
    for s in LAYOUT.startup:
        assert not emu.unit(s.chain, s.address).running


@pytest.mark.parametrize(
    ("levels", "match"),
    [
        (np.zeros(N - 1, int), "one value per actuator"),
        (np.r_[np.zeros(N - 1, int), 16], rf"levels\[{N - 1}\] = 16 .*out of range"),
        (np.r_[np.zeros(3), 2.5, np.zeros(N - 4)], r"levels\[3\] = 2.5"),
        ({999: 3}, "no actuator with id 999"),
        ({LAYOUT.actuators[0].id: -1}, f"actuator id {LAYOUT.actuators[0].id} has level -1"),
        ([0] * 4 + ["x"] + [0] * (N - 5), r"levels\[4\]"),
    ],
)
def test_bad_levels_name_index_and_value(levels, match):
    vest, _, _ = _vest()
    with vest:
        with pytest.raises(LevelError, match=match):
            vest.set(levels)
        with pytest.raises(LevelError, match="freq"):
            vest.set(np.zeros(N, int), freq=8)


def test_integral_floats_are_accepted():
    vest, emu, _ = _vest()
    with vest:
        vest.set(np.full(N, 3.0))
        assert len(_running_actuators(emu)) == N


def test_farthest_first_order():
    cmds = [BleCommand(c, a, True, 1, 0) for c in (0, 1) for a in (1, 5, 3)]
    got = order_commands(cmds)
    assert [(c.address, c.chain) for c in got] == [(5, 0), (5, 1), (3, 0), (3, 1), (1, 0), (1, 1)]
    assert order_commands(cmds, "naive") == cmds
    with pytest.raises(ValueError, match="order"):
        order_commands(cmds, "random")
    vest, _, _ = _vest()
    with vest:
        sent = vest.set(np.full(N, 5))
        assert [c.address for c in sent] == sorted((c.address for c in sent), reverse=True)
    naive, _, _ = _vest(order="naive")
    with naive:
        sent = naive.set(np.full(N, 5))
        assert [(c.chain, c.address) for c in sent] == [(a.chain, a.address) for a in LAYOUT]


@settings(max_examples=40, deadline=None)
@given(st.lists(st.integers(0, 15), min_size=N, max_size=N), st.integers(1, 20))
def test_farthest_first_is_never_slower_than_naive(levels, per_write):
    if not any(levels):
        levels[0] = 1
    # On the idealised layout (8 units per chain, naive order ending on a far unit) strictly.
    ideal = builtin_layout("ideal-32")
    fast = full_update_latency(ideal, levels=levels, order="farthest-first", per_write=per_write)
    slow = full_update_latency(ideal, levels=levels, order="naive", per_write=per_write)
    assert fast.worst_s <= slow.worst_s + 1e-12
    # On the authors' vest the naive (file) order ends on address 1 too, so the last write
    # can hold a 2-byte start under farthest-first against a 1-byte stop: one byte time at most.
    fast = full_update_latency(LAYOUT, levels=levels, order="farthest-first", per_write=per_write)
    slow = full_update_latency(LAYOUT, levels=levels, order="naive", per_write=per_write)
    assert fast.worst_s <= slow.worst_s + BYTE_TIME_S + 1e-12


def test_stop_all_on_exception_in_with_block():
    vest, emu, _ = _vest()
    with pytest.raises(ZeroDivisionError):
        with vest:
            vest.set(np.full(N, 7))
            assert len(_running_actuators(emu)) == N
            1 / 0  # noqa: B018
    assert emu.running() == {}
    assert not vest.transport.is_open


def test_close_stops_everything_and_set_after_close_fails():
    vest, emu, _ = _vest()
    vest.set(np.full(N, 2))  # opens on first use
    vest.stop_all()
    assert _running_actuators(emu) == {} and not vest.levels.any()
    assert len(emu.running()) == len(LAYOUT.startup)  # stop_all keeps the power converters
    vest.set(np.full(N, 2))
    vest.close()
    vest.close()  # idempotent
    assert emu.running() == {}
    with pytest.raises(VestError, match="closed"):
        vest.set(np.zeros(N, int))


def _lose_first(kind_mask):
    """A corruptor losing the first byte that matches ``kind_mask`` (address 0x00 / data 0x80)."""
    state = {"done": False}

    def corrupt(chain, hop, sym):
        if not state["done"] and (sym & 0x80) == kind_mask and hop == 0 and chain == 1:
            state["done"] = True
            return None
        return sym

    return corrupt


def test_keepalive_repairs_a_lost_start():
    vest, emu, _ = _vest()
    with vest:
        a = LAYOUT.units_on_chain(1)[-1]
        emu.corrupt = _lose_first(0x00)  # the start's address byte is lost on its first send
        vest.set({a.id: 6})
        assert not emu.unit(a.chain, a.address).running
        vest.refresh()
        assert emu.unit(a.chain, a.address) == (True, 6, 2, False)


def test_keepalive_thread_repairs_a_lost_start_and_a_lost_stop():
    vest, emu, clock = _vest(keepalive_hz=200.0)
    with vest:
        a = LAYOUT.units_on_chain(1)[2]
        emu.corrupt = _lose_first(0x80)  # the data byte is lost: unit left armed
        vest.set({a.id: 4})
        deadline = time.monotonic() + 5
        while not emu.unit(a.chain, a.address).running and time.monotonic() < deadline:
            time.sleep(0.005)
        assert emu.unit(a.chain, a.address) == (True, 4, 2, False)
        emu.corrupt = _lose_first(0x00)  # now the stop is lost
        vest.set({a.id: 0})
        while emu.unit(a.chain, a.address).running and time.monotonic() < deadline:
            time.sleep(0.005)
        assert not emu.unit(a.chain, a.address).running  # re-stopped in rotation
        assert vest.last_error is None


class _Flaky(Transport):
    """Wraps a VirtualTransport; fails the sends whose number is in ``fail``."""

    name = "flaky"

    def __init__(self, inner, fail):
        self.inner, self.fail, self.calls = inner, set(fail), []

    def open(self):
        self.inner.open()

    def close(self):
        self.inner.close()

    @property
    def is_open(self):
        return self.inner.is_open

    def send(self, commands):
        self.calls.append(list(commands))
        if len(self.calls) in self.fail:
            raise TransportError("flaky", f"send {len(self.calls)} failed")
        return self.inner.send(commands)


def test_transport_failure_stops_and_raises_vest_error():
    emu = VirtualVest.from_layout(LAYOUT)
    tr = _Flaky(VirtualTransport(emu, clock=lambda: 0.0), fail={3})
    vest = Vest(LAYOUT, tr, keepalive_hz=0, install_signal_handlers=False)
    with vest:
        vest.set(np.full(N, 5))  # call 2 (call 1: open)
        with pytest.raises(VestError, match="stop-all was attempted") as info:
            vest.set(np.full(N, 9))  # call 3 fails
        assert isinstance(info.value.__cause__, TransportError)
        assert all(not c.start for c in tr.calls[3]) and len(tr.calls[3]) >= N  # the stop-all
        assert _running_actuators(emu) == {}
        assert not vest.state_known
        sent = vest.set(np.full(N, 1))  # state unknown: everything is re-sent
        assert len(sent) == N + len(LAYOUT.startup) and vest.state_known
    assert emu.running() == {}


def test_transport_failure_on_close_is_raised():
    emu = VirtualVest.from_layout(LAYOUT)
    tr = _Flaky(VirtualTransport(emu, clock=lambda: 0.0), fail={3, 4})
    vest = Vest(LAYOUT, tr, keepalive_hz=0, install_signal_handlers=False)
    vest.set(np.full(N, 5))
    with pytest.raises(VestError, match="on close"):
        vest.close()
    assert not tr.is_open


def _assert_sigint_is_plain_again():
    """With no vest open, the coordinator's SIGINT handler is Python's plain Ctrl-C."""
    from aerohaptix.vest import stop

    assert not stop._open_vests()
    assert signal.getsignal(signal.SIGINT) in (stop._on_signal, signal.default_int_handler)
    with pytest.raises(KeyboardInterrupt):
        os.kill(os.getpid(), signal.SIGINT)
        time.sleep(1)


def test_sigint_stops_and_raises_keyboard_interrupt():
    vest, emu, _ = _vest(install_signal_handlers=True)
    with vest:
        vest.set(np.full(N, 5))
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
            time.sleep(1)  # the handler runs here
        # stopped by the handler itself, not by a close (the default handler would not)
        assert _running_actuators(emu) == {} and vest.is_open
    assert emu.running() == {}
    _assert_sigint_is_plain_again()


def test_sigterm_stops_then_chains_to_the_previous_handler():
    seen = []
    old = signal.signal(signal.SIGTERM, lambda s, f: seen.append(s))
    try:
        vest, emu, _ = _vest(install_signal_handlers=True)
        vest.open()
        vest.set(np.full(N, 5))
        os.kill(os.getpid(), signal.SIGTERM)
        time.sleep(0.2)
        assert seen == [signal.SIGTERM]
        assert emu.running() == {} and not vest.is_open
    finally:
        signal.signal(signal.SIGTERM, old)


_CHILD = textwrap.dedent(
    """
    import sys, time
    import numpy as np
    from aerohaptix.vest import Vest, Transport, builtin_layout

    class Log(Transport):
        name = "log"
        def __init__(self): self._open = False
        def open(self): self._open = True
        def close(self): self._open = False
        @property
        def is_open(self): return self._open
        def send(self, commands):
            for c in commands:
                print(f"{c.chain} {c.address} {int(c.start)} {c.duty}", flush=True)

    layout = builtin_layout()
    vest = Vest(layout, Log(), keepalive_hz=0, firmware="v1")  # slots: converters stopped too
    vest.set(np.full(len(layout), 7))
    print("ready", flush=True)
    if sys.argv[1] == "wait":
        time.sleep(30)
    """
)


def _final_states(lines):
    state = {}
    for line in lines:
        if line == "ready":
            continue
        c, a, s, _ = map(int, line.split())
        state[(c, a)] = s
    return state


@pytest.mark.parametrize("how", ["sigterm", "exit"])
def test_subprocess_stops_on_sigterm_and_at_exit(how):
    env = dict(os.environ, PYTHONPATH=SRC)
    p = subprocess.Popen(
        [sys.executable, "-c", _CHILD, "wait" if how == "sigterm" else "exit"],
        stdout=subprocess.PIPE, text=True, env=env,
    )
    assert p.stdout is not None
    lines = []
    for line in p.stdout:
        lines.append(line.strip())
        if line.strip() == "ready":
            break
    assert _final_states(lines) and any(_final_states(lines).values())
    if how == "sigterm":
        p.send_signal(signal.SIGTERM)
    rest = p.stdout.read()  # not communicate(): it would skip what the line iterator buffered
    p.wait(timeout=20)
    lines += rest.strip().splitlines()
    state = _final_states(lines)
    assert state and not any(state.values()), state
    assert p.returncode == (128 + signal.SIGTERM if how == "sigterm" else 0)  # SignalExit


@settings(max_examples=15, deadline=None)
@given(
    st.lists(
        st.tuples(st.integers(0, 1), st.integers(0, 9), st.booleans()),
        min_size=1, max_size=6, unique_by=lambda x: (x[0], x[1]),
    )
)
def test_farthest_first_is_optimal_within_one_write(spec):
    cmds = [BleCommand(c, a, s, 3 if s else 0, 1 if s else 0) for c, a, s in spec]

    def worst(order):
        emu = VirtualVest({0: 10, 1: 10})
        r = emu.receive_ble(encode_ble(order, 20)[0], 0.0)
        return max(c.applied_at for c in r.commands)

    best = min(worst(list(p)) for p in itertools.permutations(cmds))
    assert worst(order_commands(cmds)) <= best + 1e-12


class _CutShort(Transport):
    """Wraps a VirtualTransport; send number ``when`` delivers ``keep`` commands, then raises."""

    name = "cut-short"

    def __init__(self, inner, when, keep, exc=RuntimeError("transport bug")):
        self.inner, self.when, self.keep, self.exc, self.calls = inner, when, keep, exc, 0

    def open(self):
        self.inner.open()

    def close(self):
        self.inner.close()

    @property
    def is_open(self):
        return self.inner.is_open

    def send(self, commands):
        self.calls += 1
        if self.calls == self.when:
            self.inner.send(list(commands)[: self.keep])
            raise self.exc
        return self.inner.send(commands)


@pytest.mark.parametrize("exc", [RuntimeError("transport bug"), KeyboardInterrupt()])
def test_a_send_cut_short_by_any_exception_is_repaired_by_the_next_set(exc):
    emu = VirtualVest.from_layout(LAYOUT)
    tr = _CutShort(VirtualTransport(emu, clock=lambda: 0.0), when=2, keep=5, exc=exc)
    vest = Vest(LAYOUT, tr, keepalive_hz=0, install_signal_handlers=False)
    vest.open()  # send 1
    with pytest.raises(type(exc)):
        vest.set(np.full(N, 9))  # send 2: 5 units started, then the exception
    assert len(_running_actuators(emu)) == 5
    assert not vest.state_known
    vest.set(np.zeros(N, int))  # must not diff against the guess "all stopped"
    assert _running_actuators(emu) == {}
    vest.close()
    assert emu.running() == {}


def test_open_that_fails_closes_the_transport_again():
    emu = VirtualVest.from_layout(LAYOUT)
    tr = _Flaky(VirtualTransport(emu, clock=lambda: 0.0), fail={1})
    vest = Vest(LAYOUT, tr, keepalive_hz=0, install_signal_handlers=True)
    with pytest.raises(VestError, match="stop-all was attempted"):
        with vest:
            pass  # pragma: no cover - never entered
    assert not tr.is_open and not vest.is_open
    _assert_sigint_is_plain_again()


def test_close_over_a_transport_that_is_no_longer_open_is_an_error():
    vest, emu, _ = _vest()
    vest.set(np.full(N, 3))
    vest.transport.close()  # e.g. a link lost for good
    with pytest.raises(VestError, match="no longer open.*may still be running"):
        vest.close()
    assert len(_running_actuators(emu)) == N  # and indeed they still run


def test_failed_stops_on_exit_are_noted_on_the_original_exception():
    emu = VirtualVest.from_layout(LAYOUT)
    tr = _Flaky(VirtualTransport(emu, clock=lambda: 0.0), fail={3, 4})
    vest = Vest(LAYOUT, tr, keepalive_hz=0, install_signal_handlers=False)
    with pytest.raises(ZeroDivisionError) as info:
        with vest:
            vest.set(np.full(N, 5))
            1 / 0  # noqa: B018
    assert any("may still be running" in n for n in getattr(info.value, "__notes__", []))


class _SignalDuringClose(Transport):
    """Wraps a VirtualTransport; once armed, the next send raises SIGINT at itself first."""

    name = "signal-during-close"

    def __init__(self, inner):
        self.inner, self.armed = inner, False

    def open(self):
        self.inner.open()

    def close(self):
        self.inner.close()

    @property
    def is_open(self):
        return self.inner.is_open

    def send(self, commands):
        if self.armed:
            self.armed = False
            os.kill(os.getpid(), signal.SIGINT)  # the handler runs at the next bytecode
            time.sleep(0.05)
        return self.inner.send(commands)


def test_ctrl_c_during_close_is_held_until_the_stops_are_out():
    emu = VirtualVest.from_layout(LAYOUT)
    tr = _SignalDuringClose(VirtualTransport(emu, clock=lambda: 0.0))
    vest = Vest(LAYOUT, tr, keepalive_hz=0, install_signal_handlers=True)
    vest.set(np.full(N, 6))
    tr.armed = True
    with pytest.raises(KeyboardInterrupt):
        vest.close()
    assert emu.running() == {}
    assert not tr.is_open
    _assert_sigint_is_plain_again()


@pytest.mark.parametrize("hz", [float("inf"), float("nan"), -1.0])
def test_keepalive_rate_must_be_finite(hz):
    with pytest.raises(ValueError, match="keepalive_hz"):
        Vest(LAYOUT, keepalive_hz=hz)


def test_per_write_that_the_transport_would_ignore_is_refused():
    tr = VirtualTransport(VirtualVest.from_layout(LAYOUT), per_write=10)
    with pytest.raises(ValueError, match="per_write=20 differs .* per_write=10"):
        Vest(LAYOUT, tr, per_write=20)
    assert Vest(LAYOUT, tr, per_write=10).per_write == 10


_CHILD_TERM_IN_CLOSE = textwrap.dedent(
    """
    import os, signal
    import numpy as np
    from aerohaptix.vest import Vest, Transport, builtin_layout

    class Log(Transport):  # a SIGTERM arrives while close() sends its first stop
        name = "log"
        def __init__(self): self._open, self.closing = False, False
        def open(self): self._open = True
        def close(self): self._open = False
        @property
        def is_open(self): return self._open
        def send(self, commands):
            if self.closing:
                self.closing = False
                os.kill(os.getpid(), signal.SIGTERM)
            for c in commands:
                print(f"{c.chain} {c.address} {int(c.start)} {c.duty}", flush=True)

    layout = builtin_layout()
    tr = Log()
    vest = Vest(layout, tr, keepalive_hz=0, firmware="v1")
    vest.set(np.full(len(layout), 7))
    tr.closing = True
    vest.close()
    print("not killed", flush=True)
    """
)


def test_sigterm_during_close_waits_for_the_stops():
    env = dict(os.environ, PYTHONPATH=SRC)
    p = subprocess.run(
        [sys.executable, "-c", _CHILD_TERM_IN_CLOSE], capture_output=True, text=True, env=env,
        timeout=60,
    )
    lines = p.stdout.strip().splitlines()
    assert "not killed" not in lines
    assert p.returncode == -signal.SIGTERM, p.stderr
    state = _final_states(lines)
    assert state and not any(state.values()), state


# --------------------------------------------------------------------------- Vest.set against a reference

_FF = sorted(range(N), key=lambda i: (-LAYOUT.actuators[i].address, LAYOUT.actuators[i].chain, i))


def _reference_diff(prev_l, prev_f, new, nf, order):
    """The commands ``set`` must send: the numpy diff as the vest first computed it."""
    changed = (new != prev_l) | ((new > 0) & (nf != prev_f))
    idx = [i for i in _FF if changed[i]] if order == "farthest-first" else list(np.flatnonzero(changed))
    acts = LAYOUT.actuators
    return [
        BleCommand(acts[i].chain, acts[i].address, True, int(new[i]), int(nf[i])) if new[i]
        else BleCommand(acts[i].chain, acts[i].address, False)
        for i in idx
    ]


_levels = st.lists(st.integers(0, 15), min_size=N, max_size=N)
_step = st.one_of(
    st.tuples(st.just("array"), _levels, st.sampled_from(["int64", "uint8", "int8", "float", "list"])),
    st.tuples(st.just("mapping"), st.dictionaries(st.integers(0, N - 1), st.integers(0, 15), max_size=4)),
    st.tuples(st.just("sparse"), st.lists(st.tuples(st.integers(0, N - 1), st.integers(0, 15)), max_size=3)),
    st.tuples(st.just("stop_all")),
    st.tuples(st.just("refresh")),
    # the default frequency replaced: read-only (as the vest keeps its own) or writable
    st.tuples(st.just("frequency"), st.integers(0, 7), st.booleans()),
    # ... and a writable one changed in place
    st.tuples(st.just("retune"), st.integers(0, N - 1), st.integers(0, 7)),
)
_freq = st.one_of(
    st.none(), st.integers(0, 7), st.lists(st.integers(0, 7), min_size=N, max_size=N),
    st.dictionaries(st.integers(0, N - 1), st.integers(0, 7), max_size=3),
)


@settings(max_examples=60, deadline=None)
@given(steps=st.lists(st.tuples(_step, _freq), max_size=12), order=st.sampled_from(["farthest-first", "naive"]))
def test_set_matches_the_reference_diff_on_random_streams(steps, order):
    vest, emu, clock = _vest(order=order)
    ids = [a.id for a in LAYOUT.actuators]
    with vest:
        prev_l, prev_f = np.zeros(N, np.int64), vest.frequency.copy()
        for k, (step, freq) in enumerate(steps):
            clock[0] = 0.05 * k
            kind = step[0]
            if kind == "stop_all":
                vest.stop_all()
                prev_l = np.zeros(N, np.int64)
                continue
            if kind == "refresh":
                vest.refresh()
                continue
            if kind == "frequency":
                f = np.full(N, step[1], np.int64)
                f.flags.writeable = step[2]
                vest.frequency = f
                continue
            if kind == "retune":
                if vest.frequency.flags.writeable:
                    vest.frequency[step[1]] = step[2]
                continue
            if kind == "array":
                lv = np.array(step[1], dtype=step[2]) if step[2] != "list" else list(step[1])
                new = np.array(step[1], np.int64)
            elif kind == "mapping":
                lv = {ids[i]: v for i, v in step[1].items()}
                new = prev_l.copy()
                for i, v in step[1].items():
                    new[i] = v
            else:  # a sparse frame: a fresh int64 array, a few actuators changed
                new = prev_l.copy()
                for i, v in step[1]:
                    new[i] = v
                lv = new.copy()
            if freq is None:
                nf = vest.frequency
            elif isinstance(freq, int):
                nf = np.full(N, freq, np.int64)
            elif isinstance(freq, dict):
                nf = vest.frequency.copy()
                for i, v in freq.items():
                    nf[i] = v
                freq = {ids[i]: v for i, v in freq.items()}
            else:
                nf = np.array(freq, np.int64)
            want = _reference_diff(prev_l, prev_f, new, nf, order)
            got = vest.set(lv, freq=freq)
            assert got == want
            if got:  # a frame that sends nothing keeps the frequencies of the last one that did
                prev_f = nf.copy()
            assert np.array_equal(vest.levels, new) and np.array_equal(vest.frequencies, prev_f)
            run = _running_actuators(emu)
            assert run == {i: (int(new[i]), int(prev_f[i])) for i in range(N) if new[i]}
            prev_l = new


def test_a_new_or_retuned_default_frequency_restarts_the_running_actuators():
    vest, emu, _ = _vest()
    a, b = LAYOUT.actuators[3], LAYOUT.actuators[7]
    with vest:
        vest.set({a.id: 5, b.id: 6})
        assert vest.set({a.id: 5, b.id: 6}) == []  # same read-only default frequency: no change
        f = np.full(N, 4)  # a writable replacement
        vest.frequency = f
        assert len(vest.set({a.id: 5, b.id: 6})) == 2
        assert emu.unit(a.chain, a.address).freq == 4
        f[3] = 6  # changed in place: the vest must not assume it is the same as before
        assert vest.set({a.id: 5, b.id: 6}) == [BleCommand(a.chain, a.address, True, 5, 6)]
        assert emu.unit(a.chain, a.address) == (True, 5, 6, False)
        assert vest.set({a.id: 5, b.id: 6}) == []


# --------------------------------------------------------------------------- the study's JSON firmware


def _study_vest(**kw):
    clock = [0.0]
    emu = VirtualVest.from_layout(STUDY)
    tr = VirtualTransport(emu, clock=lambda: clock[0], protocol="json")
    kw.setdefault("install_signal_handlers", False)
    return Vest(STUDY, tr, **kw), emu, tr, clock


def test_study_vest_writes_what_the_study_host_wrote():
    vest, emu, tr, clock = _study_vest()
    assert vest.keepalive_hz == 0 and vest.order == "naive" and vest.changes_only
    with vest:
        first = list(tr.reports)
        # at open: the four converters once (ids 0, 30, 120, 150; duty 1, freq 3, wave 1), no stop-all
        assert [c.command for r in first for c in r.commands] == list(STUDY.startup)
        a, b = STUDY.actuators[0], STUDY.actuators[20]
        clock[0] = 1.0
        assert vest.set({a.id: 5, b.id: 9}, freq=4) == [
            BleCommand(a.chain, a.address, True, 5, 4), BleCommand(b.chain, b.address, True, 9, 4)]
        clock[0] = 2.0
        assert vest.set({a.id: 5, b.id: 9}, freq=4) == []  # no change, nothing written
        assert vest.set({a.id: 0, b.id: 9}, freq=4) == [BleCommand(a.chain, a.address, False)]
        assert len(tr.last_report.commands) == 2  # the stop written twice
    # close: a stop to what still runs (twice), converters left on as the study left them
    assert [(c.chain, c.command.address) for c in tr.last_report.commands] == [(b.chain, b.address)] * 2
    assert {k for k in emu.running()} == {(c.chain, c.address) for c in STUDY.startup}


def test_study_vest_still_stops_everything_on_a_signal_or_stop_all():
    vest, emu, tr, clock = _study_vest()
    with vest:
        vest.set(np.full(N, 7))
        vest.stop_all()
        assert all(not emu.unit(a.chain, a.address).running for a in STUDY.actuators)
        vest.set(np.full(N, 7))
        vest._emergency_stop()
        assert all(not emu.unit(a.chain, a.address).running for a in STUDY.actuators)
