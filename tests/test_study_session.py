"""The session runner through its own API: every item on disk, repeat, abort, resume, torn journals."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pandas as pd
import pytest
from typer.testing import CliRunner

from aerohaptix.cli import app
from aerohaptix.study.collect import collect_study, write_collected
from aerohaptix.study.design import make_plan, save_plan
from aerohaptix.study.flights import LiveFlight, simulated_input
from aerohaptix.study.probe import ProbeTruth, TruthObstacle
from aerohaptix.study.questionnaires import load_responses
from aerohaptix.study.session import (
    FlightOutcome,
    SessionAborted,
    SessionError,
    SessionHub,
    read_journal,
    run_session,
    session_items,
)
from aerohaptix.study.simulate import load_trials
from aerohaptix.vest import Vest, VirtualTransport, VirtualVest, builtin_layout
from study_driver import default_answer, drive_in_thread

TRUTH = ProbeTruth(1.0, 12.0, (12.0, 0.0, 0.0), 0.0, "VSC", 10.0, (
    TruthObstacle(0, "seen", "front", 5.0, True, False), TruthObstacle(1, "felt", "right", 1.0, False, True)))


def scripted_flight(frames: int = 40, log: list | None = None, long: str | None = None):
    """A flight for the state machine tests: frames that honour pause/repeat/abort, a probe at frame 10.

    ``long``: the item that flies 400 frames instead (time for a control to arrive mid-flight).
    """

    def fly(req, control):
        if log is not None:
            log.append((req.item, req.attempt))
        n = 400 if req.item == long else frames
        for i in range(n):
            control.check()
            if req.probe_along_m is not None and i == 10:
                control.probe(TRUTH)
            control.progress(along=float(i), t=i * 0.02)
            time.sleep(0.002)
        return FlightOutcome("completed" if req.probe_along_m is not None else "practice", n,
                             {"distance_m": 50.0, "collision_events": 0, "completed": True}, None, 0.1, 50.0)

    return fly


def _plan(n: int = 1):
    return make_plan(n, seed=4, probe_range=(4, 10))


def _types(records, kind):
    return [r for r in records if r["type"] == kind]


def test_a_whole_session_lands_on_disk(tmp_path: Path) -> None:
    plan = _plan()
    hub = SessionHub()
    t, _ = drive_in_thread(hub)
    res = run_session(plan, "P01", tmp_path, scripted_flight(), hub, practice_s=1)
    t.join(5)
    rec = read_journal(res.journal)
    items = session_items(plan, 1)
    assert res.complete and res.ran == tuple(i.id for i in items)
    assert rec[0]["type"] == "session" and rec[-1]["type"] == "done"
    assert len(_types(rec, "trial")) == 9 and len(_types(rec, "probe")) == 9 and len(_types(rec, "form")) == 3
    assert len(_types(rec, "practice")) == 3
    # each probe lands before its trial record, each form after its block's trials
    order = [(r["type"], r.get("item")) for r in rec]
    for k in range(1, 10):
        assert order.index(("probe", f"trial-{k:02d}")) < order.index(("trial", f"trial-{k:02d}"))
    p = _types(rec, "probe")[0]
    assert p["score"]["sa_visual"] == 1 and p["score"]["sa_haptic"] == 1  # front seen, right felt
    # the journal's order is the plan's order
    trials = [r["item"] for r in _types(rec, "trial")]
    assert trials == [i.id for i in items if i.kind == "trial"]


def test_repeat_during_a_flight_keeps_both_attempts(tmp_path: Path) -> None:
    plan = _plan()
    hub = SessionHub()
    flown: list = []
    state = {"sent": False}

    def policy(page, st):
        if page["kind"] == "flight" and page.get("item") == "trial-02" and not state["sent"]:
            state["sent"] = True
            assert hub.control("repeat")["ok"]
        return default_answer(page)

    t, _ = drive_in_thread(hub, policy=policy)
    run_session(plan, "P01", tmp_path, scripted_flight(log=flown, long="trial-02"), hub, practice_s=1)
    t.join(5)
    rec = read_journal(tmp_path / "P01" / "journal.jsonl")
    t2 = [r for r in _types(rec, "trial") if r["item"] == "trial-02"]
    assert [(r["attempt"], r["status"]) for r in t2] == [(1, "repeated"), (2, "completed")]
    assert flown.count(("trial-02", 1)) == 1 and flown.count(("trial-02", 2)) == 1
    tables = collect_study(tmp_path)
    row = tables["trials"].set_index("item").loc["trial-02"]
    assert (row["attempt"], row["repeats"]) == (2, 1)
    assert len(tables["trials"]) == 9


def test_repeat_between_items_voids_the_last_flight(tmp_path: Path) -> None:
    plan = _plan()
    hub = SessionHub()
    flown: list = []
    state = {"sent": False}

    def policy(page, st):
        if page["kind"] == "ready" and page["item"] == "trial-02" and not state["sent"]:
            state["sent"] = True
            hub.control("repeat")
            return None
        return default_answer(page)

    t, _ = drive_in_thread(hub, policy=policy)
    run_session(plan, "P01", tmp_path, scripted_flight(log=flown), hub, practice_s=1)
    t.join(5)
    rec = read_journal(tmp_path / "P01" / "journal.jsonl")
    assert [r for r in rec if r["type"] == "repeat"][0]["item"] == "trial-01"
    assert [f for f in flown if f[0] == "trial-01"] == [("trial-01", 1), ("trial-01", 2)]
    assert collect_study(tmp_path)["trials"].set_index("item").loc["trial-01", "attempt"] == 2


def test_abort_then_resume_never_duplicates(tmp_path: Path) -> None:
    plan = _plan()
    hub = SessionHub()

    def policy(page, st):
        if page["kind"] == "probe" and page["item"] == "trial-04":
            hub.control("abort")
            return None
        return default_answer(page)

    t, _ = drive_in_thread(hub, policy=policy, until=lambda st: hub.closed)
    flown: list = []
    with pytest.raises(SessionAborted, match="trial-04"):
        run_session(plan, "P01", tmp_path, scripted_flight(log=flown), hub, practice_s=1)
    hub.close()
    t.join(5)
    with pytest.raises(SessionError, match="--resume"):
        run_session(plan, "P01", tmp_path, scripted_flight(), SessionHub())
    hub = SessionHub()
    t, _ = drive_in_thread(hub)
    res = run_session(plan, "P01", tmp_path, scripted_flight(log=flown), hub, resume=True, practice_s=1)
    t.join(5)
    assert res.ran[0] == "trial-04" and "trial-03" in res.skipped
    rec = read_journal(res.journal)
    done = [r["item"] for r in rec if r["type"] in ("trial", "form", "practice", "instructions")]
    assert len(done) == len(set(done)) == 16
    assert flown.count(("trial-04", 1)) == 1 and ("trial-04", 2) in flown


def test_pause_freezes_the_flight(tmp_path: Path) -> None:
    plan = _plan()
    hub = SessionHub()
    seen: list = []

    def policy(page, st):
        if page["kind"] == "flight" and page["item"] == "trial-01" and not seen:
            hub.control("pause")
            a0 = hub.state()["status"].get("along")
            time.sleep(0.3)
            seen.append((a0, hub.state()["status"].get("along"), hub.state()["paused"]))
            hub.control("resume")
        return default_answer(page)

    t, _ = drive_in_thread(hub, policy=policy)
    run_session(plan, "P01", tmp_path, scripted_flight(long="trial-01"), hub, practice_s=1)
    t.join(5)
    a0, a1, paused = seen[0]
    assert paused and a1 is not None and a1 - (a0 or 0) <= 1.0  # at most the frame in progress


def test_a_torn_line_is_kept_aside_and_touches_no_one_else(tmp_path: Path) -> None:
    plan = _plan(2)
    for who in ("P01", "P02"):
        hub = SessionHub()
        t, _ = drive_in_thread(hub, until=lambda st: st["page"].get("item") == "trial-03" and st["page"]["kind"] == "ready")
        th_exc: list = []

        def stop(hub=hub):
            while not (hub.state()["page"].get("item") == "trial-03" and hub.state()["page"]["kind"] == "ready"):
                time.sleep(0.01)
            hub.control("abort")

        import threading
        threading.Thread(target=stop, daemon=True).start()
        with pytest.raises(SessionAborted):
            run_session(plan, who, tmp_path, scripted_flight(), hub, practice_s=1)
        t.join(5)
        del th_exc
    j1 = tmp_path / "P01" / "journal.jsonl"
    before_p2 = (tmp_path / "P02" / "journal.jsonl").read_bytes()
    with open(j1, "ab") as fh:
        fh.write(b'{"type": "trial", "item": "trial-03", "att')  # a crash in the middle of a write
    with pytest.warns(RuntimeWarning, match="incomplete"):
        rec = read_journal(j1)
    assert rec[-1]["type"] == "abort"
    assert (tmp_path / "P01" / "journal.jsonl.torn").read_bytes().startswith(b'{"type": "trial"')
    assert (tmp_path / "P02" / "journal.jsonl").read_bytes() == before_p2
    assert len(collect_study(tmp_path)["trials"]) == 4


def test_participants_and_plans_are_checked(tmp_path: Path) -> None:
    plan = _plan()
    with pytest.raises(SessionError, match="not in the plan"):
        run_session(plan, "P07", tmp_path, scripted_flight(), SessionHub())
    with pytest.raises(SessionError, match="label like P03"):
        run_session(plan, "bob", tmp_path, scripted_flight(), SessionHub())
    hub = SessionHub()
    t, _ = drive_in_thread(hub)
    run_session(plan, "1", tmp_path, scripted_flight(), hub, practice_s=0.1)
    t.join(5)
    with pytest.raises(SessionError, match="another plan"):
        run_session(make_plan(1, seed=5), "P01", tmp_path, scripted_flight(), SessionHub(), resume=True)


def test_answers_are_validated_on_the_page(tmp_path: Path) -> None:
    hub = SessionHub()
    seq = hub.show({"kind": "probe"}, {"probe": lambda d: d if isinstance(d, dict) else (_ for _ in ()).throw(ValueError("bad"))})
    assert hub.submit(seq - 1, "probe", {})["ok"] is False
    assert "not expected" in hub.submit(seq, "form", {})["error"]
    assert hub.submit(seq, "probe", 3)["error"] == "bad"
    assert hub.submit(seq, "probe", {})["ok"] and not hub.submit(seq, "probe", {})["ok"]
    assert not hub.control("explode")["ok"]


def _sim_session(plan, who: str, out: Path, seed: int) -> None:
    lay = builtin_layout("aerohaptix-32")
    virtual = VirtualVest.from_layout(lay)
    vest = Vest(lay, VirtualTransport(virtual))
    vest.open()
    actuators = {(a.chain, a.address) for a in lay.actuators}
    try:
        flight = LiveFlight(lambda w, s, r: simulated_input(w, s, seed, r.condition), vest=vest, realtime=False,
                            tunnel_length=15.0, scene_config={"n_obstacles": 5, "along_range": (4.0, 12.0)}, max_time=30)
        hub = SessionHub()
        t, _ = drive_in_thread(hub)
        run_session(plan, who, out, flight, hub, practice_s=0.5)
        t.join(10)
        assert not set(virtual.running()) & actuators  # every flight ended with the vest stopped
    finally:
        vest.close()


def test_simulated_sessions_collect_and_analyze(tmp_path: Path) -> None:
    """Three participants over the simulator with simulated operators, then study collect and study analyze."""
    plan = _plan(3)
    save_plan(plan, tmp_path / "plan.json")
    for k in range(1, 4):
        _sim_session(plan, f"P0{k}", tmp_path, seed=k)
    rec = read_journal(tmp_path / "P01" / "journal.jsonl")
    assert all(r["probed"] for r in _types(rec, "trial"))
    assert all((tmp_path / "P01" / r["log"]).exists() for r in _types(rec, "trial"))
    runner = CliRunner()
    res = runner.invoke(app, ["study", "collect", str(tmp_path)])
    assert res.exit_code == 0, res.output
    assert "3 sessions (3 complete), 27 trials" in res.output
    trials = load_trials(tmp_path / "trials.csv")
    assert set(trials["condition"]) == {"NA", "FSC", "VSC"}  # NA read as a label, not a missing value
    assert (trials["completed"] | (trials["status"] == "timeout")).all()
    raw = pd.read_csv(tmp_path / "trials.csv", keep_default_na=False)
    assert (raw["condition"] == "NA").sum() == 9
    answers = load_responses(tmp_path / "answers.csv")
    assert (answers["condition"] == "NA").any() and len(answers) == 3 * (3 * 16 + 9 * 2)
    sa = pd.read_csv(tmp_path / "sa.csv", keep_default_na=False)
    assert len(sa) == 27 and set(sa["condition"]) == {"NA", "FSC", "VSC"}
    out = tmp_path / "analysis"
    res = runner.invoke(app, ["study", "analyze", str(tmp_path / "trials.csv"), "--out", str(out),
                              "--questionnaires", str(tmp_path / "answers.csv")])
    assert res.exit_code == 0, res.output
    assert (out / "summary.md").exists() and (out / "objective.png").exists()
    # the collected metrics are those of the flight logs
    log = pd.read_parquet(tmp_path / "P01" / "trial-01-a1.parquet")
    from aerohaptix.loop import compute_metrics

    m = compute_metrics(log, goal=15.0)
    row = trials[(trials["participant"] == "P01") & (trials["item"] == "trial-01")].iloc[0]
    assert row["distance_m"] == pytest.approx(m["distance_m"])
    j = json.loads((tmp_path / "P01" / "journal.jsonl").read_text().splitlines()[0])
    assert j["participant"] == "P01"
    write_collected(collect_study(tmp_path), tmp_path / "again")
    assert (tmp_path / "again" / "trials.csv").read_text() == (tmp_path / "trials.csv").read_text()


def test_a_simulated_session_flies_the_same_flights_every_time(tmp_path: Path) -> None:
    """`study run --fast` with simulated operators: the virtual vest (wall clock, keep-alive on) repeats exactly."""
    from aerohaptix.loop import read_log

    plan = _plan(1)
    for run in ("a", "b"):
        (tmp_path / run).mkdir()
        _sim_session(plan, "P01", tmp_path / run, seed=4)
    logs = sorted((tmp_path / "a" / "P01").glob("trial-*.parquet"))
    assert len(logs) == 9
    vib = 0
    for path in logs:
        a, b = read_log(path).frame, read_log(tmp_path / "b" / "P01" / path.name).frame
        machine = [c for c in a.columns if c.startswith(("cost_", "wall_ns"))]
        pd.testing.assert_frame_equal(a.drop(columns=machine), b.drop(columns=machine), check_exact=True)
        vib += int(a["vest_commands"].sum() > 0)
    assert vib == 3  # the three VSC trials sent to the vest


@pytest.mark.parametrize("action", ["abort", "repeat"])
def test_a_stopped_vibration_flight_leaves_the_vest_off(tmp_path: Path, action: str) -> None:
    """Abort or repeat a VSC trial over the simulator while the vest vibrates: the loop's finally stops it."""
    plan = make_plan(1, seed=4, probe_range=(4, 5))
    vsc = f"trial-{next(s for s in plan.participants[0].trials if s.condition == 'VSC').index:02d}"
    lay = builtin_layout("aerohaptix-32")
    virtual = VirtualVest.from_layout(lay)
    vest = Vest(lay, VirtualTransport(virtual))
    vest.open()
    actuators = {(a.chain, a.address) for a in lay.actuators}
    hub = SessionHub()
    on_at_stop: list = []

    class Trigger:
        """The simulated operator, sending the control the first frame an actuator runs in that trial."""

        def __init__(self, inner, item):
            self.inner, self.item = inner, item

        def reset(self, scene):
            self.inner.reset(scene)

        def act(self, obs):
            running = set(virtual.running()) & actuators
            if self.item == vsc and not on_at_stop and running:
                on_at_stop.append(running)
                hub.control(action)
            return self.inner.act(obs)

    flight = LiveFlight(lambda w, s, r: Trigger(simulated_input(w, s, 2, r.condition), r.item), vest=vest,
                        realtime=False, tunnel_length=15.0,
                        scene_config={"n_obstacles": 8, "along_range": (4.0, 12.0)}, max_time=30)
    t, _ = drive_in_thread(hub, until=lambda st: hub.closed)
    try:
        if action == "abort":
            with pytest.raises(SessionAborted):
                run_session(plan, "P01", tmp_path, flight, hub, practice_s=0.2)
        else:
            run_session(plan, "P01", tmp_path, flight, hub, practice_s=0.2)
        hub.close()
        t.join(10)
        assert on_at_stop and on_at_stop[0], "the vest must be vibrating when the control arrives"
        assert not set(virtual.running()) & actuators
        rec = read_journal(tmp_path / "P01" / "journal.jsonl")
        mine = [r for r in rec if r.get("item") == vsc and r["type"] in ("trial", "abort")]
        assert mine[0]["type"] == ("abort" if action == "abort" else "trial")
        if action == "repeat":
            assert [r["status"] for r in mine] == ["repeated", "completed"]
            assert (tmp_path / "P01" / mine[0]["log"]).exists()  # the voided attempt's log is kept
    finally:
        vest.close()


