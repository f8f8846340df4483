"""The perceptual-study runner over the virtual vest, driven by scripted pointing streams."""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aerohaptix.layoutopt import dataset
from aerohaptix.layoutopt.collect import (
    CollectError,
    CollectSettings,
    CollectStopped,
    CollectTimeout,
    Trial,
    TrialPlan,
    load_or_make_plan,
    make_plan,
    plan_path,
    recorded_trials,
    remaining_trials,
    run_collection,
    study_layout,
    torn_path,
)
from aerohaptix.layoutopt.pointing import (
    PointingError,
    PointingHub,
    PointingServer,
    UdpPointer,
    angles_from_direction,
    parse_message,
)
from aerohaptix.vest import Vest, VirtualTransport, VirtualVest

FAST = CollectSettings(duration_s=0.005, gap_s=0.0, break_every=0, reveal_actuator=True)


@pytest.fixture(scope="module")
def layout():
    return study_layout("initial")


def answer_for(actuator: int, repetition: int) -> tuple[float, float]:
    """The scripted participant's answer: a distinct (theta, phi) per trial."""
    theta = 0.2 + 2.7 * ((actuator * 7 + repetition * 3) % 50) / 50
    phi = -3.0 + 6.0 * ((actuator * 11 + repetition * 5) % 60) / 60
    return theta, phi


class RecordingTransport(VirtualTransport):
    """A virtual transport that keeps every command it was asked to send."""

    def __init__(self, vest: VirtualVest) -> None:
        super().__init__(vest)
        self.sent: list = []

    def send(self, commands):
        self.sent.extend(commands)
        return super().send(commands)


def make_vest(layout) -> tuple[Vest, RecordingTransport, VirtualVest]:
    emulator = VirtualVest.from_layout(layout)
    transport = RecordingTransport(emulator)
    return Vest(layout, transport, keepalive_hz=0, install_signal_handlers=False), transport, emulator


class ScriptedWebSocketParticipant(threading.Thread):
    """Connects to /ws, answers every 'waiting' trial with answer_for(actuator, count)."""

    def __init__(self, url: str, *, send_continue: bool = True) -> None:
        super().__init__(daemon=True)
        self.url = url
        self.send_continue = send_continue
        self.counts: dict[int, int] = {}
        self.acks: list[dict] = []
        self.breaks = 0
        self.stop = threading.Event()
        self.ready = threading.Event()

    def run(self) -> None:
        from websockets.sync.client import connect

        with connect(self.url) as ws:
            self.ready.set()
            answered: set[tuple[int, int]] = set()
            while not self.stop.is_set():
                try:
                    msg = json.loads(ws.recv(timeout=0.1))
                except TimeoutError:
                    continue
                except Exception:
                    return
                if msg["type"] == "ack":
                    self.acks.append(msg)
                if msg["type"] != "trial":
                    continue
                if msg["state"] == "break" and self.send_continue:
                    self.breaks += 1
                    ws.send(json.dumps({"type": "continue"}))
                if msg["state"] == "waiting" and (msg["index"], msg["completed"]) not in answered:
                    answered.add((msg["index"], msg["completed"]))
                    a = msg["actuator"]
                    rep = self.counts.get(a, 0)
                    self.counts[a] = rep + 1
                    theta, phi = answer_for(a, rep)
                    ws.send(json.dumps({"type": "point", "theta": theta, "phi": phi}))
                    ws.send(json.dumps({"type": "confirm", "trial": msg["index"]}))


def expected_answer(plan: TrialPlan, trial: Trial) -> tuple[float, float]:
    return answer_for(trial.actuator, trial.repetition)


class Interrupt(Exception):
    pass


