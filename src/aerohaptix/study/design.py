"""The study's design: counterbalanced condition orders and each participant's session plan.

The paper (Section VI) ran three feedback conditions (NA, FSC, VSC) in a 3x3 Latin
square order; within each condition a five-minute practice round, then one tunnel
per flying direction (forward, right, upward), then the questionnaires (NASA-TLX
and four sense-of-control questions).  The authors had three pre-made maps per
direction, and "random placement" was a choice among them.  In every trial the
simulation paused once for the situational-awareness probe, the first time the
distance along the tunnel passed a random integer from 10 to 39 m.

By default the plan is more balanced than the paper's: Williams' carry-over
balanced condition orders, direction orders from a Latin square (every direction
at every position within a block, once per participant), and maps assigned so
that every condition flies every map equally often across participants and no
participant flies a map twice in a direction.  :func:`balance_report` says what
a plan achieved.

Everything here is pure and deterministic by ``seed``; :class:`StudyPlan` is saved
and loaded as JSON (``aerohaptix-study-plan``, version 1).
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from aerohaptix._durable import replace_text

if TYPE_CHECKING:
    import pandas as pd

__all__ = [
    "CONDITIONS",
    "DEVICES",
    "DIRECTIONS",
    "PROBE_RANGE_M",
    "DesignError",
    "ParticipantPlan",
    "Step",
    "StudyPlan",
    "balance_report",
    "balance_table",
    "balance_text",
    "draw_probe_distance",
    "latin_square",
    "load_plan",
    "make_plan",
    "probe_frame",
    "save_plan",
    "williams_design",
]

CONDITIONS: tuple[str, ...] = ("NA", "FSC", "VSC")
DIRECTIONS: tuple[str, ...] = ("forward", "right", "upward")
PROBE_RANGE_M: tuple[int, int] = (10, 39)  # inclusive, as the authors drew it
#: input / output devices per condition, as in the paper
DEVICES: dict[str, str] = {
    "NA": "gamepad",
    "FSC": "falcon (force feedback)",
    "VSC": "gamepad + vest (vibrotactile)",
    "FSA": "falcon (force feedback, assisted)",
    "VSA": "gamepad + vest (vibrotactile, assisted)",
}
QUESTIONNAIRES: tuple[str, ...] = ("nasa_tlx", "sense_of_control")
_FORMAT = "aerohaptix-study-plan"
_VERSION = 1


class DesignError(ValueError):
    """A bad design parameter or plan file (names the file, field and value)."""


def _derive(seed: int, *keys: int) -> int:
    """A 32-bit seed derived from ``seed`` and ``keys`` (independent streams, order-free)."""
    return int(np.random.SeedSequence([int(seed), *map(int, keys)]).generate_state(1, dtype=np.uint32)[0])


def _check_levels(name: str, levels: Sequence[str]) -> tuple[str, ...]:
    levels = tuple(str(x) for x in levels)
    if not levels:
        raise DesignError(f"{name}: expected at least one level, got none")
    if len(set(levels)) != len(levels):
        raise DesignError(f"{name}: levels must be distinct, got {list(levels)}")
    return levels


def latin_square(levels: Sequence[str], seed: int | np.random.Generator = 0) -> tuple[tuple[str, ...], ...]:
    """A random k x k Latin square of ``levels``: each level once per row (sequence) and column (position).

    Built from the cyclic square with its rows, columns and symbols permuted by
    ``seed``, so it is still a Latin square.
    """
    levels = _check_levels("levels", levels)
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    k = len(levels)
    rows, cols, syms = rng.permutation(k), rng.permutation(k), rng.permutation(k)
    return tuple(tuple(levels[syms[(rows[i] + cols[j]) % k]] for j in range(k)) for i in range(k))


def williams_design(levels: Sequence[str], seed: int | np.random.Generator = 0) -> tuple[tuple[str, ...], ...]:
    """Williams' carry-over balanced sequences: k rows for even k, 2k (a square and its mirror) for odd k.

    For three conditions that is all six orders.  Symbols are permuted by ``seed``.
    """
    levels = _check_levels("levels", levels)
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    k = len(levels)
    first = [0]
    lo, hi = 1, k - 1
    while len(first) < k:
        first.append(lo)
        lo += 1
        if len(first) < k:
            first.append(hi)
            hi -= 1
    rows = [[(x + i) % k for x in first] for i in range(k)]
    if k % 2 == 1:
        rows += [r[::-1] for r in rows]
    syms = rng.permutation(k)
    return tuple(tuple(levels[syms[x]] for x in r) for r in rows)


def draw_probe_distance(rng: np.random.Generator, probe_range: tuple[int, int] = PROBE_RANGE_M) -> int:
    """The situational-awareness probe's distance: a random integer in ``probe_range`` (m, inclusive)."""
    lo, hi = probe_range
    return int(rng.integers(lo, hi + 1))


