"""The simulated study beside the paper: calibration target and validation outcomes, per model.

Usage (from the repository root; the trials files are those ``aerohaptix study simulate
--seeds N`` wrote, one per seed)::

    python scripts/validate_sim.py --model "default=sim/default_*.parquet" --model "paper=sim/paper_*.parquet"

Prints one markdown table: each outcome the paper reports, the paper's value, and per
model its value over the seeds (median and range of the per-seed figure, or "k of n seeds").
The operator model was calibrated on one outcome only, the task time (about 1 minute per
condition of three tunnels, paper's Discussion); every other row is a validation outcome
that was not used to set any parameter (docs/study.md, "Calibration and validation").
"""

from __future__ import annotations

import argparse
import glob
import math
import sys
from pathlib import Path

import numpy as np
import pandas as pd

PAPER = {  # the paper's reported outcomes (Results and Discussion)
    "time": "about 1 min per condition (3 tunnels)",
    "dir_dis": "n.s. (F(1.254,13.789) = 0.628, p = .476)",
    "cond_dis": "significant (F(2,22) = 4.798, p < .05); VSC < NA (p < .01)",
    "fscr_max": "FSC-R the longest",
    "fscr_pairs": "FSC-R > FSC-FWD, FSC-UP, NA-R (p < .01), VSC-R (p < .05)",
    "dir_ratio": "about 3 (\"three times more collisions\")",
    "cond_coll": "NA > FSC and NA > VSC (p < .05)",
}


def _per_seed(trials: pd.DataFrame, alpha: float = 0.05) -> dict[str, float]:
    from aerohaptix.study.stats import pairwise_main, pairwise_simple, rm_anova

    out: dict[str, float] = {}
    t = trials.groupby(["participant", "condition"])["duration_s"].sum()
    out["time"] = float(t.mean())
    for dv in ("input_disagreement", "input_disagreement_bounded"):
        a = rm_anova(trials, dv)
        out[f"dir_p:{dv}"] = a.effect("direction").p
        out[f"cond_p:{dv}"] = a.effect("condition").p
        pw = pairwise_main(trials, dv, "condition")
        r = pw[((pw.a == "VSC") & (pw.b == "NA")) | ((pw.a == "NA") & (pw.b == "VSC"))].iloc[0]
        diff = r.mean_a - r.mean_b if r.a == "VSC" else r.mean_b - r.mean_a
        out[f"vsc_lt_na:{dv}"] = float(out[f"cond_p:{dv}"] < alpha and r.p_bonf < alpha and diff < 0)
    cells = trials.groupby(["condition", "direction"])["distance_m"].mean()
    out["fscr_max"] = float(cells.idxmax() == ("FSC", "right"))
    out["fscr_ratio"] = float(cells[("FSC", "right")] / cells.drop(("FSC", "right")).mean())
    sig = 0
    by_dir = pairwise_simple(trials, "distance_m", "condition", "direction")
    by_cond = pairwise_simple(trials, "distance_m", "direction", "condition")
    for tab, at, other in ((by_cond, "FSC", "forward"), (by_cond, "FSC", "upward"),
                           (by_dir, "right", "NA"), (by_dir, "right", "VSC")):
        first = "right" if tab is by_cond else "FSC"
        r = tab[(tab["at"] == at) & (((tab.a == first) & (tab.b == other)) | ((tab.a == other) & (tab.b == first)))]
        r = r.iloc[0]
        diff = r.mean_a - r.mean_b if r.a == first else r.mean_b - r.mean_a
        sig += int(r.p_bonf < alpha and diff > 0)
    out["fscr_pairs"] = float(sig)
    for dv in ("collision_events", "contact_episodes"):
        m = trials.groupby("direction")[dv].mean()
        out[f"dir_ratio:{dv}"] = float(0.5 * (m["right"] + m["upward"]) / m["forward"]) if m["forward"] > 0 else math.inf
        pw = pairwise_main(trials, dv, "condition")
        a = rm_anova(trials, dv)
        ok = 0
        for other in ("FSC", "VSC"):
            r = pw[((pw.a == "NA") & (pw.b == other)) | ((pw.a == other) & (pw.b == "NA"))].iloc[0]
            diff = r.mean_a - r.mean_b if r.a == "NA" else r.mean_b - r.mean_a
            ok += int(a.effect("condition").p < alpha and r.p_bonf < alpha and diff > 0)
        out[f"cond_coll:{dv}"] = float(ok)
    out["authority_frames_upward"] = float(trials.loc[trials.direction == "upward", "authority_frames"].sum())
    out["completed"] = float(trials["completed"].mean())
    return out


