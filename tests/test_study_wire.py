"""Issue 19, done: on the default vest the wire is what the study's host wrote, write for write.

The reference is the study's host as DroneSimulation b8ba0bd has it (facts from
/work/shared/reference/authors-firmware.md, ``tactile_feedback_module.py``): after connecting,
the four power converters ids 0, 30, 120, 150 are each sent ``json.dumps`` of
``{'addr': id, 'mode': 1, 'duty': 1, 'freq': 3, 'wave': 1}`` (lines 67-78); per frame
``flush_update`` walks the 32 actuators in file order and, for each whose duty differs from
the last frame's, writes a stop ``{'addr', 'mode': 0, 'duty': 0, 'freq': 2, 'wave': 0}``
twice or a start ``{'addr', 'mode': 1, 'duty': d, 'freq': 2, 'wave': 0}`` once (94-124),
one object per write; nothing else (no keep-alive, no stop-all at start or end). The
levels fed in are those the authors' own loop produced (tests/data/authors-frames) and
those of a simulated flight.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from aerohaptix.vest.layout import builtin_layout
from aerohaptix.vest.opening import open_vest

FRAMES = Path(__file__).parent / "data" / "authors-frames"
LAYOUT = builtin_layout("aerohaptix-32")
CONVERTERS = (0, 30, 120, 150)


def _authors_host(frames: list[dict[int, int]], file_order: list[int]) -> list[bytes]:
    """The writes the study's host makes for these frames of {id: duty} (its rules, above)."""
    out = [json.dumps({"addr": b, "mode": 1, "duty": 1, "freq": 3, "wave": 1}).encode() for b in CONVERTERS]
    last = {i: -1 for i in file_order}
    for lv in frames:
        cur = {i: lv.get(i, -1) for i in file_order}
        for i in file_order:
            if last[i] != cur[i]:
                if cur[i] == -1:
                    stop = json.dumps({"addr": i, "mode": 0, "duty": 0, "freq": 2, "wave": 0}).encode()
                    out += [stop, stop]
                else:
                    out.append(json.dumps({"addr": i, "mode": 1, "duty": cur[i], "freq": 2, "wave": 0}).encode())
        last = cur
    return out


def _wire(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines()]


def _our_writes(frames: list[dict[int, int]], tmp_path: Path) -> list[dict]:
    from aerohaptix.cbf import get_preset

    log = tmp_path / "wire.jsonl"
    clock = [0.0]
    vest = open_vest(LAYOUT, "virtual", clock=lambda: clock[0], wire_log=log, install_signal_handlers=False)
    freq = get_preset("paper").frequency
    ids = [int(i) for i in LAYOUT.ids]
    with vest:
        for k, lv in enumerate(frames):
            clock[0] = 0.02 * (k + 1)
            vest.set(np.array([lv.get(i, 0) for i in ids]), freq=freq)
        n = len(_wire(log))
    return _wire(log)[:n]  # the flight's writes (close only stops what still runs)


def test_the_authors_frames_go_on_the_wire_as_the_study_host_wrote_them(tmp_path: Path) -> None:
    rows = [json.loads(line) for line in (FRAMES / "frames.jsonl").read_text().splitlines() if line.strip()]
    frames = [{int(k): int(v) for k, v in r["levels"].items()} for r in rows]
    import csv

    with (FRAMES / "actuators.csv").open() as f:
        file_order = [int(r["id"]) for r in csv.DictReader(f)]
    assert file_order == [int(i) for i in LAYOUT.ids]  # the layout is the authors' file, in its order
    want = _authors_host(frames, file_order)
    got = _our_writes(frames, tmp_path)
    assert len(want) > 1000
    assert [bytes.fromhex(w["payload"]) for w in got] == want  # byte for byte, write for write
    assert all(w["protocol"] == "json" and w["transport"] == "virtual" for w in got)
    assert all(w["text"].encode() == bytes.fromhex(w["payload"]) for w in got)


