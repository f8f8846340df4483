"""The questionnaires given after each condition, their tidy file format, scoring and analysis.

* NASA-TLX (Hart & Staveland 1988): six subscales rated 0 to 100 in steps of 5;
  raw TLX is their mean; the weighted TLX uses the 15 pairwise-comparison tallies
  (weights 0..5 summing to 15): sum(weight x rating) / 15.
* Sense of control: four 7-point Likert questions (1..7), texts verbatim from the
  paper (adapted there from Zhang et al. 2021).
* Situational awareness probe: counts of reported obstacles, visual (visible at
  the pause) or haptic (perceived through the feedback), one per trial (so with a
  direction); ``study run`` scores them automatically (:mod:`aerohaptix.study.probe`),
  hand-entered counts are accepted the same way.

Long format, one answer per row (CSV or Parquet)::

    participant,condition,direction,item,value
    1,FSC,,tlx_mental,55
    1,FSC,,control_q3,5
    1,FSC,right,sa_haptic,2

``direction`` is empty except for the ``sa_*`` items.  Errors name the file,
the row (the CSV line number) and the field.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from aerohaptix.study.design import CONDITIONS, DIRECTIONS

if TYPE_CHECKING:
    from aerohaptix.study.stats import FriedmanResult, MetricAnalysis

__all__ = [
    "COLUMNS",
    "ITEMS",
    "LIKERT_QUESTIONS",
    "SA_ITEMS",
    "TLX_QUESTIONS",
    "TLX_SUBSCALES",
    "ItemAnalysis",
    "QuestionnaireError",
    "analyze_questionnaires",
    "analyze_sa",
    "load_responses",
    "raw_tlx",
    "tlx_scores",
    "validate_responses",
    "weighted_tlx",
]

TLX_SUBSCALES: tuple[str, ...] = ("mental", "physical", "temporal", "performance", "effort", "frustration")
#: the NASA-TLX rating-scale questions (NASA Task Load Index form)
TLX_QUESTIONS: dict[str, str] = {
    "mental": "Mental Demand: How mentally demanding was the task?",
    "physical": "Physical Demand: How physically demanding was the task?",
    "temporal": "Temporal Demand: How hurried or rushed was the pace of the task?",
    "performance": "Performance: How successful were you in accomplishing what you were asked to do?",
    "effort": "Effort: How hard did you have to work to accomplish your level of performance?",
    "frustration": "Frustration: How insecure, discouraged, irritated, stressed, and annoyed were you?",
}
#: the paper's four 7-point Likert questions, verbatim
LIKERT_QUESTIONS: dict[str, str] = {
    "control_q1": "How easy was it to control drone with this input device?",
    "control_q2": "How much control did you feel you had over the drone?",
    "control_q3": "How well did the drone's motion match your intention?",
    "control_q4": "If you felt haptic feedback, how much did the feedback help you navigate the robot?",
}
SA_ITEMS: dict[str, str] = {
    "sa_visual": "Obstacles (sectors) reported at the probe that were visible at the pause (count)",
    "sa_haptic": "Obstacles (sectors) reported at the probe that only the haptic feedback rendered (count)",
}
#: every item name -> (kind, low, high, step)
ITEMS: dict[str, tuple[str, int, int, int]] = {
    **{f"tlx_{s}": ("tlx", 0, 100, 5) for s in TLX_SUBSCALES},
    **{f"tlx_weight_{s}": ("tlx_weight", 0, 5, 1) for s in TLX_SUBSCALES},
    **{k: ("likert", 1, 7, 1) for k in LIKERT_QUESTIONS},
    **{k: ("sa", 0, 1000, 1) for k in SA_ITEMS},
}
COLUMNS: tuple[str, ...] = ("participant", "condition", "direction", "item", "value")


class QuestionnaireError(ValueError):
    """A bad questionnaire answer or file; the message names the file, row and field."""


def _is_blank(x: object) -> bool:
    return x is None or (isinstance(x, float) and np.isnan(x)) or (isinstance(x, str) and x.strip() == "")


def validate_responses(
    data: pd.DataFrame,
    *,
    source: str = "<responses>",
    conditions: Sequence[str] = CONDITIONS,
    directions: Sequence[str] = DIRECTIONS,
    row_offset: int = 2,
) -> pd.DataFrame:
    """Check a long-format answer table and return it cleaned (strings, integer values, empty directions as "").

    Row numbers in errors are ``index + row_offset`` (2: the CSV line, after the header).
    """
    for col in ("participant", "condition", "item", "value"):
        if col not in data.columns:
            raise QuestionnaireError(f"{source}: column {col!r}: missing (columns: {', '.join(map(str, data.columns))})")
    d = data.reset_index(drop=True).copy()
    if "direction" not in d.columns:
        d["direction"] = ""
    out_values = []
    seen: dict[tuple, int] = {}
    for i, r in enumerate(d.itertuples(index=False)):
        row = f"{source}: row {i + row_offset}"
        part, cond, item, value = r.participant, r.condition, r.item, r.value
        dirn = "" if _is_blank(r.direction) else str(r.direction)
        if _is_blank(part):
            raise QuestionnaireError(f"{row}: field 'participant': missing")
        if _is_blank(cond) or str(cond) not in conditions:
            raise QuestionnaireError(f"{row}: field 'condition': expected one of {list(conditions)}, got {cond!r}")
        if _is_blank(item) or str(item) not in ITEMS:
            raise QuestionnaireError(f"{row}: field 'item': unknown item {item!r} (known: {', '.join(ITEMS)})")
        kind, lo, hi, step = ITEMS[str(item)]
        if kind == "sa":
            if dirn not in directions:
                raise QuestionnaireError(f"{row}: field 'direction': item {item} needs one of {list(directions)}, got {dirn!r}")
        elif dirn:
            raise QuestionnaireError(f"{row}: field 'direction': item {item} is asked once per condition, expected it empty, got {dirn!r}")
        try:
            v = float(value)
        except (TypeError, ValueError, OverflowError):  # OverflowError: an integer beyond any float
            v = np.nan
        if not np.isfinite(v) or v != round(v) or not (lo <= v <= hi) or (round(v) - lo) % step:
            what = {"tlx": "0..100 in steps of 5", "tlx_weight": "an integer 0..5", "likert": "an integer 1..7",
                    "sa": "a count >= 0"}[kind]
            raise QuestionnaireError(f"{row}: field 'value': {item} expects {what}, got {value!r}")
        key = (str(part), str(cond), dirn, str(item))
        if key in seen:
            raise QuestionnaireError(f"{row}: field 'item': {item} answered twice by participant {part} in {cond}"
                                     + (f" {dirn}" if dirn else "") + f" (first at row {seen[key]})")
        seen[key] = i + row_offset
        out_values.append(int(round(v)))
    d["participant"] = d["participant"].astype(str)
    d["condition"] = d["condition"].astype(str)
    d["item"] = d["item"].astype(str)
    d["direction"] = ["" if _is_blank(x) else str(x) for x in d["direction"]]
    d["value"] = pd.Series(out_values, dtype="int64")
    # TLX weights: all six or none, summing to 15 (the 15 pairwise comparisons)
    w = d[d["item"].str.startswith("tlx_weight_")]
    for (p, c), g in w.groupby(["participant", "condition"], sort=False):
        if len(g) != 6 or int(g["value"].sum()) != 15:
            raise QuestionnaireError(
                f"{source}: row {int(g.index[0]) + row_offset}: field 'value': TLX weights of participant {p} "
                f"in {c} must be all six and sum to 15, got {len(g)} summing to {int(g['value'].sum())}")
    return d[list(COLUMNS)]


def load_responses(path: str | Path, **kwargs) -> pd.DataFrame:
    """Read and validate a long-format answers file (CSV, or Parquet by suffix); ``NA`` stays a condition."""
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such file")
    try:
        if path.suffix.lower() == ".parquet":
            d = pd.read_parquet(path)
        else:
            _check_rectangular(path)
            d = pd.read_csv(path, keep_default_na=False, dtype=str, index_col=False)
    except (ValueError, OSError) as exc:
        if isinstance(exc, QuestionnaireError):
            raise
        raise QuestionnaireError(f"{path}: cannot read as a table ({exc})") from None
    if d.empty:
        raise QuestionnaireError(f"{path}: no answers (only a header)" if len(d.columns) else f"{path}: empty file")
    return validate_responses(d, source=str(path), **kwargs)


def _check_rectangular(path: Path) -> None:
    """Every CSV row has the header's number of fields (pandas would shift a longer row into its index)."""
    import csv

    with open(path, newline="", encoding="utf-8") as fh:
        rows = csv.reader(fh)
        header = next(rows, None)
        if header is None:
            return
        for line, row in enumerate(rows, start=2):
            if row and len(row) != len(header):
                raise QuestionnaireError(f"{path}: row {line}: {len(row)} fields, the header has {len(header)}")