def test_runner_writes_valid_dataset_and_resumes_after_interruption(layout, tmp_path: Path) -> None:
    out = tmp_path / "study.csv"
    hub = PointingHub()
    with PointingServer(hub, port=0) as server:
        bot = ScriptedWebSocketParticipant(server.ws_url)
        bot.start()
        assert bot.ready.wait(5)

        def crash_after_30(ev) -> None:
            if ev.kind == "recorded" and ev.completed == 30:
                raise Interrupt("simulated crash")

        vest, transport, emulator = make_vest(layout)
        with vest, pytest.raises(Interrupt):
            run_collection(vest, layout, hub, out, "P01", repetitions=2, seed=3,
                           settings=FAST, progress=crash_after_30)
        assert emulator.running() == {}  # the vest was left silent
        first = dataset.read_dataset(out)
        assert len(first) == 30
        plan = TrialPlan.load(plan_path(out, "P01"))
        assert len(plan) == 46 * 2

        events = []
        vest2, _, emulator2 = make_vest(layout)
        with vest2:
            result = run_collection(vest2, layout, hub, out, "P01", repetitions=2, seed=3,
                                    settings=FAST, progress=events.append)
        bot.stop.set()
        bot.join(5)
    assert result.complete and result.already_recorded == 30 and result.recorded == 62
    assert events[0].kind == "start" and events[0].completed == 30
    assert emulator2.running() == {}
    data = dataset.read_dataset(out)  # validates the schema
    assert len(data) == 92
    got = [Trial(int(a), int(r)) for a, r in zip(data["actuator"], data["repetition"], strict=True)]
    assert got == list(plan.trials)  # one row per planned trial, in the plan's order
    assert (data["participant"] == "P01").all()
    positions = {int(a.id): a.position for a in layout.actuators}
    for row in data.itertuples():
        theta, phi = answer_for(row.actuator, row.repetition)
        assert math.isclose(row.theta, theta, abs_tol=1e-9)
        assert math.isclose(row.phi, phi, abs_tol=1e-9)
        assert np.allclose((row.x, row.y, row.z), positions[row.actuator])
    assert np.all(np.diff(data["time"].to_numpy()) >= 0)
    assert recorded_trials(out, "P01") == set(plan.trials)
    assert remaining_trials(plan, recorded_trials(out, "P01")) == []


def test_each_cue_drives_its_actuator_then_stops(layout, tmp_path: Path) -> None:
    small = layout.__class__(layout.name, layout.firmware, layout.actuators[:6], layout.startup)
    hub = PointingHub()
    with PointingServer(hub, port=0) as server:
        bot = ScriptedWebSocketParticipant(server.ws_url)
        bot.start()
        assert bot.ready.wait(5)
        vest, transport, emulator = make_vest(small)
        settings_ = CollectSettings(level=9, frequency=4, duration_s=0.005, gap_s=0.0,
                                    break_every=0, reveal_actuator=True)
        with vest:
            transport.sent.clear()
            run_collection(vest, small, hub, tmp_path / "d.csv", "P02", repetitions=2,
                           settings=settings_)
        bot.stop.set()
        bot.join(5)
    plan = TrialPlan.load(plan_path(tmp_path / "d.csv", "P02"))
    place = {a.id: (a.chain, a.address) for a in small.actuators}
    starts = [c for c in transport.sent if c.start and c.address != 0]
    assert [(c.chain, c.address) for c in starts] == [place[t.actuator] for t in plan.trials]
    assert all(c.duty == 9 and c.freq == 4 for c in starts)
    # after every start, that unit is stopped before the next start goes out
    running: set[tuple[int, int]] = set()
    for c in transport.sent:
        if c.address == 0:
            continue
        if c.start:
            assert not running, "a cue started while another was still on"
            running.add((c.chain, c.address))
        else:
            running.discard((c.chain, c.address))
    assert not running


def test_torn_last_line_is_dropped_and_replayed(layout, tmp_path: Path) -> None:
    small = layout.__class__(layout.name, layout.firmware, layout.actuators[:4], layout.startup)
    out = tmp_path / "d.csv"
    plan = load_or_make_plan(small, "P03", out, repetitions=1)
    t0 = plan.trials[0]
    x, y, z = small.actuators[small.index_of(t0.actuator)].position
    dataset.append_row(out, {"participant": "P03", "actuator": t0.actuator, "repetition": 0,
                             "x": x, "y": y, "z": z, "theta": 1.0, "phi": 0.5, "time": 1.0})
    torn = f"P03,{plan.trials[1].actuator},0,0.1,0.2"
    with open(out, "a", encoding="utf-8") as fh:
        fh.write(torn)  # crash mid-line
    with pytest.warns(RuntimeWarning, match="incomplete"):
        assert recorded_trials(out, "P03") == {t0}
    # nothing is deleted: the cut-off bytes are kept beside the data set
    assert torn_path(out).read_text(encoding="utf-8") == torn + "\n"
    assert recorded_trials(out, "P03") == {t0}  # repaired once, no second warning needed
    hub = PointingHub()
    with PointingServer(hub, port=0) as server:
        bot = ScriptedWebSocketParticipant(server.ws_url)
        bot.start()
        assert bot.ready.wait(5)
        vest, _, _ = make_vest(small)
        with vest:
            result = run_collection(vest, small, hub, out, "P03", repetitions=1, settings=FAST)
        bot.stop.set()
        bot.join(5)
    assert result.already_recorded == 1 and result.complete
    assert len(dataset.read_dataset(out)) == 4