def _check_study_wire(writes: list[dict]) -> None:
    """JSON only; converters started once, first; every other start carries freq 2, wave 0 (index 4, the
    paper preset's); no write repeats a state already on the vest (a stop's second copy aside)."""
    assert writes and all(w["protocol"] == "json" for w in writes)
    objs = [json.loads(w["text"]) for w in writes]
    assert [o["addr"] for o in objs[:4]] == list(CONVERTERS)
    assert all((o["mode"], o["duty"], o["freq"], o["wave"]) == (1, 1, 3, 1) for o in objs[:4])
    assert all(o["addr"] not in CONVERTERS for o in objs[4:])  # once, never stopped
    state: dict[int, tuple] = {}
    prev = None
    for o in objs:
        key = (o["mode"], o["duty"], o["freq"], o["wave"]) if o["mode"] == 1 else (0,)
        if o["mode"] == 1:
            assert (o["freq"], o["wave"]) == ((3, 1) if o["addr"] in CONVERTERS else (2, 0)), o
            assert 1 <= o["duty"] <= 15
        repeat = state.get(o["addr"], (0,)) == key
        assert not repeat or (o["mode"] == 0 and prev == o), f"write repeats the vest's state: {o}"
        state[o["addr"]] = key
        prev = o


def test_a_simulated_vsc_flight_on_the_default_vest(tmp_path: Path) -> None:
    """`aerohaptix sim run --wire-log`: the study's wire, and the host's rules give the same bytes."""
    from aerohaptix.cli import main

    wire, log = tmp_path / "wire.jsonl", tmp_path / "flight.parquet"
    assert main(["sim", "run", "--condition", "VSC", "--preset", "paper", "--scene-seed", "3", "--operator-seed",
                 "2", "--max-time", "30", "--wire-log", str(wire), "--log", str(log)]) == 0
    writes = _wire(wire)
    _check_study_wire(writes)
    starts = [w for w in writes[4:] if json.loads(w["text"])["mode"] == 1]
    assert len(starts) >= 5  # it did vibrate
    # the same flight's levels through the study host's rules: the same bytes
    import pandas as pd

    frame = pd.read_parquet(log)
    ids = [int(i) for i in LAYOUT.ids]
    cols = sorted((c for c in frame.columns if c.startswith("level_")), key=lambda c: int(c.split("_")[1]))
    levels = frame[cols].to_numpy()
    frames = [{ids[j]: int(v) for j, v in enumerate(row) if v} for row in levels]
    want = _authors_host(frames, ids)
    got = [bytes.fromhex(w["payload"]) for w in writes]
    assert got[: len(want)] == want
    # after the flight: a stop (twice) to whatever still ran, nothing else
    tail = [json.loads(b) for b in got[len(want):]]
    assert all(o["mode"] == 0 for o in tail) and len(tail) % 2 == 0


def test_batched_json_is_opt_in_and_executes_the_same(tmp_path: Path) -> None:
    frames = [{151: 3, 31: 9}, {151: 3}, {}, {125: 15, 5: 1}]
    one = open_vest(LAYOUT, "virtual", clock=lambda: 0.0, install_signal_handlers=False)
    seven = open_vest(LAYOUT, "virtual", clock=lambda: 0.0, json_batch=7, wire_log=tmp_path / "w.jsonl",
                      install_signal_handlers=False)
    ids = [int(i) for i in LAYOUT.ids]
    for lv in frames:
        for v in (one, seven):
            v.set(np.array([lv.get(i, 0) for i in ids]), freq=4)
        assert one.transport.vest.snapshot() == seven.transport.vest.snapshot()
    seven.close()
    one.close()
    writes = _wire(tmp_path / "w.jsonl")
    assert max(w["text"].count("\n") + 1 for w in writes) > 1 and all(w["text"].count("\n") < 7 for w in writes)
    with pytest.raises(ValueError, match="json-batch"):
        open_vest("ideal-32", json_batch=2, open=False)
