"""Issue 23's probes, each as the hostile or clumsy user ran it: every one ends as the README promises.

(One line naming the file, field and value, exit 2; or exit 1 naming the file;
a server answers 4xx and goes on; signals 128 + n with the vest stopped.)
"""

from __future__ import annotations

import http.client
import json
import socket

import numpy as np
import pytest

# ------------------------------------------------------------------ study session server


@pytest.fixture()
def form_server():
    """A session server showing the post-condition form, as ``study run`` does."""
    from aerohaptix.study.design import make_plan
    from aerohaptix.study.server import SessionServer
    from aerohaptix.study.session import SessionHub, _form_validator

    hub = SessionHub()
    seq = hub.show({"kind": "form"}, {"form": _form_validator("P01", "VSC", make_plan(2))})
    with SessionServer(hub, port=0) as s:
        yield s, hub, seq


def _raw(port: int, request: bytes, timeout: float = 5.0) -> bytes:
    with socket.create_connection(("127.0.0.1", port), timeout=timeout) as sock:
        sock.sendall(request)
        out = b""
        try:
            while chunk := sock.recv(65536):
                out += chunk
        except TimeoutError:
            pass
        return out


def _post_raw(port: int, body: bytes, length: str) -> bytes:
    head = (f"POST /answer HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nContent-Type: application/json\r\n"
            f"Content-Length: {length}\r\nConnection: close\r\n\r\n").encode()
    return _raw(port, head + body)


def _alive(port: int) -> bool:
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=5)
    try:
        conn.request("GET", "/state")
        return conn.getresponse().status == 200
    finally:
        conn.close()


@pytest.mark.parametrize("length", ["abc", "-1", "1e3", ""])
def test_study_server_answers_a_bad_content_length_with_400_and_goes_on(form_server, length) -> None:
    s, _, _ = form_server
    reply = _post_raw(s.port, b'{"seq": 1}', length)
    assert reply.startswith(b"HTTP/1.0 400") or reply.startswith(b"HTTP/1.1 400"), reply[:80]
    assert b"Content-Length" in reply
    assert _alive(s.port)


def test_study_server_answers_deep_json_with_400_and_goes_on(form_server) -> None:
    s, _, _ = form_server
    body = b"[" * 100_000 + b"]" * 100_000
    reply = _post_raw(s.port, body, str(len(body)))
    assert b" 400 " in reply.split(b"\r\n", 1)[0], reply[:80]
    assert b"nested too deep" in reply
    assert _alive(s.port)


def _form(mental: object) -> dict:
    from aerohaptix.study.forms import TLX_PAIRS, pair_key
    from aerohaptix.study.questionnaires import LIKERT_QUESTIONS, TLX_SUBSCALES

    return {"tlx": {s: (mental if s == "mental" else 50) for s in TLX_SUBSCALES},
            "pairs": {pair_key(a, b): a for a, b in TLX_PAIRS},
            "likert": dict.fromkeys(LIKERT_QUESTIONS, 4)}


@pytest.mark.parametrize("mental", ["1e100", "1" + "0" * 400, "1e400", "-0.0e999"])
def test_study_server_refuses_huge_tlx_values_naming_the_field(form_server, mental) -> None:
    s, hub, seq = form_server
    body = json.dumps({"seq": seq, "kind": "form", "data": _form(0)}).replace('"mental": 0', f'"mental": {mental}')
    reply = _post_raw(s.port, body.encode(), str(len(body)))
    status = reply.split(b"\r\n", 1)[0]
    if mental == "-0.0e999":  # that is 0: a valid rating
        assert b" 200 " in status, reply
        return
    assert b" 400 " in status, reply[:200]
    assert b"tlx_mental" in reply
    assert _alive(s.port)


