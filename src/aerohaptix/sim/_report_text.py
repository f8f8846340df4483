"""The demo report's words: what every column means and how to read the results.

Kept apart from the drawing code in :mod:`aerohaptix.sim.report`.  The test suite
checks that every column the table shows has a definition here.
"""

from __future__ import annotations

import html
from collections.abc import Sequence
from typing import Any

__all__ = ["COLUMNS", "columns_html", "reading_html"]

COLUMNS: dict[str, str] = {
    "flight": "The flight's key, <code>direction_condition</code>: the stem of its files.",
    "direction": "The tunnel's direction of flight: forward (+x), right (+y) or upward (+z); "
                 "each direction is its own generated scene.",
    "condition": "Feedback condition: NA no feedback (gamepad); FSC force feedback from the "
                 "global CBF on a Falcon hand device; VSC vibrotactile feedback on the vest from "
                 "MultiCBF (the paper's system, gamepad); FSA / VSA the authors' variants where "
                 "the vehicle also flies the safe command.",
    "scene": "The generated scene's name (tunnel, obstacles, seed).",
    "trial_seed": "Seed of the trial: the simulated operator's noise and reaction times.",
    "distance_m": "Path length flown in the cropped flight (m): from the first non-zero command "
                  "to reaching the goal line (or the end of the log).",
    "duration_s": "Time of the cropped flight (s).",
    "collision_events": "Collisions as the paper counts them: contact with a new object, or with "
                        "the same object again after a gap of more than 1 s.",
    "collided_frames": "Frames (50 per second) in contact with an obstacle or a wall; one long "
                       "scrape is one event but many frames.",
    "input_disagreement": "Mean of |u_safe - u_ref| over the cropped flight (m/s²): how much the "
                          "MultiCBF's safe command differed from what the operator asked. Lower "
                          "means the operator flew as the safety filter wanted, which is what the "
                          "feedback is meant to teach.",
    "input_disagreement_median": "Median of |u_safe - u_ref| per frame (m/s²): robust to a few "
                                 "large corrections.",
    "input_disagreement_trim10": "10 % trimmed mean of |u_safe - u_ref| (m/s²): the mean after "
                                 "cutting the largest and the smallest 10 % of frames "
                                 "(scipy.stats.trim_mean).",
    "contact_episodes": "Contacts counted by episode: collided frames less than 1 s apart are one "
                        "episode, whatever the object (a drone wedged between two bars, touching one "
                        "then the other, is one episode but many of the paper's events).",
    "collided_s": "Time in contact with an obstacle or a wall (s).",
    "input_disagreement_bounded": "The study's primary disagreement measure: the mean of "
                                  "min(|u_safe - u_ref|, 20 m/s²) per frame, each frame capped at what "
                                  "the vehicle can deliver (max speed / tau), so one numerically wild "
                                  "frame cannot decide the mean.",
    "authority_frames": "Frames whose |u_safe - u_ref| exceeds the vehicle's authority (20 m/s², "
                        "max speed / tau): corrections the vehicle could not have flown.",
    "barrier_frames": "Frames whose position lies inside an obstacle's inflated CBF barrier "
                      "(h &lt; 0, the walls' planes excluded) of the scene's preset; -1 when not "
                      "computed. Inside the barrier means closer than the safety margin, even "
                      "without contact.",
    "mean_speed_mps": "distance_m / duration_s (m/s).",
    "completed": "Whether the drone reached the goal line at the end of the tunnel.",
    "frames": "Frames in the cropped flight.",
}


def columns_html(columns: Sequence[str]) -> str:
    """A definition list of ``columns`` (raises KeyError naming an undefined column)."""
    missing = [c for c in columns if c not in COLUMNS]
    if missing:
        raise KeyError(f"report columns without a definition: {missing}")
    items = "".join(f"<dt><code>{html.escape(c)}</code></dt><dd>{COLUMNS[c]}</dd>" for c in columns)
    return ('<details open><summary><b>What the columns mean</b></summary>'
            f'<dl class="columns">{items}</dl></details>')


def reading_html(table: Any) -> str:
    """A short, plain reading of the table: what one simulated flight per cell can and cannot show.

    States it when a result goes against the paper (VSC with fewer collisions than NA).
    """
    lines = ["<p><b>Reading the results.</b> Each cell of the table is <em>one</em> simulated "
             "flight of one simulated operator in one generated tunnel. One flight cannot show "
             "that a condition is better: the number of collisions of a single flight varies a "
             "lot with the operator's noise and the scene. The paper's claims rest on 10 "
             "participants x repeated trials and an RM-ANOVA; run "
             "<code>aerohaptix study simulate</code> for many simulated participants and "
             "<code>aerohaptix study analyse</code> for the statistics.</p>"]
    notes = []
    if {"direction", "condition", "collision_events"} <= set(table.columns):
        for d, g in table.groupby("direction", sort=False):
            by = dict(zip(g["condition"], g["collision_events"], strict=False))
            if "NA" in by and "VSC" in by:
                na, vsc = int(by["NA"]), int(by["VSC"])
                if vsc > na:
                    notes.append(f"{html.escape(str(d))} tunnel: VSC had <b>more</b> collision "
                                 f"events than NA ({vsc} vs {na}), the opposite of the paper "
                                 "(which found fewer collisions with vibrotactile feedback). In "
                                 "this one flight it is not evidence either way; see the flight's "
                                 "levels and replay for where the contacts happened.")
                elif vsc < na:
                    notes.append(f"{html.escape(str(d))} tunnel: VSC had fewer collision events "
                                 f"than NA ({vsc} vs {na}), the paper's direction.")
                else:
                    notes.append(f"{html.escape(str(d))} tunnel: VSC and NA had the same number "
                                 f"of collision events ({na}).")
    if notes:
        lines.append("<ul>" + "".join(f"<li>{n}</li>" for n in notes) + "</ul>")
    lines.append("<p>The level heat maps show what was sent to the vest; NA and FSC send "
                 "nothing to the vest, so their maps are empty (light grey) by design.</p>")
    return "".join(lines)
