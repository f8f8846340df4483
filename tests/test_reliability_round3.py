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
    assert b"tlx.mental" in reply  # the field, as the page highlights it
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


# ------------------------------------------------------------------ study journals with one damaged record

_JOURNAL = [
    {"type": "session", "participant": "P01", "number": 1, "plan": "abc", "plan_file": "plan.json"},
    {"type": "instructions", "item": "instructions"},
    {"type": "start", "item": "trial-01", "attempt": 1},
    {"type": "probe", "item": "trial-01", "attempt": 1,
     "truth": {"t": 3.0, "along": 10.0, "obstacles": [{"category": "visual"}, {"category": "haptic"}]},
     "answer": {"sectors": ["front"]}, "score": {"sa_visual": 1, "sa_haptic": 0}},
    {"type": "trial", "item": "trial-01", "attempt": 1, "condition": "VSC", "direction": "forward", "block": 1,
     "status": "completed", "frames": 100, "log": None, "position": 1, "index": 1, "map": 1, "map_seed": 5,
     "probe_along_m": 10, "metrics": {"distance_m": 30.0, "mean_speed_mps": 2.0}},
    {"type": "form", "item": "form-b1", "attempt": 1, "condition": "VSC", "block": 1,
     "rows": [{"item": "tlx_mental", "value": 50}]},
    {"type": "done"},
]


def _write_journal(folder, records: list, raw_line: str | None = None, at: int | None = None):
    lines = [json.dumps(r) for r in records]
    if raw_line is not None:
        lines[at] = raw_line
    (folder / "P01").mkdir(parents=True, exist_ok=True)
    path = folder / "P01" / "journal.jsonl"
    path.write_text("\n".join(lines) + "\n")
    return path


def _damaged(at: int, **change):
    rec = dict(_JOURNAL[at])
    for k, v in change.items():
        if v is _DROP:
            rec.pop(k)
        else:
            rec[k] = v
    return json.dumps(rec)


_DROP = object()
_DAMAGE = [
    (0, dict(participant=_DROP), "participant"),
    (0, dict(participant=["P01"]), "participant"),
    (2, dict(attempt=["x"]), "attempt"),
    (4, dict(item=["trial-01"]), "item"),
    (4, dict(condition=None), "condition"),
    (3, dict(score={"sa_visual": "many", "sa_haptic": 0}), "score"),
    (3, dict(truth=_DROP), "truth"),
    (5, dict(rows=[{"item": "tlx_mental", "value": [50]}]), "rows"),
    (4, dict(metrics=[1, 2]), "metrics"),
    (1, dict(type="nonsense"), "type"),
]


def test_the_undamaged_journal_collects(tmp_path) -> None:
    from aerohaptix.study.collect import collect_study

    _write_journal(tmp_path, _JOURNAL)
    tables = collect_study(tmp_path)
    assert len(tables["trials"]) == 1 and len(tables["sa"]) == 1


@pytest.mark.parametrize("at,change,field", _DAMAGE, ids=[f"{a}-{f}" for a, _, f in _DAMAGE])
def test_a_journal_with_one_damaged_record_is_one_line_naming_file_line_and_field(tmp_path, capsys, at, change,
                                                                                  field) -> None:
    path = _write_journal(tmp_path, _JOURNAL, _damaged(at, **change), at)
    code, err = _cli(["study", "collect", str(tmp_path)], capsys)
    assert code == 2, err
    assert err.startswith(f"error: {path}: line {at + 1}: field {field!r}"), err
    assert "\n" not in err


def test_a_journal_attempt_of_1e400_names_the_field(tmp_path, capsys) -> None:
    raw = json.dumps(_JOURNAL[2]).replace('"attempt": 1', '"attempt": 1e400')
    path = _write_journal(tmp_path, _JOURNAL, raw, 2)
    code, err = _cli(["study", "collect", str(tmp_path)], capsys)
    assert code == 2 and err.startswith(f"error: {path}: line 3: field 'attempt'"), err


# ------------------------------------------------------------------ plans, layouts, scenes: bad values and big integers


@pytest.fixture(scope="module")
def plan_text(tmp_path_factory) -> str:
    from aerohaptix.study.design import make_plan, save_plan

    p = save_plan(make_plan(2), tmp_path_factory.mktemp("plan") / "plan.json")
    return p.read_text()


@pytest.mark.parametrize("field,bad", [("index", "null"), ("map_seed", '"abc"'), ("map_seed", "-1"),
                                       ("block", "true"), ("position", "2.5"), ("map", "1e400")])