def test_resume_refuses_other_settings_and_foreign_rows(layout, tmp_path: Path) -> None:
    out = tmp_path / "d.csv"
    load_or_make_plan(layout, "P04", out, repetitions=2, seed=1)
    with pytest.raises(CollectError, match="seed"):
        load_or_make_plan(layout, "P04", out, repetitions=2, seed=2)
    with pytest.raises(CollectError, match="repetitions"):
        load_or_make_plan(layout, "P04", out, repetitions=3, seed=1)
    dataset.append_row(out, {"participant": "P04", "actuator": 0, "repetition": 7, "x": 0, "y": 0,
                             "z": 0, "theta": 1.0, "phi": 0.0, "time": 1.0})
    vest, _, _ = make_vest(layout)
    with vest, pytest.raises(CollectError, match="repetition 7"):
        run_collection(vest, layout, PointingHub(), out, "P04", repetitions=2, seed=1, settings=FAST)
    with pytest.raises(CollectError, match="csv"):
        run_collection(vest, layout, PointingHub(), tmp_path / "d.parquet", "P04", settings=FAST)


@pytest.mark.parametrize("field, value", [
    ("level", 16), ("level", True), ("frequency", 8), ("duration_s", 0), ("gap_s", -1.0),
    ("response_timeout_s", 0), ("on_timeout", "retry"), ("max_attempts", 0), ("break_every", -1),
    ("break_s", float("inf")),
])
def test_bad_settings_name_the_field(field: str, value) -> None:
    with pytest.raises(CollectError, match=field):
        CollectSettings(**{field: value})


@pytest.mark.parametrize("participant", ["", " P1", "a,b", "a/b", "x\ny"])
def test_bad_participant_ids_are_refused(layout, participant: str) -> None:
    with pytest.raises(CollectError, match="participant"):
        make_plan(layout, participant)


def test_timeouts_skip_or_abort_and_leave_the_vest_off(layout, tmp_path: Path) -> None:
    small = layout.__class__(layout.name, layout.firmware, layout.actuators[:3], layout.startup)
    hub = PointingHub()  # nobody points
    skip = CollectSettings(duration_s=0.005, gap_s=0.0, break_every=0, response_timeout_s=0.05,
                           on_timeout="skip")
    vest, _, emulator = make_vest(small)
    events = []
    with vest:
        result = run_collection(vest, small, hub, tmp_path / "a.csv", "P05", repetitions=1,
                                settings=skip, progress=events.append)
    assert not result.complete and len(result.missing) == 3 and result.recorded == 0
    assert [e.kind for e in events].count("timeout") == 3
    defer = CollectSettings(duration_s=0.005, gap_s=0.0, break_every=0, response_timeout_s=0.05,
                            on_timeout="defer", max_attempts=2)
    events.clear()
    vest, _, _ = make_vest(small)
    with vest:
        result = run_collection(vest, small, hub, tmp_path / "b.csv", "P05", repetitions=1,
                                settings=defer, progress=events.append)
    assert [e.kind for e in events].count("cue") == 6 and len(result.missing) == 3
    abort = CollectSettings(duration_s=0.005, gap_s=0.0, break_every=0, response_timeout_s=0.05,
                            on_timeout="abort")
    vest, _, emulator = make_vest(small)
    with vest, pytest.raises(CollectTimeout):
        run_collection(vest, small, hub, tmp_path / "c.csv", "P05", repetitions=1, settings=abort)
    assert emulator.running() == {}