def test_every_flight_of_a_session_shows_the_operator_view(tmp_path: Path) -> None:
    """LiveFlight(view=...) opens a view per flight on its scene, feeds it every frame, closes it after."""
    pytest.importorskip("viser")
    from aerohaptix.view import LiveView

    made: list = []

    def make_view(scene, lay):
        v = LiveView(scene, lay, port=0)
        made.append((scene, v))
        return v

    plan = _plan(3)
    lay = builtin_layout("aerohaptix-32")
    vest = Vest(lay, VirtualTransport(VirtualVest.from_layout(lay)))
    vest.open()
    try:
        flight = LiveFlight(lambda w, s, r: simulated_input(w, s, 1, r.condition), vest=vest, realtime=False,
                            tunnel_length=15.0, scene_config={"n_obstacles": 5, "along_range": (4.0, 12.0)},
                            max_time=30, view=make_view, wait_for_view=False)
        hub = SessionHub()
        t, _ = drive_in_thread(hub)
        run_session(plan, "P01", tmp_path, flight, hub, practice_s=0.5)
        t.join(10)
        assert sum(not v._stop.is_set() for _, v in made) == 1  # the last one is kept up with its summary
        assert made[-1][1].view.summary.startswith("**Flight over**")
        flight.close()
    finally:
        vest.close()
    flights = [r for r in read_journal(tmp_path / "P01" / "journal.jsonl") if r.get("type") in ("trial", "practice")]
    assert len(made) >= len(flights) >= 9
    assert len({id(s) for s, _ in made}) == len(made)  # each flight its own scene
    assert all(v.observed > 0 for _, v in made)
    assert all(v._stop.is_set() for _, v in made)  # closed after its flight