def test_manual_probe_counts_the_runner_accepts_are_counts_the_reader_accepts() -> None:
    import pandas as pd

    from aerohaptix.study.questionnaires import ITEMS, QuestionnaireError, validate_responses
    from aerohaptix.study.session import SessionError, _probe_validator

    check = _probe_validator(truth=None)
    hi = ITEMS["sa_visual"][2]
    for n in (0, hi):
        v = check({"manual": {"sa_visual": n, "sa_haptic": 0}})["score"]["sa_visual"]
        table = pd.DataFrame([{"participant": "P1", "condition": "VSC", "direction": "forward",
                               "item": "sa_visual", "value": v}])
        assert int(validate_responses(table)["value"][0]) == n
    for n in (hi + 1, 5000):
        with pytest.raises(SessionError, match=rf"manual\.sa_visual.*{n}"):
            check({"manual": {"sa_visual": n, "sa_haptic": 0}})
        table = pd.DataFrame([{"participant": "P1", "condition": "VSC", "direction": "forward",
                               "item": "sa_visual", "value": n}])
        with pytest.raises(QuestionnaireError):
            validate_responses(table)


# ------------------------------------------------------------------ MAVLink bridge: the huge-sector stream


def test_a_sector_wider_than_the_circle_or_too_many_sectors_is_refused_naming_the_field() -> None:
    from aerohaptix.bridge.frames import sector_directions
    from aerohaptix.bridge.sensing import Pose, SensingError, obstacle_distance_points

    pose = Pose(np.zeros(3), np.eye(3), 0.0)
    kw = dict(increment=0, angle_offset=0.0, min_distance=10, max_distance=1000, frame=12, pose=pose)
    for width in (1e5, 3.4e38, -361.0):
        with pytest.raises(SensingError, match=r"OBSTACLE_DISTANCE\.increment.*360"):
            obstacle_distance_points([100] * 72, increment_f=width, **kw)
    with pytest.raises(SensingError, match=r"OBSTACLE_DISTANCE\.distances.*73"):
        obstacle_distance_points([100] * 73, increment_f=5.0, **kw)
    full = obstacle_distance_points([100] * 72, increment_f=360.0, **kw)
    assert sum(len(p) for p in full.values()) == 72 * 37  # bounded: 37 rays a sector
    dirs, _ = sector_directions(0.0, 1e30, 1)
    assert len(dirs) == 37


def test_obstacle_memory_holds_at_most_max_points() -> None:
    from aerohaptix.bridge.sensing import ObstacleMemory, SensingError

    mem = ObstacleMemory(max_points=100)
    mem.update("a", {i: np.zeros((10, 3)) for i in range(10)}, 0.0)
    assert len(mem.points()) == 100
    mem.update("a", {0: np.zeros((10, 3))}, 0.1)  # a replacement does not grow it
    with pytest.raises(SensingError, match="points"):
        mem.update("b", {0: np.zeros((1, 3))}, 0.1)
    assert len(mem.points()) == 100
    mem.update("a", {0: None}, 0.2)  # cleared: room again
    mem.update("b", {0: np.zeros((10, 3))}, 0.2)
    mem.expire(0.65)
    assert len(mem.points()) == 10