def test_a_closed_pointer_stops_the_run(layout, tmp_path: Path) -> None:
    small = layout.__class__(layout.name, layout.firmware, layout.actuators[:3], layout.startup)
    hub = PointingHub()
    threading.Timer(0.2, hub.close).start()
    vest, transport, emulator = make_vest(small)
    with vest, pytest.raises(CollectStopped, match="resume"):
        run_collection(vest, small, hub, tmp_path / "s.csv", "P10", repetitions=1, settings=FAST)
    assert emulator.running() == {}
    assert sum(1 for c in transport.sent if c.start and c.address != 0) == 1  # no cue storm


def test_breaks_are_announced_and_continue_ends_them(layout, tmp_path: Path) -> None:
    small = layout.__class__(layout.name, layout.firmware, layout.actuators[:4], layout.startup)
    hub = PointingHub()
    brk = CollectSettings(duration_s=0.005, gap_s=0.0, break_every=3, break_s=30.0,
                          reveal_actuator=True)
    events = []
    with PointingServer(hub, port=0) as server:
        bot = ScriptedWebSocketParticipant(server.ws_url)
        bot.start()
        assert bot.ready.wait(5)
        vest, _, _ = make_vest(small)
        with vest:
            result = run_collection(vest, small, hub, tmp_path / "d.csv", "P06", repetitions=2,
                                    settings=brk, progress=events.append)
        bot.stop.set()
        bot.join(5)
    assert result.complete
    kinds = [e.kind for e in events]
    assert kinds.count("break") == 2  # after trials 3 and 6 of 8
    assert [e.completed for e in events if e.kind == "break"] == [3, 6]
    assert bot.breaks == 2  # and the 30 s breaks ended on 'continue'


@settings(max_examples=30, deadline=None)
@given(n=st.integers(1, 12), reps=st.integers(1, 6), seed=st.integers(0, 2**31),
       who=st.sampled_from(["P01", "P02", "anna"]))
def test_plan_is_a_seeded_permutation_without_back_to_back_repeats(layout, n, reps, seed, who) -> None:
    small = layout.__class__(layout.name, layout.firmware, layout.actuators[:n], layout.startup)
    plan = make_plan(small, who, repetitions=reps, seed=seed)
    ids = [a.id for a in small.actuators]
    assert sorted((t.actuator, t.repetition) for t in plan.trials) == sorted(
        (a, r) for a in ids for r in range(reps))
    for a in ids:  # the k-th cue of an actuator is repetition k
        assert [t.repetition for t in plan.trials if t.actuator == a] == list(range(reps))
    if n > 2 or (n == 2 and reps == 1):
        assert all(p.actuator != q.actuator for p, q in zip(plan.trials, plan.trials[1:], strict=False))
    assert make_plan(small, who, repetitions=reps, seed=seed) == plan
    assert TrialPlan.from_dict(json.loads(json.dumps(plan.to_dict()))) == plan


def test_plans_differ_between_participants(layout) -> None:
    assert make_plan(layout, "P01").trials != make_plan(layout, "P02").trials
    assert make_plan(layout, "P01", seed=1).trials != make_plan(layout, "P01").trials


# ---------------------------------------------------------------------------- pointing


@settings(max_examples=60, deadline=None)
@given(theta=st.floats(0.0, math.pi), phi=st.floats(-math.pi, math.pi))
def test_point_angles_and_vectors_agree(theta: float, phi: float) -> None:
    a = parse_message({"type": "point", "theta": theta, "phi": phi})
    b = parse_message({"type": "point", "direction": [3 * c for c in a["direction"]]})
    assert np.allclose(a["direction"], b["direction"], atol=1e-12)
    assert math.isclose(np.linalg.norm(b["direction"]), 1.0, rel_tol=1e-12)
    assert -math.pi < b["phi"] <= math.pi and 0.0 <= b["theta"] <= math.pi
    assert math.isclose(a["theta"], theta, abs_tol=1e-7)
    if 1e-6 < theta < math.pi - 1e-6:
        d = (a["phi"] - phi + math.pi) % (2 * math.pi) - math.pi
        assert abs(d) < 1e-6