def test_trial_time_leaves_out_the_probe_and_the_pause(tmp_path: Path) -> None:
    """A paced flight held 1.5 s for the probe and 1 s for a pause: duration_s is the flight's, frames / 50 Hz."""
    import threading

    from aerohaptix.study.session import FlightControl, FlightRequest

    flight = LiveFlight(lambda w, s, r: simulated_input(w, s, 1, r.condition), realtime=True, tunnel_length=15.0,
                        scene_config={"n_obstacles": 3, "along_range": (6.0, 12.0)}, max_time=20)
    hub = SessionHub()

    def on_probe(truth):
        time.sleep(1.5)  # the participant thinks
        return {}

    def pauser():  # the experimenter's pause, mid-flight after the probe, from another thread
        while hub.status.get("along", 0) < 7:
            time.sleep(0.01)
        hub.control("pause")
        time.sleep(1.0)
        hub.control("resume")

    req = FlightRequest("trial", "trial-01", 1, "NA", "forward", 5, "gamepad", 4.0, None, tmp_path / "t.parquet")
    threading.Thread(target=pauser, daemon=True).start()
    hub.flight(True)
    out = flight(req, FlightControl(hub, on_probe))
    m = out.metrics
    assert out.status == "completed"
    assert out.probe_s == pytest.approx(1.5, abs=0.3) and out.pause_s == pytest.approx(1.0, abs=0.3)
    assert out.seconds > m["duration_s"] + 2.0  # the wall time holds both
    assert m["duration_s"] == pytest.approx((m["frames"] - 1) / 50.0, abs=0.1)
    assert m["mean_speed_mps"] == pytest.approx(m["distance_m"] / m["duration_s"])
    log = pd.read_parquet(out.log_path)
    assert float(log["t"].diff().max()) < 0.1  # no jump in the log's time at the probe or the pause