def probe_frame(along: Sequence[float], distance: float) -> int | None:
    """Index of the first frame whose distance along the tunnel passes ``distance`` (None if never)."""
    a = np.asarray(along, dtype=float)
    idx = np.nonzero(a > distance)[0]
    return int(idx[0]) if len(idx) else None


@dataclass(frozen=True)
class Step:
    """One step of a session: ``kind`` is ``practice``, ``trial`` or ``questionnaire``.

    Trials carry ``direction``, ``block`` (1-based position of the condition),
    ``position`` (1-based within the block), ``index`` (1-based over the session),
    ``map`` (which of the direction's pre-made maps), ``map_seed`` (the seed of
    that map when it is generated) and ``probe_along_m``.
    """

    kind: str
    condition: str
    device: str | None = None
    duration_s: float | None = None
    direction: str | None = None
    block: int | None = None
    position: int | None = None
    index: int | None = None
    map: int | None = None
    map_seed: int | None = None
    probe_along_m: int | None = None
    instruments: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        d = {k: v for k, v in asdict(self).items() if v is not None and v != ()}
        if self.instruments:
            d["instruments"] = list(self.instruments)
        return d


@dataclass(frozen=True)
class ParticipantPlan:
    """One participant's session: their sequence (row of the design) and ordered steps."""

    participant: int
    sequence: int
    condition_order: tuple[str, ...]
    steps: tuple[Step, ...]

    @property
    def trials(self) -> tuple[Step, ...]:
        """The flights, in the order flown."""
        return tuple(s for s in self.steps if s.kind == "trial")