def raw_tlx(ratings: Sequence[float]) -> float:
    """Raw TLX: the mean of the six subscale ratings (0..100)."""
    r = np.asarray(ratings, dtype=float)
    if r.shape != (6,):
        raise QuestionnaireError(f"ratings: expected 6 subscale ratings, got {r.shape}")
    return float(r.mean())


def weighted_tlx(ratings: Sequence[float], weights: Sequence[int]) -> float:
    """Weighted TLX: sum(weight x rating) / 15, the weights being the pairwise-comparison tallies (sum 15)."""
    r, w = np.asarray(ratings, dtype=float), np.asarray(weights, dtype=float)
    if r.shape != (6,) or w.shape != (6,):
        raise QuestionnaireError(f"ratings, weights: expected 6 each, got {r.shape} and {w.shape}")
    if w.sum() != 15 or (w < 0).any():
        raise QuestionnaireError(f"weights: expected 6 tallies >= 0 summing to 15, got {w.tolist()}")
    return float((r * w).sum() / 15.0)


def tlx_scores(responses: pd.DataFrame) -> pd.DataFrame:
    """One row per participant x condition with the six ratings, ``raw_tlx`` and (when weights were given) ``weighted_tlx``."""
    d = responses[responses["item"].isin([f"tlx_{s}" for s in TLX_SUBSCALES]
                                         + [f"tlx_weight_{s}" for s in TLX_SUBSCALES])]
    wide = d.pivot_table(index=["participant", "condition"], columns="item", values="value", aggfunc="first")
    rating_cols = [f"tlx_{s}" for s in TLX_SUBSCALES]
    missing = [c for c in rating_cols if c not in wide.columns]
    if missing:
        raise QuestionnaireError(f"responses: no answers for {', '.join(missing)}")
    out = wide[rating_cols].copy()
    out["raw_tlx"] = out[rating_cols].mean(axis=1, skipna=False)
    wcols = [f"tlx_weight_{s}" for s in TLX_SUBSCALES]
    if all(c in wide.columns for c in wcols):
        out["weighted_tlx"] = (wide[rating_cols].to_numpy() * wide[wcols].to_numpy()).sum(axis=1) / 15.0
    return out.reset_index()


