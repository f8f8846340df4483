"""One participant's session: the state machine, its crash-safe journal and the flight interface.

:func:`run_session` walks a participant through their part of a plan
(:mod:`aerohaptix.study.design`): the instructions; for each condition a practice
flight (free flight, ``practice_s`` seconds as in the paper), every trial in the
plan's order with its situational-awareness probe (:mod:`aerohaptix.study.probe`),
then the forms (:mod:`aerohaptix.study.forms`); a "done" screen.  The pages are
shown and the answers collected through a :class:`SessionHub` (the browser server
of :mod:`aerohaptix.study.server` uses one; tests and scripts can answer through it
directly).  The flight is an injected callable (:data:`FlightFn`), so the same
session flies the built-in simulator, AirSim, a gamepad, a Falcon or a simulated
operator.

**Journal.** ``<out>/<participant>/journal.jsonl``: one JSON object per line,
appended and fsynced (:func:`aerohaptix._durable.append_line`) the moment an item
finishes and before the next one starts.  One file per participant, so a torn
last line (repaired on the next start, the bytes kept in ``journal.jsonl.torn``)
can only touch that participant's item in progress.  ``kill -9`` loses at most
that item; ``resume=True`` continues with the first unfinished item, so nothing
is flown or asked twice.  Records (``type``)::

    session     participant, number, plan digest, started (first line)
    start       item, attempt                       an item begins
    probe       item, attempt, truth, answer, score the probe answer (mid-flight)
    trial       item, attempt, status, metrics, log  a flight ended: completed | timeout | repeated
                (also frames, seconds: wall time, pause_s / probe_s: the parts of it held still)
    practice    item, attempt, status, seconds, pause_s
    form        item, attempt, condition, rows      validated long-format answers
    instructions item
    repeat      item, attempt                       the experimenter voided a finished attempt
    abort       item, attempt                       the experimenter ended the session
    done                                            the last item finished

A repeat never replaces anything: the voided attempt stays in the journal (and
in ``study collect``'s tables as ``attempt`` / ``repeats``) and the item is flown
again as the next attempt.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from aerohaptix._durable import append_line, repair_torn_tail
from aerohaptix.study.design import Step, StudyPlan

__all__ = [
    "CONTROL_ACTIONS",
    "FlightControl",
    "FlightFn",
    "FlightOutcome",
    "FlightRequest",
    "FlightStopped",
    "Item",
    "SessionAborted",
    "SessionError",
    "SessionHub",
    "SessionResult",
    "journal_path",
    "participant_label",
    "read_journal",
    "run_session",
    "session_items",
    "session_state",
]

CONTROL_ACTIONS: tuple[str, ...] = ("pause", "resume", "repeat", "abort", "go")
_INSTRUCTIONS = (
    "Thank you for taking part. You will fly a drone through tunnels with obstacles, under three feedback "
    "conditions. Each condition starts with a practice flight; then you fly three tunnels (forward, right, "
    "upward) and fill in a short questionnaire. Fly to the end of each tunnel while avoiding the obstacles. "
    "At some point during each flight the simulation pauses and the screens go blank (the camera view too): mark "
    "where around the drone you believe there are obstacles, then the flight continues. The directions are the "
    "drone's own: front is where the camera looks; the page tells you where the tunnel goes in each tunnel."
)


class SessionError(ValueError):
    """A bad plan, participant, journal or answer for a session (names the file and field)."""

    def __init__(self, message: str, *, field: str | None = None, value: Any = None) -> None:
        super().__init__(message)
        self.field = field
        self.value = value


class SessionAborted(RuntimeError):
    """The experimenter aborted the session (the journal says where; ``--resume`` continues)."""


class FlightStopped(RuntimeError):
    """Raised inside a flight when the experimenter asks to ``repeat`` it or ``abort`` the session."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


# ----------------------------------------------------------------------------- items


