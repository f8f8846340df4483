"""``study collect``: the tables ``study analyze`` takes, from the session journals and flight logs.

Reads every ``<study dir>/<participant>/journal.jsonl`` written by
:func:`aerohaptix.study.session.run_session` (real participants and simulated
operators alike: the files are the same) and writes, into the study folder:

* ``trials.csv``: one row per participant x trial, the standing attempt (the
  last one not voided by a repeat): the plan's columns, ``attempt``,
  ``repeats`` (attempts voided before it), ``status``, the metrics
  (recomputed from the flight's Parquet log with :func:`aerohaptix.loop.compute_metrics`
  when it is there, else as journalled; ``duration_s`` is flight time, without the
  probe and the experimenter's pauses), ``completed``, ``frames``, ``pause_s`` and
  ``probe_s`` (wall seconds the flight stood still for them), ``log``, and the probe
  scores ``sa_visual`` / ``sa_haptic``;
* ``answers.csv``: the long-format answers of :mod:`aerohaptix.study.questionnaires`
  (every form's TLX ratings and weights and Likert items, and the two probe
  scores per trial), for ``study analyze --questionnaires``;
* ``sa.csv``: one row per probe of a standing attempt: what was true at the
  pause (obstacles seen, rendered only by the feedback, neither), the sectors
  chosen, the scores and whether they were entered by hand.

An unfinished session is collected as far as it went (``sessions`` says how far).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pandas as pd

from aerohaptix._durable import replacing
from aerohaptix.study.session import SessionError, read_journal, session_state

__all__ = ["collect_study", "write_collected"]

_METRICS = ("distance_m", "duration_s", "collision_events", "collided_frames", "contact_episodes", "collided_s",
            "input_disagreement", "input_disagreement_median", "input_disagreement_bounded", "authority_frames",
            "mean_speed_mps")


def _trial_metrics(folder: Path, rec: dict[str, Any]) -> dict[str, Any]:
    """The metrics of a trial from its log (the goal from the log's scene, else the journal's), else as journalled."""
    from aerohaptix.loop import compute_metrics, read_log

    log = rec.get("log")
    if log and (folder / log).exists():
        flight = read_log(folder / log)
        scene = flight.scene
        goal = float(scene.tunnel.length) if scene is not None else rec.get("goal_m")
        if goal and len(flight.frame):
            m = compute_metrics(flight.frame, goal=float(goal))
            return {k: m[k] for k in _METRICS}
    jm = rec.get("metrics") or {}
    return {k: jm.get(k) for k in _METRICS}


def collect_study(study_dir: str | Path) -> dict[str, pd.DataFrame]:
    """``{"trials", "answers", "sa", "sessions"}`` tables from every journal under ``study_dir``."""
    study_dir = Path(study_dir)
    if not study_dir.is_dir():
        raise FileNotFoundError(f"{study_dir}: no such folder")
    journals = sorted(study_dir.glob("*/journal.jsonl"))
    if not journals:
        raise SessionError(f"{study_dir}: no session journals (<participant>/journal.jsonl) found")
    trials, answers, probes, sessions = [], [], [], []
    for jp in journals:
        records = read_journal(jp)
        if not records or records[0].get("type") != "session":
            raise SessionError(f"{jp}: line 1: expected the session record")
        label = str(records[0]["participant"])
        st = session_state(records)
        standing = set(st.finished)
        voided: dict[str, int] = {}
        for r in records:
            if (r["type"] == "trial" and r.get("status") == "repeated") or r["type"] == "repeat":
                voided[r["item"]] = voided.get(r["item"], 0) + 1
        probe_of = {(r["item"], r["attempt"]): r for r in records if r["type"] == "probe"}
        n_trials = 0
        for r in records:
            key = (r.get("item"), r.get("attempt"))
            if r["type"] == "trial" and r.get("status") != "repeated" and key in standing:
                n_trials += 1
                pr = probe_of.get(key)
                score = (pr or {}).get("score") or {}
                row = {"participant": label, "condition": r["condition"], "direction": r["direction"],
                       "block": r.get("block"), "position": r.get("position"), "index": r.get("index"),
                       "map": r.get("map"), "map_seed": r.get("map_seed"), "probe_along_m": r.get("probe_along_m"),
                       "item": r["item"], "attempt": r["attempt"], "repeats": voided.get(r["item"], 0),
                       "status": r.get("status"), **_trial_metrics(jp.parent, r),
                       "completed": r.get("status") == "completed", "frames": r.get("frames"),
                       "pause_s": r.get("pause_s", 0.0), "probe_s": r.get("probe_s", 0.0), "log": r.get("log"),
                       "sa_visual": score.get("sa_visual"), "sa_haptic": score.get("sa_haptic")}
                trials.append(row)
                if pr is not None:
                    for it in ("sa_visual", "sa_haptic"):
                        answers.append({"participant": label, "condition": r["condition"], "direction": r["direction"],
                                        "item": it, "value": int(score[it])})
                    obs = pr["truth"]["obstacles"]
                    probes.append({
                        "participant": label, "condition": r["condition"], "direction": r["direction"],
                        "item": r["item"], "attempt": r["attempt"], "t": pr["truth"]["t"],
                        "along": pr["truth"]["along"],
                        "truth_visual": sum(o["category"] == "visual" for o in obs),
                        "truth_haptic": sum(o["category"] == "haptic" for o in obs),
                        "truth_unperceived": sum(o["category"] == "unperceived" for o in obs),
                        "sectors": " ".join(pr["answer"].get("sectors", [])),
                        "manual": bool(score.get("manual", False)),
                        "sa_visual": score["sa_visual"], "sa_haptic": score["sa_haptic"],
                        "false_reports": score.get("false_reports"), "missed_visual": score.get("missed_visual"),
                        "missed_haptic": score.get("missed_haptic"), "note": pr["answer"].get("note", ""),
                    })
            elif r["type"] == "form" and key in standing:
                for a in r["rows"]:
                    answers.append({"participant": label, "condition": r["condition"], "direction": "",
                                    "item": a["item"], "value": int(a["value"])})
        sessions.append({"participant": label, "journal": str(jp), "complete": st.complete,
                         "items_done": len(st.done), "trials": n_trials})
    return {
        "trials": pd.DataFrame(trials),
        "answers": pd.DataFrame(answers, columns=["participant", "condition", "direction", "item", "value"]),
        "sa": pd.DataFrame(probes),
        "sessions": pd.DataFrame(sessions),
    }


def write_collected(tables: dict[str, pd.DataFrame], out: str | Path) -> dict[str, Path]:
    """Write ``trials.csv``, ``answers.csv`` and ``sa.csv`` into ``out``; returns the paths."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {}
    for name in ("trials", "answers", "sa"):
        p = out / f"{name}.csv"
        with replacing(p) as tmp:
            tables[name].to_csv(tmp, index=False)
        paths[name] = p
    return paths