def test_the_operator_view_shows_nothing_of_the_scene_during_the_probe(tmp_path: Path) -> None:
    """The view's scene state at the probe of a real flight: every scene node hidden, the HUD says paused; after it
    the scene is back, and the flight ends with the summary kept up."""
    pytest.importorskip("viser")
    from aerohaptix.study.session import FlightControl, FlightRequest
    from aerohaptix.view import LiveView

    made: list = []

    def make_view(scene, lay):
        made.append(LiveView(scene, lay, port=0))
        return made[-1]

    flight = LiveFlight(lambda w, s, r: simulated_input(w, s, 1, r.condition), realtime=False, tunnel_length=15.0,
                        scene_config={"n_obstacles": 5, "along_range": (4.0, 12.0)}, max_time=30, view=make_view,
                        wait_for_view=False)
    seen: dict = {}

    def on_probe(truth):
        v = made[-1].view
        seen.update(blanked=v.blanked, nodes=[h.visible for h in v._scene_nodes()], hud=v.hud.content,
                    n=len(v._scene_nodes()))
        v.show(v.last)  # a frame drawn meanwhile (the draw thread) must not bring the scene back
        seen["after_show"] = [h.visible for h in v._scene_nodes()]
        return {}

    hub = SessionHub()
    hub.flight(True)
    req = FlightRequest("trial", "trial-01", 1, "NA", "forward", 5, "gamepad", 20.0, None, tmp_path / "t.parquet")
    try:
        flight(req, FlightControl(hub, on_probe))
        v = made[-1].view
        assert seen["blanked"] and seen["n"] >= len(v.scene_handles) + 2 and not any(seen["nodes"]) and not any(seen["after_show"])
        assert seen["hud"].startswith("Paused") and "along" not in seen["hud"]
        assert not v.blanked and v.drone.visible is False  # first person: the drone itself stays hidden
        assert all(h.visible for h in v.scene_handles.values()) and v.hud_frame.visible
        assert v.hud.content.startswith("**Flight over**") and "replay" in v.hud.content
    finally:
        flight.close()