@dataclass(frozen=True)
class Item:
    """One unit of a session: ``instructions``, ``practice``, ``trial`` or ``form`` (with its plan step)."""

    id: str
    kind: str
    step: Step | None = None


def participant_label(participant: Any, plan: StudyPlan) -> tuple[str, int]:
    """``("P03", 3)`` for ``"P03"``, ``"p3"`` or ``3``; a participant not in the plan is an error."""
    m = re.fullmatch(r"[Pp]?0*(\d+)", str(participant).strip())
    if m is None:
        raise SessionError(f"--participant: expected a label like P03 or a number, got {participant!r}",
                           field="participant", value=participant)
    number = int(m.group(1))
    known = [p.participant for p in plan.participants]
    if number not in known:
        raise SessionError(f"--participant: {participant!r} is not in the plan (participants 1..{max(known)})",
                           field="participant", value=participant)
    return f"P{number:02d}", number


def session_items(plan: StudyPlan, number: int) -> list[Item]:
    """The items of participant ``number`` in order: instructions, then per step practice / trial / form."""
    part = next(p for p in plan.participants if p.participant == number)
    items = [Item("instructions", "instructions")]
    for s in part.steps:
        if s.kind == "practice":
            items.append(Item(f"practice-b{s.block}", "practice", s))
        elif s.kind == "trial":
            items.append(Item(f"trial-{s.index:02d}", "trial", s))
        elif s.kind == "questionnaire":
            items.append(Item(f"form-b{s.block}", "form", s))
    return items


def _plan_digest(plan: StudyPlan) -> str:
    return hashlib.sha256(json.dumps(plan.to_dict(), sort_keys=True).encode()).hexdigest()[:16]


# ----------------------------------------------------------------------------- journal


def journal_path(out: str | Path, label: str) -> Path:
    """``<out>/<label>/journal.jsonl``."""
    return Path(out) / label / "journal.jsonl"


def read_journal(path: str | Path) -> list[dict[str, Any]]:
    """The records of a journal; a torn last line is moved aside first; any other bad line is an error."""
    path = Path(path)
    if not path.exists():
        return []
    repair_torn_tail(path, "that item will be run again")
    out = []
    with open(path, encoding="utf-8") as fh:
        for n, line in enumerate(fh, start=1):
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
            except json.JSONDecodeError as exc:
                raise SessionError(f"{path}: line {n}: not JSON ({exc.msg}); the journal was edited?",
                                   field="line", value=n) from None
            if not isinstance(rec, dict) or "type" not in rec:
                raise SessionError(f"{path}: line {n}: field 'type': missing", field="type", value=None)
            _check_record(rec, f"{path}: line {n}")
            out.append(rec)
    return out


_MAX_ATTEMPT = 1_000_000
_NEEDS: dict[str, tuple[str, ...]] = {  # fields each record type must have (what the readers index)
    "session": ("participant",), "instructions": ("item",), "start": ("item", "attempt"),
    "form": ("item", "attempt", "condition", "rows"), "practice": ("item", "attempt", "condition"),
    "trial": ("item", "attempt", "condition", "direction"), "probe": ("item", "attempt", "truth", "answer", "score"),
    "repeat": ("item", "attempt"), "abort": ("item",), "done": (),
}