@pytest.mark.parametrize("width", [1e5, 360.0])
def test_huge_sectors_then_heartbeat_loss_stop_the_vest_within_its_timeout(width) -> None:
    """The probe: OBSTACLE_DISTANCE with huge sector widths, then the heartbeat stops."""
    pytest.importorskip("pymavlink")
    import threading
    import time

    from _standin_autopilot import StandInAutopilot, free_udp_port, wall_ahead
    from aerohaptix.bridge import MavlinkWorld, SetpointOperator
    from aerohaptix.loop import run_flight
    from aerohaptix.vest import Vest, builtin_layout
    from aerohaptix.vest.transports import VirtualTransport

    port = free_udp_port()
    world = MavlinkWorld(f"udpin:127.0.0.1:{port}", d_min=0.5, heartbeat_timeout=0.4)
    ap = StandInAutopilot(port, rate=200.0).start()
    ap.state.update(vx=1.0)
    ap.obstacle = wall_ahead(100)
    frames: list[tuple[float, int]] = []
    lost: list[float] = []
    done: list[object] = []

    def observe(snap) -> None:
        now = time.monotonic()
        frames.append((now, int(np.asarray(snap.levels).max())))
        if snap.levels.any() and not lost and len(frames) > 10:
            huge = wall_ahead(100)
            huge["increment_f"] = width  # the huge-sector stream, 200 a second ...
            ap.obstacle = huge
            ap.heartbeat = False  # ... and no more heartbeats
            lost.append(now)

    def fly() -> None:
        with Vest(builtin_layout(), VirtualTransport()) as vest:
            run_flight(world, SetpointOperator(world), "VSC", preset="default", vest=vest, realtime=True,
                       max_time=2.5, observers=[observe])
            done.append(vest.levels.copy())

    t = threading.Thread(target=fly, daemon=True)
    try:
        t.start()
        t.join(timeout=60)
        assert not t.is_alive(), "the flight never ended"
    finally:
        ap.stop()
        world.close()
    assert lost, "the wall was never felt"
    late = [lv for when, lv in frames if when > lost[0] + 0.4 + 0.25]
    assert late and max(late) == 0  # stopped within the heartbeat timeout (+ a frame and the stream's lag)
    assert not done[0].any()
    assert world.health.startswith("heartbeat lost")
    if width > 360:
        assert world.refused.get("OBSTACLE_DISTANCE", 0) > 0


# ------------------------------------------------------------------ files: full disk, read-only folder


def _mount_tmpfs(folder, options: str) -> None:
    import os
    import subprocess

    if os.geteuid() != 0:
        pytest.skip("mounting a small tmpfs needs root")
    folder.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(folder)], capture_output=True)
    if r.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {r.stderr.decode().strip()}")


@pytest.fixture()
def full_disk(tmp_path):
    """A 64 KiB file system: every write beyond that fails with ENOSPC."""
    import subprocess

    d = tmp_path / "full"
    _mount_tmpfs(d, "size=64k")
    yield d
    subprocess.run(["umount", str(d)], check=False)


@pytest.fixture()
def read_only(tmp_path):
    import subprocess

    d = tmp_path / "ro"
    _mount_tmpfs(d, "ro,size=64k")
    yield d
    subprocess.run(["umount", str(d)], check=False)


def _cli(args: list[str], capsys) -> tuple[int, str]:
    from aerohaptix.cli import main

    code = main(args)
    err = capsys.readouterr().err.strip()
    return code, err


def test_replacing_leaves_the_old_file_and_no_temporary_on_failure(tmp_path) -> None:
    from aerohaptix._durable import replace_text, replacing

    p = tmp_path / "table.csv"
    replace_text(p, "old\n")
    with pytest.raises(RuntimeError), replacing(p) as tmp:
        tmp.write_text("half a ta")
        raise RuntimeError("the writer failed")
    assert p.read_text() == "old\n"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["table.csv"]
    with replacing(p) as tmp:
        assert tmp.parent == p.parent and tmp.suffix == ".csv"  # beside it, same suffix (formats go by it)
        tmp.write_text("new\n")
    assert p.read_text() == "new\n"
    assert sorted(x.name for x in tmp_path.iterdir()) == ["table.csv"]


@pytest.mark.parametrize("cmd", [
    ["layout", "synth", "--out", "{d}/x.csv"],
    ["sim", "run", "--log", "{d}/f.csv", "--csv"],
    ["sim", "run", "--log", "{d}/f.parquet"],
])
def test_a_full_disk_leaves_no_file_and_names_it(cmd, full_disk, capsys) -> None:
    args = [a.format(d=full_disk) for a in cmd]
    target = next(a for a in args if a.startswith(str(full_disk)))
    code, err = _cli(args, capsys)
    assert code == 1
    assert err.startswith(f"error: {target}: ") and "No space left" in err, err
    assert list(full_disk.iterdir()) == []  # nothing torn under the final name, no temporary, no orphan