@dataclass(frozen=True)
class StudyPlan:
    """The whole study: design rows, map seeds and every participant's plan."""

    seed: int
    conditions: tuple[str, ...]
    directions: tuple[str, ...]
    design: str
    direction_order: str
    n_maps: int
    practice_s: float
    sequences: tuple[tuple[str, ...], ...]
    map_seeds: dict[str, tuple[int, ...]]
    participants: tuple[ParticipantPlan, ...]
    probe_range: tuple[int, int] = PROBE_RANGE_M
    notes: tuple[str, ...] = field(default_factory=tuple)

    def trials_frame(self) -> pd.DataFrame:
        """One row per trial: participant, sequence, condition, direction, block, position, index, map, map_seed, probe_along_m."""
        import pandas as pd

        rows = [
            {"participant": p.participant, "sequence": p.sequence, "condition": s.condition,
             "direction": s.direction, "block": s.block, "position": s.position, "index": s.index,
             "map": s.map, "map_seed": s.map_seed, "probe_along_m": s.probe_along_m}
            for p in self.participants for s in p.trials
        ]
        return pd.DataFrame(rows)

    def to_dict(self) -> dict[str, Any]:
        return {
            "format": _FORMAT, "version": _VERSION, "seed": self.seed,
            "conditions": list(self.conditions), "directions": list(self.directions),
            "design": self.design, "direction_order": self.direction_order, "n_maps": self.n_maps,
            "practice_s": self.practice_s, "probe_range_m": list(self.probe_range),
            "sequences": [list(s) for s in self.sequences],
            "map_seeds": {d: list(v) for d, v in self.map_seeds.items()},
            "notes": list(self.notes),
            "participants": [
                {"participant": p.participant, "sequence": p.sequence,
                 "condition_order": list(p.condition_order), "steps": [s.to_dict() for s in p.steps]}
                for p in self.participants
            ],
        }

    @classmethod
    def from_dict(cls, d: Any, source: str = "<dict>") -> StudyPlan:
        """Rebuild a plan from :meth:`to_dict` output; errors name ``source`` and the JSON path."""
        at = [""]  # the JSON path being read, for a value of the wrong type found deeper down
        try:
            return cls._from_dict(d, source, at)
        except DesignError:
            raise
        except (TypeError, ValueError, KeyError, AttributeError, OverflowError) as err:
            raise DesignError(f"{source}: {at[0] or 'plan'}: invalid value ({err})") from None

    @classmethod
    def _from_dict(cls, d: Any, source: str, at: list[str]) -> StudyPlan:
        def need(obj: Any, key: str, path: str) -> Any:
            if not isinstance(obj, dict) or key not in obj:
                raise DesignError(f"{source}: {path}{key}: missing")
            return obj[key]

        if not isinstance(d, dict) or d.get("format") != _FORMAT:
            got = d.get("format") if isinstance(d, dict) else type(d).__name__
            raise DesignError(f"{source}: format: expected {_FORMAT!r}, got {got!r}")
        if d.get("version") != _VERSION:
            raise DesignError(f"{source}: version: expected {_VERSION}, got {d.get('version')!r}")
        conditions = tuple(need(d, "conditions", ""))
        directions = tuple(need(d, "directions", ""))
        step_fields = set(Step.__dataclass_fields__)
        parts = []
        for i, p in enumerate(need(d, "participants", "")):
            at[0] = f"participants[{i}]"
            steps = []
            for j, s in enumerate(need(p, "steps", f"participants[{i}].")):
                where = at[0] = f"participants[{i}].steps[{j}]"
                if not isinstance(s, dict):
                    raise DesignError(f"{source}: {where}: expected an object, got {s!r}")
                unknown = set(s) - step_fields
                if unknown:
                    raise DesignError(f"{source}: {where}.{sorted(unknown)[0]}: unknown field")
                kind = need(s, "kind", where + ".")
                if kind not in ("practice", "trial", "questionnaire"):
                    raise DesignError(f"{source}: {where}.kind: expected practice, trial or questionnaire, got {kind!r}")
                cond = need(s, "condition", where + ".")
                if cond not in conditions:
                    raise DesignError(f"{source}: {where}.condition: expected one of {list(conditions)}, got {cond!r}")
                if kind == "trial":
                    dirn = need(s, "direction", where + ".")
                    if dirn not in directions:
                        raise DesignError(f"{source}: {where}.direction: expected one of {list(directions)}, got {dirn!r}")
                    pr = need(s, "probe_along_m", where + ".")
                    if not isinstance(pr, int) or isinstance(pr, bool):
                        raise DesignError(f"{source}: {where}.probe_along_m: expected an integer, got {pr!r}")
                    for key in _TRIAL_INTS:  # every trial has them: the runner and the readers use each
                        need(s, key, where + ".")
                _check_step_values(s, f"{source}: {where}")
                s = dict(s)
                s["instruments"] = tuple(s.get("instruments", ()))
                steps.append(Step(**s))
            at[0] = f"participants[{i}]"
            parts.append(ParticipantPlan(int(need(p, "participant", f"participants[{i}].")),
                                         int(need(p, "sequence", f"participants[{i}].")),
                                         tuple(need(p, "condition_order", f"participants[{i}].")), tuple(steps)))
        return cls(
            seed=int(need(d, "seed", "")), conditions=conditions, directions=directions,
            design=str(need(d, "design", "")), direction_order=str(need(d, "direction_order", "")),
            n_maps=int(need(d, "n_maps", "")), practice_s=float(need(d, "practice_s", "")),
            sequences=tuple(tuple(s) for s in need(d, "sequences", "")),
            map_seeds={k: tuple(int(x) for x in v) for k, v in need(d, "map_seeds", "").items()},
            participants=tuple(parts),
            probe_range=tuple(d.get("probe_range_m", PROBE_RANGE_M)),  # type: ignore[arg-type]
            notes=tuple(d.get("notes", ())),
        )


_TRIAL_INTS = ("block", "position", "index", "map", "map_seed")
_MAX_SEED = 2**63 - 1