def _check_record(rec: dict[str, Any], where: str) -> None:
    """A journal record as the runner writes it: each field the readers use has its type and range.

    A damaged record (edited by hand, a disk error) ends in one :class:`SessionError`
    naming the file, line, field and value, never in a ``KeyError`` later.
    """
    def bad(fld: str, what: str) -> SessionError:
        v = rec.get(fld)
        return SessionError(f"{where}: field {fld!r}: expected {what}, got {v!r:.80}", field=fld, value=v)

    kind = rec["type"]
    if not isinstance(kind, str) or kind not in _NEEDS:
        raise bad("type", f"one of {', '.join(_NEEDS)}")
    for fld in _NEEDS[kind]:
        if fld not in rec:
            raise SessionError(f"{where}: field {fld!r}: missing in a {kind!r} record", field=fld, value=None)
    if kind == "session" and (not isinstance(rec["participant"], str) or not rec["participant"]):
        raise bad("participant", "a participant label")
    for fld in ("item", "condition", "direction", "status", "log"):
        if fld in rec and not (isinstance(rec[fld], str) or (fld in ("status", "log") and rec[fld] is None)):
            raise bad(fld, "a string")
    if "attempt" in rec:
        a = rec["attempt"]
        if isinstance(a, bool) or not isinstance(a, int) or not 0 <= a <= _MAX_ATTEMPT:
            raise bad("attempt", f"an integer 0..{_MAX_ATTEMPT}")
    if kind == "form":
        rows = rec["rows"]
        if not isinstance(rows, list) or not all(
                isinstance(r, dict) and isinstance(r.get("item"), str) and isinstance(r.get("value"), int)
                and not isinstance(r.get("value"), bool) for r in rows):
            raise bad("rows", "a list of {item, value} answers")
    if kind == "probe":
        truth, score, answer = rec["truth"], rec["score"], rec["answer"]
        if not (isinstance(truth, dict) and isinstance(truth.get("obstacles"), list)
                and all(isinstance(o, dict) and isinstance(o.get("category"), str) for o in truth["obstacles"])
                and all(_finite(truth.get(k)) for k in ("t", "along"))):
            raise bad("truth", "the probe's truth (t, along, obstacles)")
        if not (isinstance(score, dict) and all(
                isinstance(score.get(k), int) and not isinstance(score.get(k), bool) and 0 <= score[k] <= _MAX_ATTEMPT
                for k in ("sa_visual", "sa_haptic"))):
            raise bad("score", "sa_visual and sa_haptic counts")
        sectors = answer.get("sectors", []) if isinstance(answer, dict) else None
        if not isinstance(sectors, list) or not all(isinstance(x, str) for x in sectors):
            raise bad("answer", "the answer's sectors (a list of names)")
    for fld in ("metrics",):
        if fld in rec and not isinstance(rec[fld], dict):
            raise bad(fld, "an object")
    for fld in ("frames", "block", "position", "index", "map", "map_seed", "probe_along_m"):
        v = rec.get(fld)
        if v is not None and (isinstance(v, bool) or not isinstance(v, int)):
            raise bad(fld, "an integer")


def _finite(x: Any) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x)


@dataclass
class _State:
    done: set[str] = field(default_factory=set)
    attempts: dict[str, int] = field(default_factory=dict)  # item -> attempts started
    finished: list[tuple[str, int]] = field(default_factory=list)  # (item, attempt) in order, not voided
    complete: bool = False


def session_state(records: Sequence[dict[str, Any]]) -> _State:
    """Which items are done, how many attempts each had, and which finished attempts stand."""
    st = _State()
    for r in records:
        kind, item = r["type"], r.get("item")
        if kind == "start":
            st.attempts[item] = max(st.attempts.get(item, 0), int(r["attempt"]))
        elif kind in ("instructions", "form", "practice", "trial"):
            if kind in ("practice", "trial") and r.get("status") == "repeated":
                continue
            st.done.add(item)
            st.finished.append((item, int(r.get("attempt", 1))))
        elif kind == "repeat":
            st.done.discard(item)
            st.finished = [f for f in st.finished if f != (item, int(r["attempt"]))]
        elif kind == "done":
            st.complete = True
    return st


class _Journal:
    def __init__(self, path: Path) -> None:
        self.path = path

    def append(self, record: dict[str, Any]) -> None:
        rec = {**record, "time": time.time()}
        append_line(self.path, json.dumps(rec, allow_nan=False, default=_jsonable))


def _jsonable(x: Any) -> Any:
    if hasattr(x, "item"):
        return x.item()
    if hasattr(x, "tolist"):
        return x.tolist()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


# ----------------------------------------------------------------------------- hub


