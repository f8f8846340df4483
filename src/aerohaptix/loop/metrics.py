"""Per-trial metrics, computed as the authors computed them (pure, no I/O).

* Cropping: from the first frame with a non-zero command to the first frame past
  the goal (``goal`` metres along the tunnel); a flight that never gets there is
  cropped at its last frame and reported with ``completed = False``.
* Distance travelled: sum of |delta q| over the cropped frames.
* Collision events: a collided frame starts a new event when it is the first,
  when more than ``gap`` seconds (1 s) passed since the previous collided frame,
  or when the collided object changed.  Collided frames are counted too.
* Input disagreement: mean over the cropped frames of |u_safe - u_ref| of the
  global CBF, in every condition (NA included).

Contacts counted as a person would count them (ours):

* ``contact_episodes``: collided frames less than ``gap`` seconds (1 s) apart
  belong to one episode, whatever the object: a drone wedged between two bars
  that alternates between them frame to frame is one episode, where the
  authors' rule counts every switch as an event;
* ``collided_s``: the time spent in contact (each collided frame held until the
  next frame).

Physically bounded disagreement (ours; the primary disagreement measure, fixed
before the held-out runs, docs/study.md):

* ``authority_frames``: cropped frames with |u_safe - u_ref| above the vehicle's
  authority (``authority``, m/s^2: its speed limit over its velocity time
  constant, 5 / 0.25 = 20 for the simulated vehicle), corrections it cannot
  deliver;
* ``input_disagreement_bounded``: the mean of min(|u_safe - u_ref|, authority),
  the authors' mean with each frame capped at what the vehicle can do.

Robust companions (ours, not the authors'), reported beside the mean because
one frame can dominate it: deep inside an inflated power-form barrier the
barrier's gradient vanishes and |u_safe - u_ref| can reach 10^4 m/s^2 in a
frame the solver calls optimal.

* ``input_disagreement_median``: the median over the cropped frames;
* ``input_disagreement_trim10``: the 10 % trimmed mean (10 % of the frames cut
  at each end, as ``scipy.stats.trim_mean(x, 0.1)``);
* ``barrier_frames``: cropped frames with the drone inside an obstacle's inflated
  barrier (h < 0 for a box, sphere or cylinder barrier; the walls' planes, moved
  1 m in, do not count).  Needs the scene's barriers (``barrier=``); -1 without.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import pandas as pd

from aerohaptix.cbf.presets import AUTHORITY

__all__ = [
    "METRIC_NAMES",
    "compute_metrics",
    "AUTHORITY",
    "count_collision_events",
    "count_contact_episodes",
    "crop_indices",
    "inside_barrier",
    "metrics_from_arrays",
    "trimmed_mean",
]

METRIC_NAMES: tuple[str, ...] = (
    "distance_m",
    "duration_s",
    "collision_events",
    "collided_frames",
    "contact_episodes",
    "collided_s",
    "input_disagreement",
    "input_disagreement_median",
    "input_disagreement_trim10",
    "input_disagreement_bounded",
    "authority_frames",
    "barrier_frames",
    "mean_speed_mps",
    "completed",
    "frames",
)
TRIM = 0.1  # fraction cut at each end for input_disagreement_trim10


def count_collision_events(
    t: Sequence[float], collided: Sequence[bool], object_id: Sequence[int], gap: float = 1.0
) -> int:
    """Count collision events in a frame sequence (authors' rule; times in seconds)."""
    t = np.asarray(t, dtype=float)
    collided = np.asarray(collided, dtype=bool)
    obj = np.asarray(object_id)
    if not (len(t) == len(collided) == len(obj)):
        raise ValueError(
            f"count_collision_events: t, collided and object_id need equal lengths, "
            f"got {len(t)}, {len(collided)}, {len(obj)}"
        )
    idx = np.nonzero(collided)[0]
    if len(idx) == 0:
        return 0
    tc = t[idx]
    oc = obj[idx]
    new = np.ones(len(idx), dtype=bool)
    new[1:] = (np.diff(tc) > gap) | (oc[1:] != oc[:-1])
    return int(new.sum())


def count_contact_episodes(t: Sequence[float], collided: Sequence[bool], gap: float = 1.0) -> int:
    """Contact episodes: collided frames at most ``gap`` seconds apart are one episode, whatever the object."""
    t = np.asarray(t, dtype=float)
    collided = np.asarray(collided, dtype=bool)
    if len(t) != len(collided):
        raise ValueError(f"count_contact_episodes: t and collided need equal lengths, got {len(t)}, {len(collided)}")
    tc = t[collided]
    if len(tc) == 0:
        return 0
    return int(1 + np.count_nonzero(np.diff(tc) > gap))


def _collided_seconds(t: np.ndarray, collided: np.ndarray) -> float:
    """Time in contact: each collided frame held until the next frame (the last one for a median frame)."""
    if not collided.any():
        return 0.0
    dt = np.diff(t)
    last = float(np.median(dt)) if len(dt) else 0.0
    hold = np.append(dt, last)
    return float(hold[collided].sum())


def crop_indices(along: np.ndarray, command_norm: np.ndarray, goal: float = 50.0) -> tuple[int, int, bool]:
    """(first, last) frame indices of the cropped flight (inclusive) and whether it reached the goal."""
    along = np.asarray(along, dtype=float)
    nz = np.nonzero(np.asarray(command_norm) > 0)[0]
    if len(nz) == 0 or len(along) == 0:
        return 0, max(len(along) - 1, 0), False
    first = int(nz[0])
    past = np.nonzero(along[first:] > goal)[0]
    if len(past):
        return first, first + int(past[0]), True
    return first, len(along) - 1, False


def trimmed_mean(x: np.ndarray, proportion: float = TRIM) -> float:
    """Mean after cutting ``int(proportion * n)`` values at each end (``scipy.stats.trim_mean``); 0 for none."""
    x = np.sort(np.asarray(x, dtype=float).ravel())
    n = len(x)
    if n == 0:
        return 0.0
    cut = int(proportion * n)
    return float(x[cut : n - cut].mean()) if n - 2 * cut > 0 else float(np.median(x))


def _inside_all(q: np.ndarray, barrier: Any) -> np.ndarray | None:
    """h < 0 of any obstacle row at every position at once (superellipsoids without rotation, cylinders); None for others.

    Only the sign of h is needed: an axis-aligned superellipsoid (power or p-norm
    form) has h < 0 exactly where sum_k |w_k|^n < 1, a cylinder where
    rho^2m + |w_axis|^p < 1, with w = (q - c) / a; planes are left out.  Both need
    |w_k| < 1 on every axis, so the powers are taken only for the (position,
    obstacle) pairs inside that box: a flight spends few frames near an obstacle.
    """
    from aerohaptix.cbf.barriers import Cylinders, Planes, Superellipsoids, _Packed

    out = np.zeros(len(q), dtype=bool)
    qt = np.ascontiguousarray(q.T)
    for part in getattr(barrier, "_parts", ()):
        if isinstance(part, Planes):
            continue
        if isinstance(part, _Packed | Superellipsoids):
            if isinstance(part, _Packed):
                c, inv, n = part._c[part._p:], part._inv_a[part._p:], part._nm2[part._p:] + 2.0
            elif part.rotations is None:
                c, inv, n = part.centers, part._inv_a, part.exponent[:, None]
            else:
                return None
            if len(c):
                # |w| as (axis, obstacle, position): the long axis innermost, where numpy is fast
                w = np.abs(qt[:, None, :] - c.T[:, :, None]) * inv.T[:, :, None]
                row, pos = np.nonzero((w < 1.0).all(axis=0))
                if len(pos):
                    hit = np.power(w[:, row, pos].T, n[row]).sum(axis=1) < 1.0
                    out[pos[hit]] = True
        elif isinstance(part, Cylinders):
            if len(part):
                if part._rot is not None:  # into each cylinder's own frame (its axis third)
                    d = np.einsum("mij,nmi->nmj", part._rot, q[:, None, :] - part.centers[None, :, :])
                    w = (d * part._inv_a[None, :, :]).transpose(2, 1, 0)
                else:
                    w = (qt[:, None, :] - part.centers.T[:, :, None]) * part._inv_a.T[:, :, None]
                row, pos = np.nonzero((np.abs(w) < 1.0).all(axis=0))
                if len(pos):
                    wk = w[:, row, pos].T
                    rho2 = wk[:, 0] ** 2 + wk[:, 1] ** 2
                    mh = part._mh[row]
                    r_m1 = np.where(mh >= 2.0, np.power(rho2, np.maximum(mh - 1.0, 0.0)), 1.0)
                    h = r_m1 * rho2 + np.power(np.abs(wk[:, 2]), part._p[row]) - 1.0
                    out[pos[h < 0.0]] = True
        else:
            return None
    return out


def inside_barrier(q: np.ndarray, barrier: Any) -> np.ndarray:
    """Per position (n, 3): is it inside an obstacle's inflated barrier (h < 0, walls' planes excluded)?

    Superellipsoids without rotation and cylinders (every scene the simulator
    makes) are tested for all positions in a few array operations; other barrier
    kinds are evaluated position by position.
    """
    from aerohaptix.cbf.barriers import KIND_CODES

    q = np.asarray(q, dtype=float).reshape(-1, 3)
    rows = np.asarray(barrier.kinds) != KIND_CODES["plane"]
    out = np.zeros(len(q), dtype=bool)
    if not rows.any() or len(q) == 0:
        return out
    fast = _inside_all(q, barrier)
    if fast is not None:
        return fast
    zero = np.zeros(3)
    for i in range(len(q)):
        h = barrier.evaluate(q[i], zero).h
        out[i] = bool(np.any(h[rows] < 0.0))
    return out


def compute_metrics(
    log: pd.DataFrame, goal: float = 50.0, gap: float = 1.0, *, barrier: Any = None,
    authority: float = AUTHORITY,
) -> dict[str, float | int | bool]:
    """Metrics of one trial from its per-frame log (columns as written by ``run_trial``).

    ``barrier``: the scene's CBF obstacles (``scene.to_cbf(preset)``) for
    ``barrier_frames`` (-1 without); ``authority``: the vehicle's max_speed / tau.
    """
    need = ["t", "qx", "qy", "qz", "along", "vcmd_x", "vcmd_y", "vcmd_z", "collided", "collision_object",
            "u_ref_x", "u_ref_y", "u_ref_z", "u_safe_x", "u_safe_y", "u_safe_z"]
    missing = [c for c in need if c not in log.columns]
    if missing:
        raise ValueError(f"compute_metrics: log lacks columns {missing}")

    def col3(prefix: str) -> np.ndarray:
        return np.column_stack([log[f"{prefix}{a}"].to_numpy(dtype=float) for a in ("x", "y", "z")])

    return metrics_from_arrays(
        log["t"].to_numpy(dtype=float),
        np.column_stack([log[c].to_numpy(dtype=float) for c in ("qx", "qy", "qz")]),
        log["along"].to_numpy(dtype=float),
        col3("vcmd_"),
        log["yaw_input"].to_numpy(dtype=float) if "yaw_input" in log.columns else None,
        log["collided"].to_numpy(dtype=bool),
        log["collision_object"].to_numpy(),
        col3("u_ref_"),
        col3("u_safe_"),
        goal=goal,
        gap=gap,
        barrier=barrier,
        authority=authority,
    )


def metrics_from_arrays(
    t: np.ndarray,
    q: np.ndarray,
    along: np.ndarray,
    v_cmd: np.ndarray,
    yaw_input: np.ndarray | None,
    collided: np.ndarray,
    collision_object: np.ndarray,
    u_ref: np.ndarray,
    u_safe: np.ndarray,
    *,
    goal: float = 50.0,
    gap: float = 1.0,
    barrier: Any = None,
    authority: float = AUTHORITY,
) -> dict[str, float | int | bool]:
    """The metrics of :func:`compute_metrics` from per-frame arrays (``q``, ``v_cmd``, ``u_*``: (n, 3)).

    A command counts as non-zero when ``|v_cmd| > 0`` or the yaw stick is past the
    authors' 0.3 dead band.  ``barrier``: the scene's CBF obstacles, for
    ``barrier_frames`` (-1 without).  ``authority``: the vehicle's max_speed / tau
    (m/s^2) for ``authority_frames`` and ``input_disagreement_bounded``.
    """
    cmd = np.linalg.norm(v_cmd, axis=1)
    if yaw_input is not None:
        cmd = cmd + np.abs(yaw_input) * (np.abs(yaw_input) > 0.3)
    first, last, done = crop_indices(along, cmd, goal)
    sl = slice(first, last + 1)
    q = q[sl]
    t = t[sl]
    dist = float(np.linalg.norm(np.diff(q, axis=0), axis=1).sum()) if len(q) > 1 else 0.0
    dur = float(t[-1] - t[0]) if len(t) > 1 else 0.0
    col = collided[sl]
    obj = collision_object[sl]
    du = np.linalg.norm(u_safe[sl] - u_ref[sl], axis=1)
    dis = float(du.mean()) if len(du) else 0.0
    inside = -1 if barrier is None else int(np.count_nonzero(inside_barrier(q, barrier)))
    return {
        "distance_m": dist,
        "duration_s": dur,
        "collision_events": count_collision_events(t, col, obj, gap),
        "collided_frames": int(np.count_nonzero(col)),
        "contact_episodes": count_contact_episodes(t, col, gap),
        "collided_s": _collided_seconds(t, col),
        "input_disagreement": dis,
        "input_disagreement_median": float(np.median(du)) if len(du) else 0.0,
        "input_disagreement_trim10": trimmed_mean(du),
        "input_disagreement_bounded": float(np.minimum(du, authority).mean()) if len(du) else 0.0,
        "authority_frames": int(np.count_nonzero(du > authority)),
        "barrier_frames": inside,
        "mean_speed_mps": dist / dur if dur > 0 else 0.0,
        "completed": bool(done),
        "frames": int(last - first + 1),
    }