@pytest.mark.parametrize("cmd", [
    ["study", "simulate", "--out", "{d}/t.csv", "--quick"],
    ["teleop", "fly", "--world", "sim", "--input", "scripted", "--no-view", "--log", "{d}/f.parquet"],
    ["layout", "synth", "--out", "{d}/sub/x.csv"],
    ["sim", "run", "--log", "{d}/f.csv", "--csv"],
    ["study", "design", "--out", "{d}/plan.json"],
])
def test_a_read_only_folder_is_found_before_any_work(cmd, read_only, capsys) -> None:
    args = [a.format(d=read_only) for a in cmd]
    target = next(a for a in args if a.startswith(str(read_only)))
    code, err = _cli(args, capsys)
    out = capsys.readouterr().out
    assert code == 1
    assert err == f"error: {target}: cannot write the output there (Read-only file system)", err
    assert "flying" not in out.lower() and not out.strip()  # nothing was done first


def test_bridge_and_study_run_check_their_output_folder_first(read_only, tmp_path, capsys) -> None:
    code, err = _cli(["bridge", "mavlink", "--connect", "udpin:127.0.0.1:1", "--log", f"{read_only}/f.parquet"],
                     capsys)
    assert code == 1 and f"{read_only}/f.parquet" in err and "Read-only" in err, err
    from aerohaptix.study.design import make_plan, save_plan

    plan = save_plan(make_plan(2), tmp_path / "plan.json")
    code, err = _cli(["study", "run", str(plan), "--participant", "P01", "--out", str(read_only)], capsys)
    assert code == 1 and str(read_only) in err and "Read-only" in err, err


# ------------------------------------------------------------------ study run: SIGTERM in a VSC flight


def test_sigterm_in_a_study_run_vsc_flight_exits_143_with_the_vest_stopped(tmp_path) -> None:
    import math
    import os
    import re
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    from aerohaptix.study.design import make_plan, save_plan
    from aerohaptix.vest.layout import Layout, save_layout
    from aerohaptix.vest.transports.pty_bridge import PtyVirtualVest
    from aerohaptix.vest.transports.virtual import VirtualVest
    from study_driver import HttpClient, drive

    save_plan(make_plan(1, seed=2, conditions=("VSC",)), tmp_path / "plan.json")
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1] / "src"))
    # one chain of 8 units on a bare serial chain (what `study run --transport serial` opens)
    save_layout(Layout.from_dict({
        "format": "aerohaptix-layout", "version": 1, "name": "belt-8", "firmware": "v1",
        "id_mapping": {"per_chain": 30},
        "actuators": [{"id": i, "chain": 0, "address": i,
                       "direction": [math.cos(i * math.pi / 4), math.sin(i * math.pi / 4), 0.0]}
                      for i in range(1, 9)]}), tmp_path / "belt.json")
    with PtyVirtualVest(VirtualVest({0: 9}), mode="chain", chain=0) as bridge:
        proc = subprocess.Popen(
            [sys.executable, "-c", "from aerohaptix.cli import main; main()", "study", "run",
             str(tmp_path / "plan.json"), "--participant", "P01", "--input", "simulated", "--quick",
             "--practice-s", "30", "--http-port", "0", "--transport", "serial", "--port", bridge.port,
             "--layout", str(tmp_path / "belt.json")],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        try:
            page, seen = None, []
            deadline = time.monotonic() + 60
            while page is None and time.monotonic() < deadline and proc.poll() is None:
                seen.append(proc.stderr.readline())
                m = re.search(r"session page: (http://\S+/)", seen[-1])
                page = HttpClient(m.group(1)) if m else None
            assert page is not None, "".join(seen)
            drive(page, until=lambda st: st["page"]["kind"] == "flight")
            assert bridge.wait_until(lambda v: bool(v.running()), 30.0), "the flight never drove the vest"
            proc.send_signal(signal.SIGTERM)
            out, err = proc.communicate(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
                proc.wait(5)
        assert bridge.wait_until(lambda v: not v.running(), 5.0), bridge.vest.running()
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert "Traceback" not in err
    assert "interrupted: the vest is stopped" in err