class SessionHub:
    """The page on show, the participant's answers and the experimenter's controls (thread-safe).

    The session calls :meth:`show` and :meth:`wait`; the browser server (or a test)
    calls :meth:`state`, :meth:`submit` and :meth:`control`.  A page accepts the
    answer kinds listed in ``accept``, each checked by its validator (which raises
    ``ValueError`` with the message shown to the participant).
    """

    def __init__(self) -> None:
        self._cv = threading.Condition()
        self._seq = 0
        self._page: dict[str, Any] = {"kind": "idle"}
        self._accept: dict[str, Callable[[Any], Any]] = {}
        self._answer: tuple[str, Any] | None = None
        self._controls: list[str] = []
        self.paused = False
        self.stop_request: str | None = None
        self.flight_running = False
        self.status: dict[str, Any] = {}
        self.closed = False
        #: shown on every page (e.g. ``view_url``, the operator view's address)
        self.info: dict[str, Any] = {}
        self.waiting: str | None = None  # what a flight waits for before it starts (the operator view)
        self._go = False
        self._truth: Any = None  # the probe's ground truth while a probe is shown (never in state())

    def show(self, page: dict[str, Any], accept: dict[str, Callable[[Any], Any]] | None = None) -> int:
        """Put ``page`` on show (a new ``seq``); answers of an earlier page are refused from now on."""
        with self._cv:
            self._seq += 1
            self._page = dict(page)
            self._accept = dict(accept or {})
            self._answer = None
            self.status = {}
            self._cv.notify_all()
            return self._seq

    def update_status(self, **info: Any) -> None:
        """Live values shown on the current page (flight progress); no new ``seq``."""
        with self._cv:
            self.status = info

    def state(self) -> dict[str, Any]:
        """What the page should draw now."""
        with self._cv:
            return {"seq": self._seq, "page": self._page, "status": self.status, "paused": self.paused,
                    "flight_running": self.flight_running, "accept": sorted(self._accept),
                    "waiting": self.waiting, "info": dict(self.info)}

    def probe_truth(self) -> Any:
        """The ground truth of the probe on show (:class:`~aerohaptix.study.probe.ProbeTruth`), else None.

        For an in-process simulated participant (``study run --dry-run``); the
        pages never see it.
        """
        with self._cv:
            return self._truth if self._page.get("kind") == "probe" else None

    def set_probe_truth(self, truth: Any) -> None:
        """Keep the truth of the probe about to be shown (see :meth:`probe_truth`)."""
        with self._cv:
            self._truth = truth

    def submit(self, seq: Any, kind: Any, data: Any) -> dict[str, Any]:
        """An answer from the page: ``{"ok": true}`` or ``{"ok": false, "error": ...}`` (never raises)."""
        with self._cv:
            if seq != self._seq:
                return {"ok": False, "error": f"this page is no longer shown (seq {seq!r}, now {self._seq})"}
            if self._answer is not None:
                return {"ok": False, "error": "already answered"}
            check = self._accept.get(kind) if isinstance(kind, str) else None
            if check is None:
                return {"ok": False, "error": f"answer kind {kind!r} not expected here (expected {sorted(self._accept)})"}
            try:
                value = check(data)
            except ValueError as exc:
                reply: dict[str, Any] = {"ok": False, "error": str(exc)}
                fields = getattr(exc, "fields", None)  # a form's unanswered items, for the page to highlight
                if fields:
                    reply["fields"] = list(fields)
                    reply["message"] = getattr(exc, "message", str(exc))
                return reply
            self._answer = (kind, value)
            self._cv.notify_all()
            return {"ok": True}

    def control(self, action: Any) -> dict[str, Any]:
        """An experimenter control: pause, resume, repeat or abort."""
        if action not in CONTROL_ACTIONS:
            return {"ok": False, "error": f"action: expected one of {list(CONTROL_ACTIONS)}, got {action!r}"}
        with self._cv:
            if action == "pause":
                self.paused = True
            elif action == "resume":
                self.paused = False
            elif action == "go":  # start a flight that waits for the operator view without it
                if self.waiting is None:
                    return {"ok": False, "error": "go: no flight is waiting to start"}
                self._go = True
            elif self.flight_running:
                self.stop_request = action
                self.paused = False
            else:
                self._controls.append(action)
            self._cv.notify_all()
        return {"ok": True}

    def wait(self, timeout: float | None = None) -> tuple[str, Any]:
        """Block until an answer or a between-items control arrives: ``(kind, value)`` or ``("control", action)``."""
        deadline = None if timeout is None else time.monotonic() + timeout
        with self._cv:
            while True:
                if self._controls:
                    return "control", self._controls.pop(0)
                if self.flight_running and self.stop_request:
                    raise FlightStopped(self.stop_request)
                if self._answer is not None:
                    ans, self._answer = self._answer, None
                    self._accept = {}
                    return ans
                if self.closed:
                    raise SessionAborted("the session page server closed")
                left = None if deadline is None else deadline - time.monotonic()
                if left is not None and left <= 0:
                    raise TimeoutError("no answer in time")
                self._cv.wait(0.2 if left is None else min(left, 0.2))

    def wait_unpaused(self, on_pause: Callable[[], None] | None = None) -> None:
        """Block while paused (``on_pause`` once when a pause begins); raise :class:`FlightStopped` on repeat/abort."""
        with self._cv:
            if self.stop_request:
                raise FlightStopped(self.stop_request)
            if not self.paused:
                return
        if on_pause is not None:
            on_pause()
        with self._cv:
            while self.paused and not self.stop_request and not self.closed:
                self._cv.wait(0.2)
            if self.stop_request:
                raise FlightStopped(self.stop_request)

    def wait_start(self, ready: Callable[[], bool], what: str) -> bool:
        """Block until ``ready()`` or the experimenter's ``go``; ``True`` if ``ready()`` (repeat/abort raise).

        A flight calls it before its first frame (e.g. until the operator view's
        browser is connected); the pages show that it waits for ``what``.
        """
        with self._cv:
            self.waiting, self._go = what, False
            try:
                while True:
                    if self.stop_request:
                        raise FlightStopped(self.stop_request)
                    if self.closed:
                        raise SessionAborted("the session page server closed")
                    if ready():
                        return True
                    if self._go:
                        return False
                    self._cv.wait(0.05)
            finally:
                self.waiting, self._go = None, False

    def flight(self, running: bool) -> None:
        """Mark a flight as running (controls then stop it) or over (controls wait for the next page)."""
        with self._cv:
            self.flight_running = running
            self.stop_request = None
            self.paused = False
            self._cv.notify_all()

    def close(self) -> None:
        """The server is going away: a waiting session gives up (:class:`SessionAborted`)."""
        with self._cv:
            self.closed = True
            self._cv.notify_all()