@dataclass
class ItemAnalysis:
    """Friedman test of one item over the conditions, and its Wilcoxon post-hoc tests (when significant)."""

    item: str
    friedman: FriedmanResult
    posthoc: pd.DataFrame

    def text(self) -> str:
        lines = [f"{self.item}: {self.friedman.text()} (n = {self.friedman.n})"]
        for _, r in self.posthoc.iterrows():
            if r["p_adj"] < 0.05:
                rel = ">" if r["median_a"] > r["median_b"] else "<" if r["median_a"] < r["median_b"] else "vs"
                lines.append(f"  Wilcoxon: {r['a']} {rel} {r['b']} (z = {r['z']:.3f}, p_adj = {r['p_adj']:.3f})")
        return "\n".join(lines)


def analyze_questionnaires(
    responses: pd.DataFrame, *, adjust: str = "bonferroni", alpha: float = 0.05, always_posthoc: bool = False
) -> dict[str, ItemAnalysis]:
    """Friedman over the conditions for each TLX subscale, raw TLX and Likert question; Wilcoxon post-hoc when p < alpha.

    Participants who did not answer an item in every condition are left out of that item.
    """
    from aerohaptix.study.stats import friedman, wilcoxon_pairwise

    if adjust not in ("bonferroni", "none"):  # checked here too: the post-hoc tests may never run
        raise QuestionnaireError(f"adjust: expected 'bonferroni' or 'none', got {adjust!r}")
    out: dict[str, ItemAnalysis] = {}
    tables = []
    tlx = responses[responses["item"].str.startswith("tlx_")]
    if len(tlx):
        scores = tlx_scores(responses)
        for col in [f"tlx_{s}" for s in TLX_SUBSCALES] + ["raw_tlx"] + (["weighted_tlx"] if "weighted_tlx" in scores else []):
            tables.append((col, scores[["participant", "condition", col]].rename(columns={col: "value"})))
    for q in LIKERT_QUESTIONS:
        sub = responses[responses["item"] == q]
        if len(sub):
            tables.append((q, sub[["participant", "condition", "value"]]))
    for name, t in tables:
        if t["condition"].nunique() < 3:
            continue
        fr = friedman(t, "value", "condition", "participant")
        ph = (wilcoxon_pairwise(t, "value", "condition", "participant", adjust=adjust)
              if always_posthoc or fr.p < alpha else pd.DataFrame())
        out[name] = ItemAnalysis(name, fr, ph)
    return out


def analyze_sa(
    responses: pd.DataFrame,
    item: str = "sa_haptic",
    *,
    conditions: Sequence[str] = ("FSC", "VSC"),
    correction: str = "auto",
) -> MetricAnalysis:
    """The paper's situational-awareness analysis: RM-ANOVA of the probe counts, haptic condition x direction.

    Only the haptic conditions (FSC, VSC: F(1,11) in the paper) are compared, as
    no obstacle can be perceived through haptic feedback under NA.
    """
    from aerohaptix.study.stats import MetricAnalysis, posthoc, rm_anova

    if item not in SA_ITEMS:
        raise QuestionnaireError(f"item: expected one of {list(SA_ITEMS)}, got {item!r}")
    d = responses[(responses["item"] == item) & responses["condition"].isin(conditions)]
    if d.empty:
        raise QuestionnaireError(f"responses: no {item} answers in {list(conditions)}")
    d = d[["participant", "condition", "direction", "value"]].rename(columns={"value": item})
    aov = rm_anova(d, item, ("condition", "direction"), "participant", correction=correction)
    return MetricAnalysis(item, aov, posthoc(d, item, aov))
