"""The forms filled in after each condition: NASA-TLX (ratings and the 15 pairwise comparisons) and the Likert items.

:func:`form_spec` is what the browser page draws (questions, scales, the pairs);
:func:`form_rows` turns a submitted answer into the long-format rows of
:mod:`aerohaptix.study.questionnaires` and validates them there (same checks, same
messages), so a form on disk is always a valid answers table.

Answer (JSON)::

    {"tlx": {"mental": 55, ...six...},                       0..100 in steps of 5
     "pairs": {"mental|physical": "mental", ...15...},       the one that contributed more
     "likert": {"control_q1": 5, ...four...}}                1..7

The TLX weight of a subscale is the number of pairs in which it was chosen
(0..5, summing to 15), as in Hart and Staveland's weighting procedure.
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import combinations
from typing import Any

import pandas as pd

from aerohaptix.study.questionnaires import (
    LIKERT_QUESTIONS,
    TLX_QUESTIONS,
    TLX_SUBSCALES,
    QuestionnaireError,
    validate_responses,
)

__all__ = ["TLX_PAIRS", "FormIncomplete", "form_problems", "form_rows", "form_spec", "pair_key"]

#: the 15 pairwise comparisons of the weighted NASA-TLX
TLX_PAIRS: tuple[tuple[str, str], ...] = tuple(combinations(TLX_SUBSCALES, 2))
_LIKERT_ANCHORS = ("not at all", "very much")


def pair_key(a: str, b: str) -> str:
    """The answer key of one comparison: ``"mental|physical"``."""
    return f"{a}|{b}"


def form_spec(condition: str) -> dict[str, Any]:
    """The questions the form page shows after ``condition``."""
    return {
        "condition": condition,
        "tlx": [{"key": s, "text": TLX_QUESTIONS[s], "low": 0, "high": 100, "step": 5,
                 "anchors": ["perfect", "failure"] if s == "performance" else ["very low", "very high"]}
                for s in TLX_SUBSCALES],
        "pairs": [{"key": pair_key(a, b), "a": a, "b": b} for a, b in TLX_PAIRS],
        "pairs_text": "Which of the two contributed more to the workload of the task?",
        "likert": [{"key": k, "text": t, "low": 1, "high": 7, "anchors": list(_LIKERT_ANCHORS)}
                   for k, t in LIKERT_QUESTIONS.items()],
    }


class FormIncomplete(QuestionnaireError):
    """Items of a submitted form left unanswered (or not valid): all of them at once.

    ``fields`` are the page's keys (``tlx.mental``, ``pairs.mental|physical``,
    ``likert.control_q1``), for the page to highlight; ``message`` is the
    participant's wording; ``str()`` the developer's (the fields by name).
    """

    def __init__(self, fields: Sequence[str]) -> None:
        self.fields = list(fields)
        n = len(self.fields)
        self.message = ("Please answer every question: " + ("1 question is" if n == 1 else f"{n} questions are")
                        + " not answered yet (marked in red).")
        super().__init__(f"form: unanswered or invalid: {', '.join(self.fields)}")


def _valid_scale(v: Any, low: int, high: int, step: int) -> bool:
    return (not isinstance(v, bool) and isinstance(v, int | float) and low <= v <= high and v == int(v)
            and (int(v) - low) % step == 0)


def form_problems(answer: Any) -> list[str]:
    """Every item of ``answer`` that is missing or not a valid answer, in the form's order (empty: complete)."""
    if not isinstance(answer, dict):
        answer = {}
    parts = {k: (answer.get(k) if isinstance(answer.get(k), dict) else {}) for k in ("tlx", "pairs", "likert")}
    out = [f"tlx.{s}" for s in TLX_SUBSCALES if not _valid_scale(parts["tlx"].get(s), 0, 100, 5)]
    out += [f"pairs.{pair_key(a, b)}" for a, b in TLX_PAIRS if parts["pairs"].get(pair_key(a, b)) not in (a, b)]
    out += [f"likert.{k}" for k in LIKERT_QUESTIONS if not _valid_scale(parts["likert"].get(k), 1, 7, 1)]
    return out


def form_rows(answer: Any, participant: str, condition: str, *, conditions: Sequence[str],
              directions: Sequence[str], source: str = "form") -> pd.DataFrame:
    """The long-format rows of one submitted form, validated; :class:`QuestionnaireError` names the field."""
    if not isinstance(answer, dict):
        raise QuestionnaireError(f"{source}: expected a JSON object, got {type(answer).__name__}")
    for part in ("tlx", "pairs", "likert"):
        if not isinstance(answer.get(part), dict):
            raise QuestionnaireError(f"{source}: field {part!r}: missing or not an object")
    tlx, pairs, likert = answer["tlx"], answer["pairs"], answer["likert"]
    rows: list[dict[str, Any]] = []
    for s in TLX_SUBSCALES:
        if s not in tlx:
            raise QuestionnaireError(f"{source}: field 'tlx.{s}': missing")
        rows.append({"item": f"tlx_{s}", "value": tlx[s]})
    extra = set(tlx) - set(TLX_SUBSCALES)
    if extra:
        raise QuestionnaireError(f"{source}: field 'tlx.{sorted(extra)[0]}': unknown subscale")
    tally = dict.fromkeys(TLX_SUBSCALES, 0)
    keys = {pair_key(a, b): (a, b) for a, b in TLX_PAIRS}
    for k, (a, b) in keys.items():
        choice = pairs.get(k)
        if choice not in (a, b):
            raise QuestionnaireError(f"{source}: field 'pairs.{k}': expected {a!r} or {b!r}, got {choice!r}")
        tally[choice] += 1
    extra = set(pairs) - set(keys)
    if extra:
        raise QuestionnaireError(f"{source}: field 'pairs.{sorted(extra)[0]}': unknown comparison")
    rows += [{"item": f"tlx_weight_{s}", "value": tally[s]} for s in TLX_SUBSCALES]
    for k in LIKERT_QUESTIONS:
        if k not in likert:
            raise QuestionnaireError(f"{source}: field 'likert.{k}': missing")
        rows.append({"item": k, "value": likert[k]})
    extra = set(likert) - set(LIKERT_QUESTIONS)
    if extra:
        raise QuestionnaireError(f"{source}: field 'likert.{sorted(extra)[0]}': unknown question")
    for r in rows:
        v = r["value"]
        if isinstance(v, bool) or not isinstance(v, int | float):
            raise QuestionnaireError(f"{source}: field {r['item']!r}: expected a number, got {v!r}")
    d = pd.DataFrame([{"participant": participant, "condition": condition, "direction": "", **r} for r in rows])
    return validate_responses(d, source=source, conditions=conditions, directions=directions)