def _range(v: list[float], fmt: str = "{:.2f}") -> str:
    v = [x for x in v if np.isfinite(x)]
    if not v:
        return "-"
    return f"{fmt.format(np.median(v))} ({fmt.format(min(v))} to {fmt.format(max(v))})"


def _count(v: list[float], what: str = "") -> str:
    return f"{int(sum(v))} of {len(v)} seeds{what}"


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", action="append", required=True, help="NAME=GLOB of per-seed trials files")
    args = ap.parse_args(argv)
    from aerohaptix.study.simulate import load_trials

    res: dict[str, list[dict[str, float]]] = {}
    for spec in args.model:
        name, _, pattern = spec.partition("=")
        files = sorted(glob.glob(pattern))
        if not files:
            print(f"error: --model {spec}: no files match {pattern!r}", file=sys.stderr)
            return 2
        res[name] = [_per_seed(load_trials(Path(f))) for f in files]
    names = list(res)
    rows = [
        ("task time per condition, s (calibration target)", "time", PAPER["time"], lambda v: _range(v, "{:.1f}")),
        ("direction effect on disagreement, authors' mean: p", "dir_p:input_disagreement", PAPER["dir_dis"],
         lambda v: _range(v, "{:.3f}") + f"; n.s. in {sum(x >= 0.05 for x in v)} of {len(v)}"),
        ("direction effect on disagreement, bounded (primary): p", "dir_p:input_disagreement_bounded",
         PAPER["dir_dis"], lambda v: _range(v, "{:.3f}") + f"; n.s. in {sum(x >= 0.05 for x in v)} of {len(v)}"),
        ("VSC < NA on disagreement, authors' mean", "vsc_lt_na:input_disagreement", PAPER["cond_dis"], _count),
        ("VSC < NA on disagreement, bounded (primary)", "vsc_lt_na:input_disagreement_bounded", PAPER["cond_dis"],
         _count),
        ("FSC-R the longest distance of the 9 cells", "fscr_max", PAPER["fscr_max"], _count),
        ("FSC-R distance / mean of the other cells", "fscr_ratio", "-", _range),
        ("FSC-R's 4 reported distance comparisons significant (of 4)", "fscr_pairs", PAPER["fscr_pairs"],
         lambda v: _range(v, "{:.0f}")),
        ("collisions (R + UP) / 2 / FWD, authors' events", "dir_ratio:collision_events", PAPER["dir_ratio"], _range),
        ("collisions (R + UP) / 2 / FWD, contact episodes", "dir_ratio:contact_episodes", PAPER["dir_ratio"], _range),
        ("NA > FSC and NA > VSC on events (of 2 significant)", "cond_coll:collision_events", PAPER["cond_coll"],
         lambda v: _range(v, "{:.0f}")),
        ("NA > FSC and NA > VSC on episodes (of 2 significant)", "cond_coll:contact_episodes", PAPER["cond_coll"],
         lambda v: _range(v, "{:.0f}")),
        ("upward frames beyond the vehicle's authority (all trials)", "authority_frames_upward", "-",
         lambda v: f"{int(sum(v))} in {len(v)} seeds"),
        ("trials completed", "completed", "all (not reported otherwise)", _range),
    ]
    print("| outcome | paper | " + " | ".join(f"model, `{n}` preset" for n in names) + " |")
    print("|---|---|" + "---|" * len(names))
    for label, key, paper, fmt in rows:
        print(f"| {label} | {paper} | " + " | ".join(fmt([r[key] for r in res[n]]) for n in names) + " |")
    print(f"\n{', '.join(f'{n}: {len(res[n])} seeds' for n in names)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