@pytest.mark.parametrize("message, field", [
    ("not json", "JSON"),
    ('["point"]', "object"),
    ({"type": "jump"}, "type"),
    ({"type": "point"}, "direction"),
    ({"type": "point", "direction": [0, 0, 0]}, "zero"),
    ({"type": "point", "direction": [1, 0]}, "direction"),
    ({"type": "point", "direction": [1, "a", 0]}, "direction[1]"),
    ({"type": "point", "theta": 4.0, "phi": 0}, "theta"),
    ({"type": "point", "theta": float("nan"), "phi": 0}, "theta"),
    ({"type": "point", "theta": 1, "phi": 0, "confirm": 1}, "confirm"),
    ({"type": "confirm", "trial": -1}, "trial"),
    (b"\xff\xfe", "UTF-8"),
])
def test_bad_messages_name_the_field(message, field: str) -> None:
    with pytest.raises(PointingError, match=field.replace("[", r"\[").replace("]", r"\]")):
        parse_message(message)


def test_hub_accepts_one_confirm_per_waiting_trial() -> None:
    hub = PointingHub()
    assert hub.handle({"type": "confirm"}, "a")["type"] == "error"  # nothing is waiting
    assert hub.handle({"type": "jump"}, "a")["type"] == "error"
    hub.new_trial()
    hub.announce("waiting", 2, 10, 2)
    got: dict = {}
    t = threading.Thread(target=lambda: got.setdefault("d", hub.wait_direction(2, 5.0)))
    t.start()
    deadline = time.monotonic() + 5
    while hub._accepting is None and time.monotonic() < deadline:
        time.sleep(0.005)
    assert "point at a direction first" in hub.handle({"type": "confirm"}, "a")["reason"]
    assert hub.handle({"type": "point", "direction": [0, 1, 0]}, "a") is None
    assert "not the current trial" in hub.handle({"type": "confirm", "trial": 1}, "a")["reason"]
    assert hub.handle({"type": "point", "direction": [1, 0, 0]}, "b") is None
    ack = hub.handle({"type": "confirm", "trial": 2}, "a")  # a's own aim, not b's
    assert ack["type"] == "ack" and ack["trial"] == 2
    assert hub.handle({"type": "confirm"}, "b")["type"] == "error"  # only the first counts
    t.join(5)
    d = got["d"]
    assert d.trial == 2 and np.allclose(d.direction, (0, 1, 0))
    assert math.isclose(d.phi, math.pi / 2) and math.isclose(d.theta, math.pi / 2)
    assert hub.wait_direction(3, timeout=0.05) is None


def test_server_refuses_foreign_origins_and_remote_hosts() -> None:
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    with pytest.raises(PointingError, match="loopback"):
        PointingServer(PointingHub(), "0.0.0.0", 0)
    with pytest.raises(PointingError, match="loopback"):
        UdpPointer(PointingHub(), "192.168.1.5", 0)
    with PointingServer(PointingHub(), port=0) as server:
        with pytest.raises(InvalidStatus):
            with connect(server.ws_url, origin="http://evil.example"):
                pass
        with connect(server.ws_url, origin=f"http://127.0.0.1:{server.port}") as ws:
            assert json.loads(ws.recv(timeout=2))["state"] == "idle"
        import urllib.error
        import urllib.request

        page = urllib.request.urlopen(server.url, timeout=5).read().decode()
        assert "pointing.js" in page
        js = urllib.request.urlopen(server.url + "pointing.js", timeout=5).read().decode()
        assert "WebSocket" in js and "http" not in js.replace('"https:"', "")  # no CDN, no fetch
        with pytest.raises(urllib.error.HTTPError):
            urllib.request.urlopen(server.url + "../etc/passwd", timeout=5)