def _check_step_values(s: dict[str, Any], where: str) -> None:
    """Each step field present has the type and range the runner needs (one line naming field and value)."""
    for key in ("block", "position", "index", "map", "map_seed", "probe_along_m"):
        if key not in s or (s[key] is None and s.get("kind") != "trial"):
            continue
        v = s[key]
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= _MAX_SEED:
            raise DesignError(f"{where}.{key}: expected an integer 0..2^63-1, got {v!r}")
    if "duration_s" in s and s["duration_s"] is not None:
        v = s["duration_s"]
        if isinstance(v, bool) or not isinstance(v, int | float) or not (math.isfinite(v) and v > 0):
            raise DesignError(f"{where}.duration_s: expected seconds > 0, got {v!r}")
    for key in ("device",):
        if key in s and s[key] is not None and not isinstance(s[key], str):
            raise DesignError(f"{where}.{key}: expected a string, got {s[key]!r}")
    inst = s.get("instruments", [])
    if not isinstance(inst, list) or not all(isinstance(x, str) for x in inst):
        raise DesignError(f"{where}.instruments: expected a list of names, got {inst!r}")


def _assign(n: int, n_seq: int, rng: np.random.Generator) -> list[int]:
    """Sequence index per participant: consecutive blocks of ``n_seq`` participants each take every sequence once."""
    out: list[int] = []
    while len(out) < n:
        out.extend(int(x) for x in rng.permutation(n_seq))
    return out[:n]


_EXHAUSTIVE = 4096  # search every offset assignment of a group up to this many candidates


def _sq_dev(counts: np.ndarray) -> float:
    """Sum of squared deviations of each row of ``counts`` from its mean (0 = perfectly even)."""
    c = counts.reshape(counts.shape[0], -1) if counts.ndim > 1 else counts[None, :]
    return float(((c - c.mean(axis=1, keepdims=True)) ** 2).sum())


def _balanced_offsets(
    positions: list[list[int]], n_values: int, score_counts: Any, rng: np.random.Generator, group_size: int
) -> list[int]:
    """Offsets (0..n_values-1) per participant, chosen group by group to keep the cumulative counts even.

    ``positions[p]`` is participant ``p``'s block position of each condition (by
    condition index).  ``score_counts(pos, offset)`` gives one participant's count
    array for an offset; the offsets of each group (one participant per design row,
    in assignment order) minimise the imbalance of the counts so far plus the
    group's.  Exhaustive for small groups, else seeded random candidates; ties go to
    the first candidate in a seeded order, so the plan stays deterministic by seed.
    """
    import itertools

    out: list[int] = []
    total = None
    n = len(positions)
    size = max(1, n_values)
    while len(out) < n:
        group = list(range(len(out), min(n, len(out) + group_size)))
        g = len(group)
        per = [[score_counts(positions[p], o) for o in range(n_values)] for p in group]
        if total is None:
            total = np.zeros_like(per[0][0], dtype=float)
        if n_values ** g <= _EXHAUSTIVE:
            cands = [list(c) for c in itertools.product(range(n_values), repeat=g)]
            order = rng.permutation(len(cands))
            cands = [cands[i] for i in order]
        else:
            base = [i % size for i in range(g)]
            cands = [list(rng.permutation(base)) for _ in range(2000)]
        best, best_cost = None, np.inf
        for c in cands:
            acc = total.copy()
            for j, o in enumerate(c):
                acc += per[j][o]
            cost = _sq_dev(acc) + _sq_dev(np.bincount(np.asarray(out + c, dtype=int), minlength=n_values).astype(float))
            if cost < best_cost - 1e-12:
                best, best_cost = c, cost
        assert best is not None
        for j, o in enumerate(best):
            total += per[j][o]
        out.extend(int(o) for o in best)
    return out


