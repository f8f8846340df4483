"""The situational-awareness probe: the ground truth at the pause, the sector answer and its scores.

At the plan's distance along the tunnel the flight freezes and the view blanks;
the participant marks the *sectors* around the drone in which they believe there
are obstacles (body frame: eight 45-degree sectors around the drone, seen from
above, plus ``above`` and ``below``).  The answer is scored against what was true
at the pause (:func:`probe_truth`):

* each obstacle near the drone (within ``radius``) is **visual** when it was on
  the camera image (:class:`aerohaptix.sim.world.Camera`), else **haptic** when
  the feedback rendered it at that moment (vibration: MultiCBF gave it a level of
  at least 1 and its actuator was among those left on; force: it was an active
  row of the global QP and the force was not zero), else **unperceived**;
* a chosen sector scores **visual** when it holds a visual obstacle, else
  **haptic** when it holds a haptic one, else it is a **false report**;
* ``sa_visual`` / ``sa_haptic`` are the numbers of sectors scored visual /
  haptic.  A sector counts once however many obstacles it holds (the answer
  says "there is something there", not how many).  An obstacle both seen and
  felt counts as visual: the paper's haptic obstacles were "not seen but
  perceived through haptic feedback".

Why sectors and not clicked positions: the vest tells a direction, not a
distance, and its directions are coarse (the perceptual study's pointing
errors are tens of degrees), so a sector asks for what the senses gave; it
makes the scoring a plain look-up with no distance tolerance to tune; and a
participant answers it in a few seconds, which keeps a frozen-flight probe
short (SAGAT's rule).  The tunnel walls are not obstacles and are never scored.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

__all__ = [
    "CATEGORIES",
    "SECTORS",
    "ProbeError",
    "ProbeScore",
    "ProbeTruth",
    "TruthObstacle",
    "orientation",
    "probe_truth",
    "rendered_obstacles",
    "score_probe",
    "sector_of",
]

#: body-frame sectors: eight around the drone seen from above (counter-clockwise from the front), above, below
SECTORS: tuple[str, ...] = ("front", "front-left", "left", "back-left", "back", "back-right", "right",
                            "front-right", "above", "below")
#: the category of an obstacle at the pause
CATEGORIES: tuple[str, ...] = ("visual", "haptic", "unperceived")
_ELEVATION = math.radians(45.0)


#: per tunnel: the sector that is "ahead" in the tunnel (the flying direction) and "behind" (passed)
_AHEAD: dict[str, tuple[str, str]] = {"forward": ("front", "back"), "right": ("right", "left"),
                                      "upward": ("above", "below")}
_ORIENTATION_TEXT: dict[str, str] = {
    "forward": "In this tunnel you fly forward, the way the camera looks: obstacles ahead of you in the tunnel "
               "are in front of the drone, those you have passed are behind it.",
    "right": "In this tunnel you fly to the drone's right: the camera looks at the side wall of the tunnel. "
             "Obstacles ahead of you in the tunnel are on the drone's right, those you have passed are on its left.",
    "upward": "In this tunnel you fly upward: the camera looks at the side wall of the tunnel. Obstacles ahead "
              "of you in the tunnel are above the drone, those you have passed are below it.",
}


def orientation(direction: str) -> dict[str, str]:
    """What the probe page tells a participant flying ``direction``: sectors are the drone's, not the tunnel's.

    The sectors are relative to the drone's heading, which is where the camera looks
    (the figure's top); only in the forward tunnel is that also the flying
    direction.  Returns ``{"ahead", "behind", "text", "figure"}`` (``ahead``: the
    sector the tunnel continues in).
    """
    if direction not in _AHEAD:
        raise ProbeError(f"direction: expected one of {', '.join(_AHEAD)}, got {direction!r}", field="direction",
                         value=direction)
    ahead, behind = _AHEAD[direction]
    return {"ahead": ahead, "behind": behind, "text": _ORIENTATION_TEXT[direction],
            "figure": "Seen from above: the top of the figure is the drone's front, where the camera looks."}


class ProbeError(ValueError):
    """A probe answer or truth record that does not fit (names the field and value)."""

    def __init__(self, message: str, *, field: str | None = None, value: Any = None) -> None:
        super().__init__(message)
        self.field = field
        self.value = value


def sector_of(offset_body: Sequence[float]) -> str:
    """The sector of a body-frame (FLU) offset: ``above``/``below`` beyond 45 deg elevation, else by bearing."""
    x, y, z = (float(c) for c in offset_body)
    horiz = math.hypot(x, y)
    if math.atan2(z, horiz) > _ELEVATION:
        return "above"
    if math.atan2(z, horiz) < -_ELEVATION:
        return "below"
    bearing = math.degrees(math.atan2(y, x)) % 360.0  # 0 = front, 90 = left
    return SECTORS[int(((bearing + 22.5) % 360.0) // 45.0)]


@dataclass(frozen=True)
class TruthObstacle:
    """One scene obstacle near the drone at the pause."""

    index: int
    name: str
    sector: str
    distance_m: float
    visible: bool
    rendered: bool

    @property
    def category(self) -> str:
        """``visual`` if seen, else ``haptic`` if the feedback rendered it, else ``unperceived``."""
        return "visual" if self.visible else "haptic" if self.rendered else "unperceived"


@dataclass(frozen=True)
class ProbeTruth:
    """What was true at the pause: position, heading, condition and the obstacles near the drone."""

    t: float
    along: float
    q: tuple[float, float, float]
    yaw: float
    condition: str
    radius_m: float
    obstacles: tuple[TruthObstacle, ...]

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["obstacles"] = [dict(asdict(o), category=o.category) for o in self.obstacles]
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ProbeTruth:
        obs = tuple(TruthObstacle(int(o["index"]), str(o["name"]), str(o["sector"]), float(o["distance_m"]),
                                  bool(o["visible"]), bool(o["rendered"])) for o in d["obstacles"])
        return cls(float(d["t"]), float(d["along"]), tuple(float(c) for c in d["q"]), float(d["yaw"]),  # type: ignore[arg-type]
                   str(d["condition"]), float(d["radius_m"]), obs)


@dataclass(frozen=True)
class ProbeScore:
    """The scored answer: per chosen sector its category; the counts; the obstacles not reported."""

    sectors: dict[str, str]
    sa_visual: int
    sa_haptic: int
    false_reports: int
    missed_visual: int
    missed_haptic: int

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def _check_sectors(sectors: Iterable[Any]) -> list[str]:
    out: list[str] = []
    for s in sectors:
        if s not in SECTORS:
            raise ProbeError(f"probe answer: field 'sectors': unknown sector {s!r} (known: {', '.join(SECTORS)})",
                             field="sectors", value=s)
        if s in out:
            raise ProbeError(f"probe answer: field 'sectors': {s!r} given twice", field="sectors", value=s)
        out.append(s)
    return out


def score_probe(truth: ProbeTruth, sectors: Iterable[str]) -> ProbeScore:
    """Score the chosen ``sectors`` against ``truth`` by the rule in the module docstring."""
    chosen = _check_sectors(sectors)
    rank = {"visual": 0, "haptic": 1, "unperceived": 2}
    best: dict[str, str] = {}
    for o in truth.obstacles:
        c = o.category
        if o.sector not in best or rank[c] < rank[best[o.sector]]:
            best[o.sector] = c
    scored = {s: (best[s] if best.get(s) in ("visual", "haptic") else "false") for s in chosen}
    missed = {c: sum(1 for s, b in best.items() if b == c and s not in chosen) for c in ("visual", "haptic")}
    return ProbeScore(scored, sum(v == "visual" for v in scored.values()), sum(v == "haptic" for v in scored.values()),
                      sum(v == "false" for v in scored.values()), missed["visual"], missed["haptic"])


def _rendered_rows(condition: str, state: Any, u_ref: np.ndarray, obstacles: Any, preset: str, layout: Any) -> set[int]:
    """Rows of ``obstacles`` the condition's feedback rendered for this state and stick (see module doc)."""
    from aerohaptix.cbf import GlobalCBF, MultiCBF, force_feedback, get_preset

    feedback = {"FSC": "force", "FSA": "force", "VSC": "vibration", "VSA": "vibration"}.get(condition)
    if feedback == "vibration":
        fb = MultiCBF(layout, preset).render(state, u_ref, obstacles)
        on = np.asarray(fb.levels) > 0
        return {int(r) for r in np.nonzero(np.asarray(fb.level) >= 1)[0]
                if 0 <= int(fb.actuator[r]) < len(on) and on[int(fb.actuator[r])]}
    if feedback == "force":
        pre = get_preset(preset)
        res = GlobalCBF(pre.name).solve(state, u_ref, obstacles)
        f = force_feedback(res.u_safe, u_ref, state.yaw, gain=pre.force_gain, axes="paper", limit=pre.force_limit)
        return {int(r) for r in res.active} if np.linalg.norm(f) > 0 else set()
    return set()


def rendered_obstacles(scene: Any, q: Sequence[float], v: Sequence[float], yaw: float, u_ref: Sequence[float],
                       condition: str, *, preset: str = "paper", layout: Any = "aerohaptix-32") -> set[int]:
    """Indices (``scene.obstacles``) of the obstacles the condition's feedback renders for this state and stick."""
    from aerohaptix.cbf import State

    if isinstance(layout, str):
        from aerohaptix.vest import builtin_layout, load_layout

        try:
            layout = builtin_layout(layout)
        except (KeyError, ValueError):
            layout = load_layout(layout)
    cbf_obs = scene.to_cbf(preset)
    q_a, v_a, u_a = (np.asarray(x, dtype=float) for x in (q, v, u_ref))
    rows = _rendered_rows(condition, State(q_a, v_a, float(yaw)), u_a, cbf_obs, preset, layout)
    index_of = {o.name: i for i, o in enumerate(scene.obstacles)}
    names = list(cbf_obs.names or [])
    return {index_of[names[r]] for r in rows if r < len(names) and names[r] in index_of}


def probe_truth(
    scene: Any,
    q: Sequence[float],
    v: Sequence[float],
    yaw: float,
    u_ref: Sequence[float],
    condition: str,
    *,
    t: float = 0.0,
    preset: str = "paper",
    layout: Any = "aerohaptix-32",
    camera: Any = None,
    radius: float = 10.0,
    visible: Sequence[bool] | None = None,
    rendered: Iterable[int] | None = None,
) -> ProbeTruth:
    """The ground truth at the pause for a drone at ``q``/``v``/``yaw`` with stick ``u_ref`` (world, m/s^2).

    ``visible`` (per scene obstacle) defaults to :class:`aerohaptix.sim.world.Camera`
    with ``camera`` (:class:`CameraParams`); ``rendered`` (scene obstacle indices)
    defaults to what the condition's feedback renders for this state and stick.
    Obstacles within ``radius`` m (centre distance) or visible are listed.
    """
    from aerohaptix.sim.world import Camera, yaw_rotation

    q_a, v_a, u_a = (np.asarray(x, dtype=float) for x in (q, v, u_ref))
    obs = scene.obstacles
    if visible is None:
        visible = Camera(scene, camera).visible(q_a, float(yaw))
    vis = np.asarray(visible, dtype=bool)
    if vis.shape != (len(obs),):
        raise ProbeError(f"probe truth: field 'visible': expected {len(obs)} flags, got shape {vis.shape}",
                         field="visible", value=vis.shape)
    if rendered is None:
        rendered = rendered_obstacles(scene, q_a, v_a, yaw, u_a, condition, preset=preset, layout=layout)
    rend = set(int(i) for i in rendered)
    rot = yaw_rotation(float(yaw))
    out = []
    for i, o in enumerate(obs):
        off = np.asarray(o.center, dtype=float) - q_a
        dist = float(np.linalg.norm(off))
        if dist > radius and not vis[i] and i not in rend:
            continue
        body = rot.T @ off
        out.append(TruthObstacle(i, o.name, sector_of(body), dist, bool(vis[i]), i in rend))
    return ProbeTruth(float(t), float(scene.along(q_a)), tuple(float(c) for c in q_a), float(yaw), condition,  # type: ignore[arg-type]
                      float(radius), tuple(out))