# ----------------------------------------------------------------------------- flights


@dataclass(frozen=True)
class FlightRequest:
    """One flight to fly: a practice (``probe_along_m`` None, ``duration_s`` set) or a trial of the plan."""

    kind: str
    item: str
    attempt: int
    condition: str
    direction: str
    map_seed: int
    device: str | None
    probe_along_m: float | None
    duration_s: float | None
    log_path: Path


@dataclass(frozen=True)
class FlightOutcome:
    """How a flight ended: ``completed`` (past the end), ``timeout`` (max time) or ``practice`` (time up).

    ``seconds`` is the wall time from start to end; ``pause_s`` and ``probe_s`` the
    parts of it the flight stood still (the experimenter's pauses, the probe), which
    the flight time of the log and the metrics (``duration_s``) leave out.
    """

    status: str
    frames: int
    metrics: dict[str, Any]
    log_path: Path | None
    seconds: float
    goal_m: float | None = None
    pause_s: float = 0.0
    probe_s: float = 0.0


class FlightControl:
    """What a flight may ask of the session: progress, the pause gate, and the probe."""

    def __init__(self, hub: SessionHub, on_probe: Callable[[Any], dict[str, Any]]) -> None:
        self._hub = hub
        self._on_probe = on_probe
        self.probed = False

    def progress(self, **info: Any) -> None:
        """Live values for the flight page (``along``, ``t``)."""
        self._hub.update_status(**info)

    def check(self, on_pause: Callable[[], None] | None = None) -> None:
        """Call every frame: blocks while paused, raises :class:`FlightStopped` on repeat / abort."""
        self._hub.wait_unpaused(on_pause)

    def wait_start(self, ready: Callable[[], bool], what: str) -> bool:
        """Before the first frame: wait for ``ready()`` or the experimenter's go (:meth:`SessionHub.wait_start`)."""
        return self._hub.wait_start(ready, what)

    def probe(self, truth: Any) -> dict[str, Any]:
        """The flight is frozen: ask the probe (blocks), journal it; returns the score."""
        self.probed = True
        return self._on_probe(truth)