def make_plan(
    n_participants: int = 12,
    *,
    seed: int = 0,
    conditions: Sequence[str] = CONDITIONS,
    directions: Sequence[str] = DIRECTIONS,
    design: str = "williams",
    direction_order: str = "latin",
    n_maps: int = 3,
    maps: str = "balanced",
    map_seeds: dict[str, Sequence[int]] | None = None,
    practice_s: float = 300.0,
    probe_range: tuple[int, int] = PROBE_RANGE_M,
) -> StudyPlan:
    """Plan a study of ``n_participants``; deterministic by ``seed``.

    ``design``: ``"williams"`` (default: carry-over balanced, all 6 orders for 3
    conditions, each condition follows each other equally often) or ``"latin"``
    (the paper's k x k Latin square).  Participants take the design's rows in
    shuffled blocks, so with 12 participants and Williams each order has 2.
    ``direction_order`` within a condition: ``"latin"`` (default: rows of a Latin
    square of directions, one per block, so each participant flies every direction
    at every position once; the row offset of each participant is chosen so that
    every condition sees every direction at every position as evenly as possible),
    ``"fixed"`` (as listed) or ``"random"``.
    ``maps``: ``"balanced"`` (default: participant ``p`` flies map
    ``(condition index + offset_p) mod n_maps`` in every direction, the offsets
    chosen so that every condition flies every map, and every block position sees
    every map, as evenly as possible; with ``n_maps >= len(conditions)`` nobody flies
    a map twice in a direction) or ``"random"`` (a random permutation per
    participant and direction, the earlier behaviour).  ``map_seeds`` overrides the
    seeds of the maps (per direction, ``n_maps`` each), for example maps drawn within
    a difficulty band (:func:`banded_map_seeds`).
    """
    if isinstance(n_participants, bool) or not isinstance(n_participants, int | np.integer) or n_participants < 1:
        raise DesignError(f"n_participants: expected an integer >= 1, got {n_participants!r}")
    conditions = _check_levels("conditions", conditions)
    directions = _check_levels("directions", directions)
    if design not in ("latin", "williams"):
        raise DesignError(f"design: expected 'latin' or 'williams', got {design!r}")
    if direction_order not in ("fixed", "latin", "random"):
        raise DesignError(f"direction_order: expected 'fixed', 'latin' or 'random', got {direction_order!r}")
    if maps not in ("balanced", "random"):
        raise DesignError(f"maps: expected 'balanced' or 'random', got {maps!r}")
    if isinstance(n_maps, bool) or not isinstance(n_maps, int) or n_maps < 1:
        raise DesignError(f"n_maps: expected an integer >= 1, got {n_maps!r}")
    if not (np.isfinite(practice_s) and practice_s >= 0):
        raise DesignError(f"practice_s: expected a number >= 0, got {practice_s!r}")
    lo, hi = (int(probe_range[0]), int(probe_range[1]))
    if not (0 <= lo <= hi):
        raise DesignError(f"probe_range: expected 0 <= low <= high, got {probe_range!r}")
    seed = int(seed)
    rng = np.random.default_rng([seed, 0x5D])
    sequences = latin_square(conditions, rng) if design == "latin" else williams_design(conditions, rng)
    dir_square = latin_square(directions, rng)
    if map_seeds is None:
        seeds_by_dir = {d: tuple(_derive(seed, 1, i, m) for m in range(n_maps)) for i, d in enumerate(directions)}
    else:
        seeds_by_dir = {}
        for d in directions:
            got = tuple(int(x) for x in map_seeds.get(d, ()))
            if len(got) != n_maps:
                raise DesignError(f"map_seeds.{d}: expected {n_maps} seeds, got {len(got)}")
            seeds_by_dir[d] = got
    assignment = _assign(n_participants, len(sequences), rng)
    k, kd = len(conditions), len(directions)
    # block position of each condition, per participant
    positions = [[sequences[assignment[p]].index(c) for c in conditions] for p in range(n_participants)]
    orng = np.random.default_rng([seed, 0x5F])

    def map_counts(pos: list[int], o: int) -> np.ndarray:
        # rows: condition x map, then block position x map
        cm = np.zeros((k, n_maps))
        bm = np.zeros((k, n_maps))
        for ci in range(k):
            m = (ci + o) % n_maps
            cm[ci, m] += 1
            bm[pos[ci], m] += 1
        return np.concatenate([cm, bm])

    def dir_counts(pos: list[int], o: int) -> np.ndarray:
        # condition x square row used in that condition's block
        cr = np.zeros((k, kd))
        for ci in range(k):
            cr[ci, (o + pos[ci]) % kd] += 1
        return cr

    map_offset = _balanced_offsets(positions, n_maps, map_counts, orng, len(sequences)) if maps == "balanced" else None
    dir_offset = _balanced_offsets(positions, kd, dir_counts, orng, len(sequences)) if direction_order == "latin" else None
    map_perm = {d: [int(x) for x in orng.permutation(n_maps)] for d in directions}  # relabel maps per direction
    parts = []
    for p in range(n_participants):
        prng = np.random.default_rng([seed, 0x5E, p])
        order = sequences[assignment[p]]
        pmaps: dict[str, list[int]] = {}
        for d in directions:
            if map_offset is not None:
                pmaps[d] = [map_perm[d][(ci + map_offset[p]) % n_maps] for ci in range(k)]
            elif n_maps >= k:
                pmaps[d] = [int(x) for x in prng.permutation(n_maps)[:k]]
            else:
                pmaps[d] = [int(x) for x in prng.integers(0, n_maps, k)]
        steps: list[Step] = []
        index = 0
        for b, cond in enumerate(order):
            if direction_order == "fixed":
                dirs = directions
            elif direction_order == "latin":
                assert dir_offset is not None
                dirs = dir_square[(dir_offset[p] + b) % kd]
            else:
                dirs = tuple(directions[i] for i in prng.permutation(kd))
            steps.append(Step("practice", cond, device=DEVICES.get(cond), duration_s=float(practice_s), block=b + 1))
            ci = conditions.index(cond)
            for pos, d in enumerate(dirs):
                index += 1
                m = pmaps[d][ci]
                steps.append(Step("trial", cond, device=DEVICES.get(cond), direction=d, block=b + 1,
                                  position=pos + 1, index=index, map=m, map_seed=seeds_by_dir[d][m],
                                  probe_along_m=draw_probe_distance(prng, (lo, hi))))
            steps.append(Step("questionnaire", cond, block=b + 1, instruments=QUESTIONNAIRES))
        parts.append(ParticipantPlan(p + 1, assignment[p] + 1, tuple(order), tuple(steps)))
    notes = (
        "condition order: rows of a " + ("Latin square" if design == "latin" else "Williams design")
        + ", participants assigned to rows in shuffled blocks",
        f"direction order within a condition: {direction_order}",
        "maps: " + ("balanced (map = condition index + participant offset, offsets evened out)"
                    if maps == "balanced" else "a random choice per participant"),
        "probe: the simulation pauses the first time the distance along the tunnel passes probe_along_m",
    )
    return StudyPlan(seed, conditions, directions, design, direction_order, n_maps, float(practice_s),
                     sequences, seeds_by_dir, tuple(parts), (lo, hi), notes)