class ScriptedUdpParticipant(threading.Thread):
    """Answers over UDP: hello, then point+confirm for each waiting trial."""

    def __init__(self, address: tuple[str, int]) -> None:
        super().__init__(daemon=True)
        self.address = address
        self.stop = threading.Event()
        self.counts: dict[int, int] = {}

    def run(self) -> None:
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.settimeout(0.1)
        answered: set[tuple[int, int]] = set()
        last_hello = 0.0
        while not self.stop.is_set():
            if time.monotonic() - last_hello > 0.5:
                sock.sendto(b'{"type": "hello"}', self.address)
                last_hello = time.monotonic()
            try:
                msg = json.loads(sock.recv(65536))
            except (TimeoutError, ConnectionRefusedError):
                continue
            except OSError:
                break
            if msg.get("type") == "trial" and msg["state"] == "waiting" and \
                    (msg["index"], msg["completed"]) not in answered:
                answered.add((msg["index"], msg["completed"]))
                a = msg["actuator"]
                rep = self.counts.get(a, 0)
                self.counts[a] = rep + 1
                theta, phi = answer_for(a, rep)
                sock.sendto(json.dumps({"type": "point", "theta": theta, "phi": phi,
                                        "confirm": True, "trial": msg["index"]}).encode(), self.address)
        sock.close()


def test_udp_stream_drives_a_run(layout, tmp_path: Path) -> None:
    small = layout.__class__(layout.name, layout.firmware, layout.actuators[:5], layout.startup)
    hub = PointingHub()
    with UdpPointer(hub, port=0) as udp:
        bot = ScriptedUdpParticipant(udp.address)
        bot.start()
        vest, _, _ = make_vest(small)
        with vest:
            result = run_collection(vest, small, hub, tmp_path / "u.csv", "P07", repetitions=2,
                                    settings=FAST)
        bot.stop.set()
        bot.join(5)
    assert result.complete
    data = dataset.read_dataset(tmp_path / "u.csv")
    for row in data.itertuples():
        assert math.isclose(row.theta, answer_for(row.actuator, row.repetition)[0], abs_tol=1e-9)


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def collect_command(out: Path, port: int, participant: str, *, seed: int):
    """``layout collect`` as a subprocess over UDP (the actuator revealed, one repetition, no pauses).

    Returns its argv, its environment and a function counting the rows written so far.
    """
    code = (
        "import sys\n"
        "from aerohaptix.layoutopt import collect\n"
        "base = collect.CollectSettings\n"
        "collect.CollectSettings = lambda **k: base(**{**k, 'reveal_actuator': True})\n"
        "from aerohaptix.cli import main\n"
        "sys.exit(main(sys.argv[1:]))\n"
    )
    args = [sys.executable, "-c", code, "layout", "collect", "--participant", participant,
            "--out", str(out), "--pointer", "udp", "--udp-port", str(port), "--repetitions", "1",
            "--seed", str(seed), "--duration", "0.01", "--gap", "0", "--break-every", "0"]
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1] / "src")}

    def rows() -> int:
        return max(0, out.read_text().count("\n") - 1) if out.exists() else 0

    return args, env, rows


def test_cli_run_interrupted_then_killed_resumes_where_it_stopped(tmp_path: Path) -> None:
    """Ctrl-C the command, then SIGKILL it, then run it to the end: nothing lost, nothing twice."""
    port = _free_udp_port()
    out = tmp_path / "cli.csv"
    args, env, rows = collect_command(out, port, "P08", seed=5)

    def run_until(n: int, sig: int) -> tuple[int, str]:
        proc = subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                text=True)
        deadline = time.monotonic() + 30
        while rows() < n and time.monotonic() < deadline:
            time.sleep(0.005)
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=20)
        return proc.returncode, err

    bot = ScriptedUdpParticipant(("127.0.0.1", port))
    bot.start()
    try:
        code_int, err_int = run_until(8, signal.SIGINT)
        after_int = len(dataset.read_dataset(out))
        assert code_int == 130 and "run the same command again to resume" in err_int
        assert 8 <= after_int < 46
        bot.counts.clear()
        run_until(after_int + 8, signal.SIGKILL)
        after_kill = len(dataset.read_dataset(out))
        assert after_int + 8 <= after_kill < 46
        bot.counts.clear()
        done = subprocess.run(args, env=env, capture_output=True, text=True, timeout=60)
        assert done.returncode == 0, done.stderr
    finally:
        bot.stop.set()
        bot.join(5)
    data = dataset.read_dataset(out)
    assert len(data) == 46
    plan = TrialPlan.load(plan_path(out, "P08"))
    assert [int(a) for a in data["actuator"]] == [t.actuator for t in plan.trials]
    assert "done: 46 trials" in done.stderr and f"{46 - after_kill} new" in done.stderr


