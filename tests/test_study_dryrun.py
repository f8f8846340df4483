"""`study run --dry-run` end to end: design -n 2, both participants piloted by the simulated participant over
HTTP, collect and analyze; every trial's duration_s is its flight time, every probe is scored against the truth,
no undefined effect has an F or a p.  The full-length chain is slow; a short-tunnel one runs by default.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from typer.testing import CliRunner

from aerohaptix.cli import app
from aerohaptix.study.dryrun import probe_answer
from aerohaptix.study.probe import ProbeTruth, TruthObstacle, score_probe
from aerohaptix.study.session import read_journal

runner = CliRunner()


def _ok(args: list[str]) -> str:
    res = runner.invoke(app, args)
    assert res.exit_code == 0, res.output
    return res.output


def _chain(tmp_path: Path, extra: list[str]) -> dict:
    plan = tmp_path / "plan.json"
    _ok(["study", "design", "-n", "2", "--out", str(plan)])
    for p in ("1", "2"):
        out = _ok(["study", "run", str(plan), "--participant", p, "--dry-run", "--http-port", "0", *extra])
        assert f"session of P0{p} complete (16 items now" in out
    out = _ok(["study", "collect", str(tmp_path)])
    # every trial that reached its probe distance was probed (a simulated operator may time out short of it)
    probed = sum(r["probed"] for p in ("P01", "P02") for r in read_journal(tmp_path / p / "journal.jsonl")
                 if r["type"] == "trial")
    assert "2 sessions (2 complete), 18 trials" in out and f"{probed} probes" in out and probed >= 16
    analysis = _ok(["study", "analyze", str(tmp_path / "trials.csv"), "--questionnaires",
                    str(tmp_path / "answers.csv"), "--out", str(tmp_path / "analysis")])
    return {"trials": pd.read_csv(tmp_path / "trials.csv", keep_default_na=False),
            "sa": pd.read_csv(tmp_path / "sa.csv", keep_default_na=False),
            "answers": pd.read_csv(tmp_path / "answers.csv", keep_default_na=False), "analysis": analysis}


def _check(tmp_path: Path, got: dict) -> None:
    t = got["trials"]
    assert len(t) == 18 and set(t["condition"]) == {"NA", "FSC", "VSC"}
    # every trial's duration_s is its flight time: frames / 50 Hz within 0.1 s; the speed from it
    assert (np.abs(t["duration_s"] - t["frames"] / 50.0) <= 0.1).all(), t[["duration_s", "frames"]]
    assert np.allclose(t["mean_speed_mps"], t["distance_m"] / t["duration_s"])
    assert (t["probe_s"] >= 0).all() and (t["pause_s"] == 0).all()
    # every probe answered on the page and scored against the truth at the pause
    sa = got["sa"]
    assert (t["status"] == "completed").sum() <= len(sa) and set(sa["item"] + sa["participant"]) <= set(
        t["item"] + t["participant"])
    assert not sa["manual"].any() and (sa["note"] == "dry run").all()
    for p in ("P01", "P02"):
        for r in (r for r in read_journal(tmp_path / p / "journal.jsonl") if r["type"] == "probe"):
            truth = ProbeTruth.from_dict(r["truth"])
            assert r["score"] == score_probe(truth, r["answer"]["sectors"]).to_dict()
    chosen = sa["sectors"].map(lambda s: len(s.split()))
    assert (chosen == sa["sa_visual"] + sa["sa_haptic"] + sa["false_reports"]).all()
    assert sa["sa_visual"].sum() > 0
    # forms: 16 answers per condition per participant, the probe scores per trial
    a = got["answers"]
    assert len(a) == 2 * 3 * 16 + 2 * len(sa)
    # no undefined effect has an F or a p, in the tables and in the summary
    text = got["analysis"] + (tmp_path / "analysis" / "summary.md").read_text()
    assert "inf" not in re.sub(r"info|inflat", "", text)
    for line in text.splitlines():
        if "undefined (no variance)" in line:
            assert "= " not in line.split("undefined")[0] and "p " not in line.split("undefined")[1], line
    json.loads((tmp_path / "P01" / "journal.jsonl").read_text().splitlines()[0])


def test_a_short_dry_run_chain(tmp_path: Path) -> None:
    """Short tunnels (--quick) and 1 s practice: the same chain in well under a minute."""
    got = _chain(tmp_path, ["--quick", "--practice-s", "1"])
    _check(tmp_path, got)


@pytest.mark.slow
def test_the_dry_run_chain_as_the_issue_runs_it(tmp_path: Path) -> None:
    """Exactly: study design -n 2; study run PLAN --participant 1 --dry-run (and 2); collect; analyze."""
    got = _chain(tmp_path, [])
    _check(tmp_path, got)
    prac = [r for r in read_journal(tmp_path / "P01" / "journal.jsonl") if r["type"] == "practice"]
    assert len(prac) == 3 and all(r["frames"] == 300 * 50 for r in prac)  # the plan's 300 s of practice


def test_the_simulated_participant_errs_at_its_rate() -> None:
    """Error rate 0: exactly the perceivable sectors; 1: exactly the others; 0.2: about a fifth of sectors wrong."""
    truth = ProbeTruth(1.0, 10.0, (10.0, 0.0, 0.0), 0.0, "VSC", 10.0, (
        TruthObstacle(0, "a", "front", 4.0, True, False), TruthObstacle(1, "b", "right", 1.0, False, True),
        TruthObstacle(2, "c", "back", 2.0, False, False)))
    rng = np.random.default_rng(0)
    assert probe_answer(truth, rng, 0.0) == ["front", "right"]
    assert set(probe_answer(truth, rng, 1.0)) == {"front-left", "left", "back-left", "back", "back-right",
                                                  "front-right", "above", "below"}
    wrong = [len({"front", "right"} ^ set(probe_answer(truth, rng, 0.2))) for _ in range(2000)]
    assert np.mean(wrong) / 10 == pytest.approx(0.2, abs=0.02)


def test_dry_run_refuses_a_real_device_and_a_bad_rate(tmp_path: Path) -> None:
    plan = tmp_path / "plan.json"
    _ok(["study", "design", "-n", "2", "--out", str(plan)])
    res = runner.invoke(app, ["study", "run", str(plan), "--participant", "1", "--dry-run", "--input", "gamepad"])
    assert res.exit_code == 2 and "--input simulated" in res.output
    res = runner.invoke(app, ["study", "run", str(plan), "--participant", "1", "--dry-run", "--probe-error-rate", "2"])
    assert res.exit_code == 2 and "--probe-error-rate" in res.output


def test_a_missing_falcon_names_the_option_that_replaces_it(tmp_path: Path) -> None:
    import socket

    plan = tmp_path / "plan.json"
    _ok(["study", "design", "-n", "2", "--out", str(plan)])
    with socket.socket() as s:  # a port nobody listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    res = runner.invoke(app, ["study", "run", str(plan), "--participant", "1", "--http-port", "0", "--input", "falcon",
                              "--falcon-port", str(port), "--no-view"])
    assert res.exit_code == 2 and "Connection refused" in res.output and "--input simulated" in res.output
