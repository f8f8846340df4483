"""kill -9 in the middle of a trial, a probe and a form, then --resume: nothing finished lost, nothing twice.

Runs ``aerohaptix study run`` as a subprocess over the simulator with a simulated
operator and answers its page over HTTP (tests/study_driver.py), like a browser.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from aerohaptix.study.design import make_plan, save_plan
from aerohaptix.study.session import read_journal, session_items
from study_driver import HttpClient, drive

CLI = [sys.executable, "-c", "from aerohaptix.cli import main; main()"]


def _start(tmp: Path, *extra: str) -> tuple[subprocess.Popen, HttpClient]:
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1] / "src"))
    proc = subprocess.Popen([*CLI, "study", "run", str(tmp / "plan.json"), "--participant", "P01",
                             "--input", "simulated", "--quick", "--practice-s", "0.3", "--http-port", "0",
                             "--linger", "0.5", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    deadline = time.monotonic() + 60
    line = ""
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        m = re.search(r"session page: (http://\S+/)", line)
        if m:
            return proc, HttpClient(m.group(1))
        if proc.poll() is not None:
            break
    proc.kill()
    raise AssertionError(f"no session page: {line} {proc.stderr.read()}")


def _kill9(proc: subprocess.Popen) -> None:
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(10)
    assert proc.returncode == -signal.SIGKILL


def test_kill_in_a_trial_a_probe_and_a_form_then_resume(tmp_path: Path) -> None:
    # probes at 25-35 m of 50 (7.5-10.5 m of the quick 15 m tunnel): the calibrated simulated
    # operator cruises at about 4 m/s, so the kill in the air lands well before the probe
    plan = make_plan(1, seed=2, probe_range=(25, 35))
    save_plan(plan, tmp_path / "plan.json")
    journal = tmp_path / "P01" / "journal.jsonl"

    # 1. paced flights: kill -9 while trial-01 is in the air
    proc, page = _start(tmp_path)
    drive(page, until=lambda st: st["page"]["kind"] == "flight" and st["page"].get("item") == "trial-01"
          and st["status"].get("along", 0) > 1.0)
    _kill9(proc)
    rec = read_journal(journal)
    assert [r["type"] for r in rec] == ["session", "instructions", "start", "practice", "start"]

    # 2. resume: trial-01 is flown again (attempt 2); kill -9 at its probe
    proc, page = _start(tmp_path, "--resume", "--fast")
    drive(page, until=lambda st: st["page"]["kind"] == "probe")
    _kill9(proc)
    rec = read_journal(journal)
    assert [(r["type"], r.get("item"), r.get("attempt")) for r in rec[-1:]] == [("start", "trial-01", 2)]
    assert not [r for r in rec if r["type"] in ("trial", "probe")]

    # 3. resume: answer the probes, kill -9 while the first form is open
    proc, page = _start(tmp_path, "--resume", "--fast")
    drive(page, until=lambda st: st["page"]["kind"] == "form")
    _kill9(proc)
    rec = read_journal(journal)
    assert [r["item"] for r in rec if r["type"] == "trial"] == ["trial-01", "trial-02", "trial-03"]
    assert [r["attempt"] for r in rec if r["type"] == "trial"] == [3, 1, 1]
    assert not [r for r in rec if r["type"] == "form"]
    kept = journal.read_bytes()

    # 4. resume to the end
    proc, page = _start(tmp_path, "--resume", "--fast")
    pages = drive(page)
    assert pages[0]["kind"] == "form" and pages[-1]["kind"] == "done"
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    assert "complete" in out
    assert journal.read_bytes().startswith(kept)  # nothing recorded before was rewritten
    rec = read_journal(journal)
    finished = [r["item"] for r in rec if r["type"] in ("instructions", "practice", "trial", "form")]
    assert finished == [i.id for i in session_items(plan, 1)]  # every item once, in the plan's order
    probes = [(r["item"], r["attempt"]) for r in rec if r["type"] == "probe"]
    trials = [(r["item"], r["attempt"]) for r in rec if r["type"] == "trial"]
    assert set(trials) <= set(probes) and len(probes) == len(set(probes))
    assert rec[-1]["type"] == "done"


def test_run_refuses_bad_input(tmp_path: Path) -> None:
    save_plan(make_plan(1, seed=2), tmp_path / "plan.json")
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1] / "src"))
    for args, msg in ((["--participant", "P09"], "not in the plan"),
                      (["--participant", "P01", "--host", "0.0.0.0"], "not loopback"),
                      (["--participant", "P01", "--fast"], "--fast"),
                      (["--participant", "P01", "--input", "joystick"], "--input")):
        r = subprocess.run([*CLI, "study", "run", str(tmp_path / "plan.json"), *args], capture_output=True,
                           text=True, env=env, timeout=60)
        assert r.returncode == 2, (args, r.stderr)
        assert msg in r.stderr and "Traceback" not in r.stderr
        assert len(r.stderr.strip().splitlines()) == 1


pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="kill -9 is POSIX")