#: ``flight(request, control) -> FlightOutcome``; raises :class:`FlightStopped` when stopped
FlightFn = Callable[[FlightRequest, FlightControl], FlightOutcome]


# ----------------------------------------------------------------------------- the session


@dataclass(frozen=True)
class SessionResult:
    """What a run did: the journal, whether the session is complete, the items run now."""

    participant: str
    journal: Path
    complete: bool
    ran: tuple[str, ...]
    skipped: tuple[str, ...]


def _probe_validator(truth: Any) -> Callable[[Any], Any]:
    from aerohaptix.study.probe import score_probe
    from aerohaptix.study.questionnaires import ITEMS

    def check(data: Any) -> dict[str, Any]:
        if not isinstance(data, dict):
            raise SessionError("probe answer: expected a JSON object")
        if "manual" in data:
            man = data["manual"]
            if not isinstance(man, dict):
                raise SessionError("probe answer: field 'manual': expected an object")
            out = {}
            for k in ("sa_visual", "sa_haptic"):
                v = man.get(k)
                _, lo, hi, _ = ITEMS[k]  # one schema: the answers reader's bounds
                if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
                    raise SessionError(f"probe answer: field 'manual.{k}': expected a count {lo}..{hi}, got {v!r}",
                                       field=k, value=v)
                out[k] = v
            return {"answer": {"manual": out, "note": str(data.get("note", ""))[:2000]},
                    "score": {"sa_visual": out["sa_visual"], "sa_haptic": out["sa_haptic"], "manual": True}}
        sectors = data.get("sectors")
        if not isinstance(sectors, list):
            raise SessionError("probe answer: field 'sectors': expected a list of sector names", field="sectors",
                               value=sectors)
        score = score_probe(truth, sectors)
        return {"answer": {"sectors": list(sectors), "note": str(data.get("note", ""))[:2000]},
                "score": score.to_dict()}

    return check


def _form_validator(label: str, condition: str, plan: StudyPlan) -> Callable[[Any], Any]:
    from aerohaptix.study.forms import FormIncomplete, form_problems, form_rows

    def check(data: Any) -> list[dict[str, Any]]:
        missing = form_problems(data)
        if missing:  # every unanswered item at once, for the page to highlight
            raise FormIncomplete(missing)
        rows = form_rows(data, label, condition, conditions=plan.conditions, directions=plan.directions)
        return [{"item": r.item, "value": int(r.value)} for r in rows.itertuples()]

    return check


def _accept_any(data: Any) -> Any:
    return data