def test_a_plan_step_with_a_bad_value_names_file_field_and_value(plan_text, tmp_path, capsys, field, bad) -> None:
    import re

    d = json.loads(plan_text)
    step = next(i for i, s in enumerate(d["participants"][0]["steps"]) if s["kind"] == "trial")
    text = json.dumps(d, indent=1)
    # replace the first trial's value in place, as a hand edit would
    first = text.index('"kind": "trial"')
    m = re.compile(rf'"{field}": [^,\n]+').search(text, first)
    path = tmp_path / "plan.json"
    path.write_text(text[:m.start()] + f'"{field}": {bad}' + text[m.end():])
    code, err = _cli(["study", "run", str(path), "--participant", "P01"], capsys)
    assert code == 2, err
    assert f"{path}: participants[0].steps[{step}].{field}" in err, err


_BIG = "1" + "0" * 5000


def test_json_big_integers_name_the_file(plan_text, tmp_path) -> None:
    from aerohaptix.sim.scene import generate_scene
    from aerohaptix.sim.scenefile import load_scene, save_scene
    from aerohaptix.study.design import load_plan
    from aerohaptix.vest.layout import builtin_layout, layout_to_json, load_layout

    scene = tmp_path / "scene.json"
    save_scene(generate_scene("forward", seed=1), scene)
    layout = tmp_path / "layout.json"
    layout.write_text(layout_to_json(builtin_layout()))
    plan = tmp_path / "plan.json"
    plan.write_text(plan_text)
    for path, load in ((scene, load_scene), (layout, load_layout), (plan, load_plan)):
        text = path.read_text()
        i = text.index("{") + 1
        path.write_text(text[:i] + f'"big": {_BIG}, ' + text[i:])
        with pytest.raises(ValueError, match=rf"^{path}: .*too long"):
            load(path)


# ------------------------------------------------------------------ flight logs: deep metadata, string times, NaN


def _log(tmp_path, name: str = "f.parquet"):
    from aerohaptix.sim.scene import generate_scene
    from aerohaptix.sim.trial import run_trial

    r = run_trial(generate_scene("forward", seed=3), "VSC", seed=3, max_time=0.5)
    return r, r.log.copy(), r.meta


def test_a_parquet_log_with_deep_metadata_or_string_times_is_named(tmp_path) -> None:
    from aerohaptix.loop.interfaces import LoopError
    from aerohaptix.loop.log import _META_KEY, read_log, write_log

    _, frame, meta = _log(tmp_path)
    deep = tmp_path / "deep.parquet"
    write_log(frame, deep, meta)
    import pyarrow.parquet as pq

    table = pq.read_table(deep)
    table = table.replace_schema_metadata({_META_KEY: b"[" * 100_000 + b"]" * 100_000})
    pq.write_table(table, deep)
    with pytest.raises(LoopError, match="metadata is refused") as info:
        read_log(deep)
    assert str(deep) in str(info.value)
    strings = tmp_path / "strings.parquet"
    write_log(frame.assign(t=[f"{x:.3f}" for x in frame["t"]]), strings, meta)
    with pytest.raises(LoopError, match=r"column 't': expected numbers") as info:
        read_log(strings)
    assert str(strings) in str(info.value)


def test_study_collect_refuses_a_log_with_nan_positions_naming_it(tmp_path, capsys) -> None:
    from aerohaptix.loop.log import write_log

    r, frame, meta = _log(tmp_path)
    frame.loc[frame.index[3], "qx"] = float("nan")
    records = [dict(x) for x in _JOURNAL]
    records[4] = {**records[4], "log": "trial-01-a1.parquet"}
    path = _write_journal(tmp_path, records)
    write_log(frame, path.parent / "trial-01-a1.parquet", meta)
    code, err = _cli(["study", "collect", str(tmp_path)], capsys)
    assert code == 2, err
    assert "trial-01-a1.parquet" in err and "column 'qx'" in err and "row 4" in err, err
    assert not (tmp_path / "trials.csv").exists()


# ------------------------------------------------------------------ layout models and perceptual data


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    pytest.importorskip("torch")
    from aerohaptix.cli import main

    d = tmp_path_factory.mktemp("model")
    assert main(["layout", "synth", "-o", str(d / "d.csv"), "--participants", "1",
                 "--repetitions", "1", "--seed", "1"]) == 0
    assert main(["layout", "fit", str(d / "d.csv"), "-o", str(d / "m.pt"), "--epochs", "5", "--threads", "1"]) == 0
    return d / "m.pt"


def test_a_model_with_a_nan_bias_is_named(model, tmp_path) -> None:
    import shutil

    import torch

    from aerohaptix.layoutopt.mapping import MappingError, load_model

    state = torch.load(model, weights_only=True)
    bias = next(k for k in state if k.endswith("bias"))
    state[bias][0] = float("nan")
    bad = tmp_path / "bad.pt"
    torch.save(state, bad)
    shutil.copy(model.with_suffix(".json"), bad.with_suffix(".json"))
    with pytest.raises(MappingError, match=rf"^{bad}: parameter {bias!r}: not finite"):
        load_model(bad)


