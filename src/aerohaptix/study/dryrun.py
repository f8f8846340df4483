"""``study run --dry-run``: a simulated participant who answers every page through the session's HTTP endpoints.

A lab pilots its whole protocol without a person, and the tests run a complete
session without a browser: the flights are flown by the simulated operator
(``--input simulated``) and :class:`SimulatedParticipant` reads ``GET /state`` and
posts ``POST /answer`` exactly as the page ``web/study.html`` does, so every
answer passes the same validators and lands in the same journal, logs and
``study collect`` tables as a real participant's.

What it answers:

* instructions, ready pages: continue / start;
* the probe: the sectors in which the participant could know of an obstacle
  (the ground truth's ``visual`` and ``haptic`` obstacles), each sector's answer
  flipped with probability ``error_rate`` (a missed sector or a false report);
  the session scores it against the truth as it scores a person;
* NASA-TLX: six ratings (0..100, steps of 5) and the 15 pairwise comparisons;
  the Likert items 1..7; all drawn from the participant's seeded generator.

The truth is read in-process from the hub (:meth:`SessionHub.probe_truth`); it is
never on the page.  Answers are reproducible for a given seed and participant.
"""

from __future__ import annotations

import json
import threading
import time
import urllib.error
import urllib.request
from typing import Any

import numpy as np

from aerohaptix.study.forms import TLX_PAIRS, pair_key
from aerohaptix.study.probe import SECTORS
from aerohaptix.study.questionnaires import LIKERT_QUESTIONS, TLX_SUBSCALES

__all__ = ["SimulatedParticipant", "probe_answer"]


def probe_answer(truth: Any, rng: np.random.Generator, error_rate: float) -> list[str]:
    """The sectors a simulated participant marks: the perceivable ones, each sector flipped with ``error_rate``."""
    known = {o.sector for o in truth.obstacles if o.category in ("visual", "haptic")}
    flips = rng.random(len(SECTORS)) < error_rate
    return [s for s, flip in zip(SECTORS, flips, strict=True) if (s in known) != bool(flip)]


class SimulatedParticipant:
    """Answers the session at ``url`` (the participant's page address) in a background thread.

    ``hub``: the session's :class:`~aerohaptix.study.session.SessionHub`, read only
    for the probe's ground truth.  ``seed``: the answers' seed.  ``error_rate``:
    per-sector probability of a wrong probe answer (0..1).  ``think_s``: seconds
    to wait before each answer (0: at once).  :attr:`answered` counts the pages
    answered by kind; :attr:`error` holds a failure (an answer refused), which also
    stops the participant.
    """

    def __init__(self, url: str, hub: Any, *, seed: int = 0, error_rate: float = 0.1, think_s: float = 0.0) -> None:
        if not (0.0 <= float(error_rate) <= 1.0):
            raise ValueError(f"--probe-error-rate: expected a probability 0..1, got {error_rate!r}")
        self.url = url if url.endswith("/") else url + "/"
        self.hub = hub
        self.rng = np.random.default_rng([int(seed), 21])
        self.error_rate = float(error_rate)
        self.think_s = float(think_s)
        self.answered: dict[str, int] = {}
        self.error: str | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="study-dry-run", daemon=True)

    # ------------------------------------------------------------------ HTTP, as the page does it

    def _get_state(self) -> dict[str, Any]:
        with urllib.request.urlopen(self.url + "state", timeout=5) as r:
            return json.load(r)

    def _post(self, body: dict[str, Any]) -> dict[str, Any]:
        req = urllib.request.Request(self.url + "answer", json.dumps(body).encode(),
                                     {"Content-Type": "application/json"})
        try:
            with urllib.request.urlopen(req, timeout=5) as r:
                return json.load(r)
        except urllib.error.HTTPError as e:
            return json.load(e)

    # ------------------------------------------------------------------ answers

    def _form(self) -> dict[str, Any]:
        r = self.rng
        return {"tlx": {s: int(r.integers(0, 21)) * 5 for s in TLX_SUBSCALES},
                "pairs": {pair_key(a, b): (a if r.random() < 0.5 else b) for a, b in TLX_PAIRS},
                "likert": {k: int(r.integers(1, 8)) for k in LIKERT_QUESTIONS}}

    def answer_for(self, page: dict[str, Any]) -> tuple[str, Any] | None:
        """What this participant answers on ``page`` (None: nothing to answer there)."""
        kind = page.get("kind")
        if kind == "instructions":
            return "continue", {}
        if kind == "ready":
            return "start", {}
        if kind == "form":
            return "form", self._form()
        if kind == "probe":
            truth = self.hub.probe_truth()
            if truth is None:
                return None
            return "probe", {"sectors": probe_answer(truth, self.rng, self.error_rate), "note": "dry run"}
        return None

    def _run(self) -> None:
        answered_seq = -1
        while not self._stop.is_set():
            try:
                st = self._get_state()
            except OSError:
                if self._stop.wait(0.05):
                    return
                continue
            page = st.get("page", {})
            if page.get("kind") == "done":
                return
            if st["seq"] != answered_seq:
                ans = self.answer_for(page)
                if ans is not None and ans[0] in st.get("accept", []):
                    if self.think_s:
                        time.sleep(self.think_s)
                    reply = self._post({"seq": st["seq"], "kind": ans[0], "data": ans[1]})
                    if not reply.get("ok"):
                        if "no longer shown" in str(reply.get("error")):
                            continue  # the page moved on meanwhile (a control): read it again
                        self.error = f"{page.get('kind')}: {reply.get('error')}"
                        return
                    self.answered[ans[0]] = self.answered.get(ans[0], 0) + 1
                    answered_seq = st["seq"]
            self._stop.wait(0.01)

    def start(self) -> SimulatedParticipant:
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stop answering (the thread ends within a poll)."""
        self._stop.set()
        self._thread.join(timeout=5)