def balance_table(plan: StudyPlan) -> pd.DataFrame:
    """Counts of each condition (rows) at each block position (columns): equal counts mean a balanced order."""
    import pandas as pd

    k = len(plan.conditions)
    counts = np.zeros((k, k), dtype=int)
    for p in plan.participants:
        for b, c in enumerate(p.condition_order):
            counts[plan.conditions.index(c), b] += 1
    return pd.DataFrame(counts, index=list(plan.conditions), columns=[f"block{b + 1}" for b in range(k)])


def balance_report(plan: StudyPlan) -> dict[str, pd.DataFrame]:
    """Every count the design balances, as tables (equal counts in a table = balanced).

    * ``condition_block``: condition x block position (:func:`balance_table`);
    * ``carry_over``: condition flown (rows) x the condition flown just before it;
    * ``direction_position``: direction x position within a block;
    * ``condition_direction_position``: (condition, direction) x position within the block;
    * ``map_<direction>``: condition x map of that direction;
    * ``map_block_<direction>``: block position x map of that direction;
    * ``map_repeats``: per direction, how many participants fly one of its maps more than once.
    """
    import pandas as pd

    conds, dirs = list(plan.conditions), list(plan.directions)
    k = len(conds)
    out: dict[str, pd.DataFrame] = {"condition_block": balance_table(plan)}
    carry = np.zeros((k, k), dtype=int)
    for p in plan.participants:
        for a, b in zip(p.condition_order, p.condition_order[1:], strict=False):
            carry[conds.index(b), conds.index(a)] += 1
    out["carry_over"] = pd.DataFrame(carry, index=conds, columns=[f"after {c}" for c in conds])
    tf = plan.trials_frame()
    if len(tf):
        out["direction_position"] = pd.crosstab(tf["direction"], tf["position"]).reindex(dirs, fill_value=0)
        cdp = pd.crosstab([tf["condition"], tf["direction"]], tf["position"])
        out["condition_direction_position"] = cdp
        repeats = {}
        for d in dirs:
            sub = tf[tf["direction"] == d]
            out[f"map_{d}"] = (pd.crosstab(sub["condition"], sub["map"])
                               .reindex(index=conds, columns=range(plan.n_maps), fill_value=0))
            out[f"map_block_{d}"] = (pd.crosstab(sub["block"], sub["map"])
                                     .reindex(columns=range(plan.n_maps), fill_value=0))
            dup = sub.groupby("participant")["map"].apply(lambda s: s.duplicated().any())
            repeats[d] = int(dup.sum())
        out["map_repeats"] = pd.DataFrame({"participants": repeats}).T
    return out