def test_a_model_whose_body_has_no_path_is_named(model, tmp_path, capsys) -> None:
    import shutil

    from aerohaptix.layoutopt.mapping import MappingError, load_model

    bad = tmp_path / "bad.pt"
    shutil.copy(model, bad)
    meta = json.loads(model.with_suffix(".json").read_text())
    meta["body"] = {"kind": "mesh", "scale": 1.0}
    bad.with_suffix(".json").write_text(json.dumps(meta))
    with pytest.raises(MappingError, match=rf"^{bad.with_suffix('.json')}: field 'body.path'"):
        load_model(bad)


def test_perceptual_data_far_off_the_body_is_refused_and_no_infinite_scale_is_written(model, tmp_path) -> None:
    import pandas as pd

    from aerohaptix.layoutopt.dataset import DatasetError, read_dataset

    d = pd.read_csv(model.parent / "d.csv")
    d.loc[2, "x"] = 1e300
    bad = tmp_path / "far.csv"
    d.to_csv(bad, index=False, float_format="%.17g")
    with pytest.raises(DatasetError, match=r"row 3, field 'x' \(value 1e\+300\)"):
        read_dataset(bad)
    assert not list(tmp_path.glob("*.json"))


# ------------------------------------------------------------------ questionnaires, statistics


def test_ragged_and_header_only_answer_tables_are_refused(tmp_path, capsys) -> None:
    from aerohaptix.study.questionnaires import QuestionnaireError, load_responses

    head = "participant,condition,direction,item,value\n"
    only = tmp_path / "header.csv"
    only.write_text(head)
    with pytest.raises(QuestionnaireError, match=rf"^{only}: no answers"):
        load_responses(only)
    for line, n in (("P1,VSC,,tlx_mental,50,9", 6), ("P1,VSC,,tlx_mental", 4)):
        ragged = tmp_path / "ragged.csv"
        ragged.write_text(head + "P1,VSC,,tlx_physical,50\n" + line + "\n")
        with pytest.raises(QuestionnaireError, match=rf"^{ragged}: row 3: {n} fields, the header has 5"):
            load_responses(ragged)


def test_huge_finite_values_that_vary_give_the_same_f_as_small_ones() -> None:
    import pandas as pd

    from aerohaptix.study.stats import rm_anova

    rng = np.random.default_rng(0)
    rows = [dict(participant=p, condition=c, direction=dr, v=rng.normal() + (c == "B"))
            for p in range(6) for c in "ABC" for dr in "xy"]
    d = pd.DataFrame(rows)
    small = rm_anova(d, "v")
    for scale in (1e200, 1e-200):
        big = rm_anova(d.assign(v=d["v"] * scale), "v")
        assert [e.F for e in big.effects] == pytest.approx([e.F for e in small.effects], rel=1e-9)
        assert not any("no error variance" in n for n in big.notes)


# ------------------------------------------------------------------ the vest: levels, a second open, a bare chain


@pytest.mark.parametrize("value,at", [(float("inf"), 5), (2**70, 5), (-(2**70), 9), (1e300, 2), (float("nan"), 7),
                                      (2**64 - 1, 30), (16.0, 1)])
def test_vest_set_names_the_element_at_fault(value, at) -> None:
    from aerohaptix.vest import Vest, builtin_layout
    from aerohaptix.vest.vest import LevelError

    layout = builtin_layout()
    levels = [1] * len(layout)
    levels[at] = value
    with Vest(layout, keepalive_hz=0, install_signal_handlers=False) as vest:
        with pytest.raises(LevelError, match=rf"^levels\[{at}\] = .*actuator id {layout.actuators[at].id}\)"):
            vest.set(levels)
        with pytest.raises(LevelError, match=rf"^levels\[{at}\] = "):
            vest.set(np.asarray(levels, dtype=float) if isinstance(value, float) else levels)


def test_serial_transport_reopened_is_a_transport_error_naming_the_port() -> None:
    import os
    import pty

    from aerohaptix.vest.transports.base import TransportError
    from aerohaptix.vest.transports.serial import SerialTransport

    master, slave = pty.openpty()
    try:
        name = os.ttyname(slave)
        t = SerialTransport(name)
        t.open()
        t.open()  # open twice: nothing happens
        assert t.is_open
        t.close()
        try:
            t.open()  # again after close: either it opens, or one clear error
        except TransportError as exc:
            assert name in str(exc)
        finally:
            t.close()
    finally:
        os.close(master)
        os.close(slave)


def test_serial_chain_mode_with_a_multi_chain_layout_is_refused_before_connecting(capsys) -> None:
    from aerohaptix._cli import OptionError, open_transport
    from aerohaptix.vest import builtin_layout

    with pytest.raises(OptionError, match=r"^--serial-mode: .*chain\(s\) \[0, 1"):
        open_transport("serial", builtin_layout(), port="/dev/does-not-exist", serial_mode="chain")
    code, err = _cli(["vest", "test", "--transport", "serial", "--port", "/dev/does-not-exist"], capsys)
    assert code == 2 and err.startswith("error: --serial-mode: "), err