def run_session(
    plan: StudyPlan,
    participant: Any,
    out: str | Path,
    flight: FlightFn,
    hub: SessionHub,
    *,
    resume: bool = False,
    practice_s: float | None = None,
    instructions: str = _INSTRUCTIONS,
    plan_source: str = "plan",
    on_event: Callable[..., Any] | None = None,
    device: str | None = None,
) -> SessionResult:
    """Run (or with ``resume`` continue) one participant's session; returns when done or raises on abort.

    ``practice_s`` overrides the plan's practice time (recorded in the journal).
    ``device``: the input device named on the ready pages (e.g. ``"simulated operator"``);
    default the plan's per condition.
    ``on_event(name, **details)``: told ``form_submitted`` once a form is on disk
    (an LSL marker outlet's ``push``).  :class:`SessionAborted` is raised after the
    abort is journalled.
    """
    label, number = participant_label(participant, plan)
    jpath = journal_path(out, label)
    records = read_journal(jpath)
    digest = _plan_digest(plan)
    if records and not resume:
        raise SessionError(f"{jpath}: participant {label} already has a session; use --resume to continue it",
                           field="participant", value=label)
    if records:
        head = records[0]
        if head.get("type") != "session" or head.get("participant") != label:
            raise SessionError(f"{jpath}: line 1: expected the session record of {label}, got {head!r:.120}")
        if head.get("plan") != digest:
            raise SessionError(f"{jpath}: field 'plan': the journal was written for another plan "
                               f"({head.get('plan')}), {plan_source} is {digest}", field="plan", value=head.get("plan"))
    jpath.parent.mkdir(parents=True, exist_ok=True)
    journal = _Journal(jpath)
    if not records:
        journal.append({"type": "session", "participant": label, "number": number, "plan": digest,
                        "plan_file": str(plan_source)})
    items = session_items(plan, number)
    by_id = {it.id: it for it in items}
    state = session_state(records)
    skipped = tuple(it.id for it in items if it.id in state.done)
    ran: list[str] = []
    practice = plan.practice_s if practice_s is None else float(practice_s)
    total = len(items)

    def next_item() -> Item | None:
        return next((it for it in items if it.id not in state.done), None)

    def handle_control(action: str, current: Item) -> None:
        if action == "abort":
            journal.append({"type": "abort", "item": current.id, "attempt": state.attempts.get(current.id, 0)})
            raise SessionAborted(f"aborted by the experimenter at {current.id}; run again with --resume")
        if action == "repeat":
            last = next(((i, a) for i, a in reversed(state.finished) if by_id[i].kind in ("trial", "practice")), None)
            if last is None:
                return
            journal.append({"type": "repeat", "item": last[0], "attempt": last[1]})
            state.done.discard(last[0])
            state.finished.remove(last)

    def ask(page: dict[str, Any], accept: dict[str, Callable[[Any], Any]], current: Item) -> tuple[str, Any]:
        seq_page = {**page, "progress": [len(state.done), total], "item": current.id}
        hub.show(seq_page, accept)
        while True:
            kind, value = hub.wait()
            if kind != "control":
                return kind, value
            handle_control(value, current)
            if value == "repeat":
                return "control", "repeat"
            hub.show(seq_page, accept)  # pause / resume between items: show the page again

    while True:
        it = next_item()
        if it is None:
            break
        s = it.step
        if it.kind == "instructions":
            kind, _ = ask({"kind": "instructions", "text": instructions}, {"continue": _accept_any}, it)
            if kind == "control":
                continue
            journal.append({"type": "instructions", "item": it.id})
            state.done.add(it.id)
            state.finished.append((it.id, 1))
            ran.append(it.id)
            continue
        if it.kind == "form":
            from aerohaptix.study.forms import form_spec

            kind, rows = ask({"kind": "form", "form": form_spec(s.condition), "condition": s.condition},
                             {"form": _form_validator(label, s.condition, plan)}, it)
            if kind == "control":
                continue
            attempt = state.attempts.get(it.id, 0) + 1
            journal.append({"type": "form", "item": it.id, "attempt": attempt, "condition": s.condition,
                            "block": s.block, "rows": rows})
            if on_event is not None:  # e.g. an LSL marker, once the form is on disk
                on_event("form_submitted", item=it.id, condition=s.condition, attempt=attempt)
            state.done.add(it.id)
            state.finished.append((it.id, attempt))
            ran.append(it.id)
            continue
        # a flight: practice or trial
        attempt = state.attempts.get(it.id, 0) + 1
        is_trial = it.kind == "trial"
        direction = s.direction if is_trial else plan.directions[0]
        title = (f"{s.condition}: practice ({practice:g} s of free flight)" if not is_trial
                 else f"{s.condition}: trial {s.position} of block {s.block} ({direction})")
        kind, _ = ask({"kind": "ready", "title": title, "condition": s.condition, "device": device or s.device,
                       "direction": direction, "practice": not is_trial}, {"start": _accept_any}, it)
        if kind == "control":
            continue
        journal.append({"type": "start", "item": it.id, "attempt": attempt})
        state.attempts[it.id] = attempt
        map_seed = s.map_seed if is_trial else int(plan.seed * 1000 + (s.block or 0))
        req = FlightRequest(it.kind, it.id, attempt, s.condition, direction, int(map_seed), s.device,
                            float(s.probe_along_m) if is_trial else None, None if is_trial else practice,
                            jpath.parent / f"{it.id}-a{attempt}.parquet")
        hub.show({"kind": "flight", "title": title, "condition": s.condition, "direction": direction,
                  "practice": not is_trial, "item": it.id, "progress": [len(state.done), total]})

        def on_probe(truth: Any, it: Item = it, attempt: int = attempt, title: str = title,
                     direction: str = direction) -> dict[str, Any]:
            from aerohaptix.study.probe import SECTORS, orientation

            hub.set_probe_truth(truth)
            hub.show({"kind": "probe", "title": title, "sectors": list(SECTORS), "item": it.id,
                      "question": "Where around the drone are there obstacles? Mark every sector you believe "
                                  "has one (none is a valid answer).", "progress": [len(state.done), total],
                      "direction": direction, "orientation": orientation(direction)},
                     {"probe": _probe_validator(truth)})
            try:
                _, value = hub.wait()
            finally:
                hub.set_probe_truth(None)
            journal.append({"type": "probe", "item": it.id, "attempt": attempt, "truth": truth.to_dict(), **value})
            hub.show({"kind": "flight", "title": title, "item": it.id, "progress": [len(state.done), total]})
            return value["score"]

        control = FlightControl(hub, on_probe)
        hub.flight(True)
        stopped: str | None = None
        try:
            outcome = flight(req, control)
        except FlightStopped as exc:
            stopped = exc.reason
        finally:
            hub.flight(False)
        if stopped == "abort":
            journal.append({"type": "abort", "item": it.id, "attempt": attempt})
            raise SessionAborted(f"aborted by the experimenter during {it.id}; run again with --resume")
        record: dict[str, Any] = {"type": it.kind, "item": it.id, "attempt": attempt, "condition": s.condition,
                                  "direction": direction, "block": s.block}
        if stopped == "repeat":
            record.update(status="repeated", log=req.log_path.name if req.log_path.exists() else None)
            journal.append(record)
            continue
        record.update(status=outcome.status, frames=outcome.frames, seconds=outcome.seconds, goal_m=outcome.goal_m,
                      pause_s=round(float(outcome.pause_s), 3), probe_s=round(float(outcome.probe_s), 3),
                      log=outcome.log_path.name if outcome.log_path is not None else None)
        if is_trial:
            record.update(position=s.position, index=s.index, map=s.map, map_seed=s.map_seed,
                          probe_along_m=s.probe_along_m, probed=control.probed,
                          metrics={k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                                   for k, v in outcome.metrics.items()})
        journal.append(record)
        state.done.add(it.id)
        state.finished.append((it.id, attempt))
        ran.append(it.id)
        # the experimenter may void the flight just flown before the next item starts: the next page offers it
    if not state.complete:
        journal.append({"type": "done"})
    hub.show({"kind": "done", "text": "The session is complete. Thank you!", "progress": [total, total]})
    return SessionResult(label, jpath, True, tuple(ran), skipped)