def _spread(df: pd.DataFrame) -> int:
    a = df.to_numpy(dtype=float)
    return int(np.nanmax(a) - np.nanmin(a)) if a.size else 0


def balance_text(plan: StudyPlan) -> str:
    """The balance a plan achieved, in words and tables (what ``study design`` prints)."""
    rep = balance_report(plan)
    n = len(plan.participants)
    lines = [f"{n} participants, {plan.design} condition orders ({len(plan.sequences)} sequences), "
             f"direction order {plan.direction_order}, {plan.n_maps} maps per direction"]

    def verdict(df: pd.DataFrame, what: str, values: np.ndarray | None = None) -> None:
        a = df.to_numpy() if values is None else values
        s = int(a.max() - a.min()) if a.size else 0
        lines.append(f"- {what}: {'balanced' if s == 0 else f'counts differ by up to {s}'}")
        lines.append("  " + df.to_string().replace("\n", "\n  "))

    verdict(rep["condition_block"], "condition x block position")
    carry = rep["carry_over"]
    off = carry.to_numpy()[~np.eye(len(plan.conditions), dtype=bool)]
    verdict(carry, "carry-over (each condition just after each other)", off)
    if "direction_position" in rep:
        verdict(rep["direction_position"], "direction x position within a block")
        s = _spread(rep["condition_direction_position"])
        lines.append(f"- direction position within each condition: "
                     f"{'balanced' if s == 0 else f'counts differ by up to {s}'}")
        for d in plan.directions:
            verdict(rep[f"map_{d}"], f"{d}: condition x map")
            s = _spread(rep[f"map_block_{d}"])
            lines.append(f"- {d}: map x block position: {'balanced' if s == 0 else f'counts differ by up to {s}'}")
        rp = rep["map_repeats"]
        total = int(rp.to_numpy().sum())
        lines.append("- participants flying a map twice in a direction: "
                     + ("none" if total == 0 else ", ".join(f"{d} {int(rp[d].iloc[0])}" for d in rp.columns)))
    return "\n".join(lines)


def save_plan(plan: StudyPlan, path: str | Path) -> Path:
    """Write ``plan`` as JSON."""
    path = Path(path)
    replace_text(path, json.dumps(plan.to_dict(), indent=1) + "\n")
    return path


def load_plan(path: str | Path) -> StudyPlan:
    """Read a plan written by :func:`save_plan`; errors name the file and the JSON path."""
    from aerohaptix._limits import InputTooLarge, parse_json, read_text

    path = Path(path)
    try:
        data = parse_json(read_text(path))
    except FileNotFoundError:
        raise
    except json.JSONDecodeError as exc:
        raise DesignError(f"{path}: not JSON ({exc.msg} at line {exc.lineno})") from None
    except (InputTooLarge, UnicodeDecodeError) as exc:
        raise DesignError(f"{path}: not a plan: {exc}") from None
    except OSError as exc:
        raise DesignError(f"{path}: cannot read ({exc.strerror or exc})") from None
    return StudyPlan.from_dict(data, source=str(path))