def test_cli_reports_bad_input_as_an_error(tmp_path: Path) -> None:
    import typer
    from typer.testing import CliRunner

    from aerohaptix.layoutopt.collect_cli import collect

    app = typer.Typer(add_completion=False)
    app.command()(collect)
    runner = CliRunner()
    res = runner.invoke(app, ["--participant", "P09", "--out", str(tmp_path / "x.csv"),
                              "--pointer", "laser"])
    assert res.exit_code != 0 and isinstance(res.exception, ValueError)
    assert "--pointer" in str(res.exception)
    res = runner.invoke(app, ["--participant", "P09", "--out", str(tmp_path / "x.csv"),
                              "--transport", "serial", "--pointer", "udp", "--udp-port", "0"])
    assert isinstance(res.exception, ValueError) and "--port" in str(res.exception)


def test_angles_from_direction_convention() -> None:
    assert np.allclose(angles_from_direction((1, 0, 0)), (math.pi / 2, 0.0))
    assert np.allclose(angles_from_direction((0, 1, 0)), (math.pi / 2, math.pi / 2))
    assert np.allclose(angles_from_direction((0, 0, 1))[0], 0.0)
    assert np.allclose(angles_from_direction((-1, 0, 0)), (math.pi / 2, math.pi))


class _ScriptedPointer:
    """An in-process PointerLike: answers answer_for(...) at once, or fails on trial ``fail_at``."""

    def __init__(self, plan: TrialPlan, fail_at: int | None = None) -> None:
        self.plan, self.fail_at, self.closed = plan, fail_at, False

    def announce(self, state, index, total, completed, **extra) -> None:
        pass

    def new_trial(self) -> None:
        pass

    def wait_direction(self, trial, timeout=None):
        from aerohaptix.layoutopt.pointing import PointedDirection

        if trial == self.fail_at:
            raise ConnectionError("tracker lost")
        t = self.plan.trials[trial]
        theta, phi = answer_for(t.actuator, t.repetition)
        s = math.sin(theta)
        return PointedDirection((s * math.cos(phi), s * math.sin(phi), math.cos(theta)),
                                theta, phi, trial, "test", 0.0)

    def wait_continue(self, timeout) -> bool:
        return True


def _units_left_on(sent) -> set:
    on: set = set()
    for c in sent:
        if c.address == 0:
            continue
        (on.add if c.start else on.discard)((c.chain, c.address))
    return on


@pytest.mark.parametrize("where", ["cue", "pointer"])
def test_every_exit_path_leaves_the_vest_off_while_it_is_still_open(layout, tmp_path, where):
    """Ctrl-C in the middle of a cue, or a pointing input that fails: the runner itself
    stops the vest (checked before Vest.close could do it) and nothing recorded is lost."""
    small = layout.__class__(layout.name, layout.firmware, layout.actuators[:5], layout.startup)
    out = tmp_path / "x.csv"
    plan = load_or_make_plan(small, "P09", out, repetitions=1)
    cues = {"n": 0}

    def sleep(_s: float) -> None:
        cues["n"] += 1
        if where == "cue" and cues["n"] == 3:
            raise KeyboardInterrupt  # while the third cue vibrates

    pointer = _ScriptedPointer(plan, fail_at=2 if where == "pointer" else None)
    vest, transport, emulator = make_vest(small)
    with vest:
        with pytest.raises(KeyboardInterrupt if where == "cue" else ConnectionError):
            run_collection(vest, small, pointer, out, "P09", repetitions=1, settings=FAST,
                           sleep=sleep)
        assert _units_left_on(transport.sent) == set()
        vibrating = {u for u in emulator.running() if u[1] != 0}  # address 0: converters
        assert vibrating == set() and vest.is_open
    assert len(dataset.read_dataset(out)) == 2  # trials 1 and 2 were saved before the stop
    vest, _, _ = make_vest(small)
    with vest:
        result = run_collection(vest, small, _ScriptedPointer(plan), out, "P09", repetitions=1,
                                settings=FAST, sleep=lambda s: None)
    assert result.complete and result.already_recorded == 2 and result.recorded == 3