def test_a_flight_waits_for_the_view_until_ready_or_go() -> None:
    """wait_start: True once ready; False on the experimenter's go; abort raises; go with nothing waiting is refused."""
    import threading

    from aerohaptix.study.session import FlightStopped

    hub = SessionHub()
    assert not hub.control("go")["ok"]
    hub.flight(True)
    flag = threading.Event()
    threading.Timer(0.2, flag.set).start()
    assert hub.wait_start(flag.is_set, "the operator view") is True and hub.waiting is None
    got: list = []
    th = threading.Thread(target=lambda: got.append(hub.wait_start(lambda: False, "the operator view")))
    th.start()
    while hub.state()["waiting"] != "the operator view":
        time.sleep(0.01)
    assert hub.control("go")["ok"]
    th.join(5)
    assert got == [False]
    threading.Timer(0.2, lambda: hub.control("abort")).start()
    with pytest.raises(FlightStopped):
        hub.wait_start(lambda: False, "the operator view")


def test_the_session_server_serves_a_flights_replay(tmp_path: Path) -> None:
    """The end-of-flight link: /replay/<participant>/<log> is the log's static replay page; nothing else is served."""
    import urllib.error
    import urllib.request

    pytest.importorskip("viser")
    from aerohaptix.study.server import SessionServer
    from aerohaptix.study.session import FlightControl, FlightRequest

    (tmp_path / "P01").mkdir()
    flight = LiveFlight(lambda w, s, r: simulated_input(w, s, 1, r.condition), realtime=False, tunnel_length=15.0,
                        scene_config={"n_obstacles": 3, "along_range": (4.0, 12.0)}, max_time=5)
    hub = SessionHub()
    hub.flight(True)
    req = FlightRequest("trial", "trial-01", 1, "NA", "forward", 5, "gamepad", 20.0, None,
                        tmp_path / "P01" / "trial-01-a1.parquet")
    flight(req, FlightControl(hub, lambda truth: {}))
    with SessionServer(hub, "127.0.0.1", 0) as server:
        server.study_dir = tmp_path
        with urllib.request.urlopen(server.url + "replay/P01/trial-01-a1.parquet", timeout=120) as r:
            page = r.read()
            assert r.headers["Content-Type"].startswith("text/html") and len(page) > 100_000
        assert (tmp_path / "P01" / "trial-01-a1.parquet.replay.html").read_bytes() == page  # kept beside the log
        for bad in ("replay/P01/..%2Fplan.parquet", "replay/P01/nope.parquet", "replay/../etc/passwd"):
            with pytest.raises(urllib.error.HTTPError) as exc:
                urllib.request.urlopen(server.url + bad, timeout=10)
            assert exc.value.code == 404
