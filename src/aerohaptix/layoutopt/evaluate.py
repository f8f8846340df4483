"""Coverage evaluation: how far the perceived direction lands from the one meant.

For directions sampled evenly over the sphere (a Fibonacci lattice, by default the
band theta <= 3 pi / 4 that an upper-body vest can render), the rendering actuator of a
layout is the one whose direction is nearest (as MultiCBF picks it); the error is the
angle between the sampled direction and the direction a held-out participant perceives
from that actuator's body position. Participants are either synthetic
(:class:`~.synthetic.SyntheticParticipant`, noise-free mean percept) or real, through
:class:`DataPerception`, a kernel regression of one participant's trials over body
positions (exact at the study's actuator positions, smooth in between).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
import pandas as pd

from aerohaptix.layoutopt.body import Body
from aerohaptix.layoutopt.dataset import validate
from aerohaptix.layoutopt.synthetic import unit_vectors

__all__ = [
    "CoverageResult",
    "DataPerception",
    "Perceiver",
    "coverage",
    "data_perceivers",
    "sphere_directions",
]


_SNAP = 1e-3


class Perceiver(Protocol):
    """Anything that tells the mean perceived direction of body points."""

    participant: str

    def mean_direction(self, body: Body, points: Any) -> np.ndarray: ...


def sphere_directions(n: int = 2000, theta_max: float = 3 * math.pi / 4) -> np.ndarray:
    """About ``n`` near-uniform unit vectors with theta <= ``theta_max`` (Fibonacci lattice).

    The lattice is laid over the whole sphere with ``n / cap_fraction`` points and cut,
    so the density is the same for any ``theta_max``. Deterministic.
    """
    if not isinstance(n, int) or n < 1:
        raise ValueError(f"n must be a positive integer, got {n!r}")
    if not 0 < theta_max <= math.pi:
        raise ValueError(f"theta_max must be in (0, pi], got {theta_max!r}")
    frac = (1 - math.cos(theta_max)) / 2
    total = max(n, round(n / frac))
    i = np.arange(total) + 0.5
    z = 1 - 2 * i / total
    golden = math.pi * (3 - math.sqrt(5))
    phi = golden * np.arange(total)
    r = np.sqrt(1 - z * z)
    v = np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)
    return v[z >= math.cos(theta_max) - 1e-12]


@dataclass(frozen=True)
class DataPerception:
    """A real participant's percepts as a function of body position (kernel regression).

    The perceived unit vectors of all the participant's trials are averaged with
    Gaussian weights exp(-|p - p_i|^2 / (2 h^2)) (``bandwidth`` h, m) and normalised;
    within 1 mm of a tested position only that position's trials count.
    """

    participant: str
    positions: np.ndarray
    directions: np.ndarray
    bandwidth: float = 0.03

    def mean_direction(self, body: Body, points: Any) -> np.ndarray:
        p = np.atleast_2d(np.asarray(points, dtype=float))
        d2 = np.sum((p[:, None, :] - self.positions[None, :, :]) ** 2, axis=2)
        near = d2.min(axis=1, keepdims=True)
        w = np.exp(-(d2 - near) / (2 * self.bandwidth**2))  # safe far from all data
        at = near[:, 0] < _SNAP**2  # at a tested position: only that position's trials
        w[at] = (d2[at] < _SNAP**2).astype(float)
        m = w @ self.directions
        return m / np.linalg.norm(m, axis=1, keepdims=True)


def data_perceivers(df: pd.DataFrame, bandwidth: float = 0.03,
                    participants: Sequence[str] | None = None,
                    source: str = "<dataframe>") -> list[DataPerception]:
    """One :class:`DataPerception` per participant of a data set (or those named)."""
    clean = validate(df, source=source)
    names = sorted(set(clean["participant"])) if participants is None else list(participants)
    out = []
    for name in names:
        g = clean[clean["participant"] == name]
        if g.empty:
            raise ValueError(f"{source}: participant {name!r} not in the data set "
                             f"(it has {sorted(set(clean['participant']))})")
        out.append(DataPerception(
            name, g[["x", "y", "z"]].to_numpy(float),
            unit_vectors(g["theta"].to_numpy(), g["phi"].to_numpy()), bandwidth))
    return out


@dataclass(frozen=True)
class CoverageResult:
    """Errors (rad) per layout: ``errors[name]`` is (participants, directions)."""

    directions: np.ndarray
    errors: dict[str, np.ndarray]
    participants: tuple[str, ...]

    def table(self) -> pd.DataFrame:
        """Mean, median and 90th percentile error per layout, in degrees."""
        rows = []
        for name, e in self.errors.items():
            deg = np.degrees(e)
            rows.append({"layout": name, "mean_deg": float(deg.mean()),
                         "median_deg": float(np.median(deg)),
                         "p90_deg": float(np.percentile(deg, 90)),
                         "max_deg": float(deg.max())})
        return pd.DataFrame(rows)


def _layout_arrays(layout: Any) -> tuple[np.ndarray, np.ndarray]:
    dirs = np.asarray(layout.directions, dtype=float)
    pos = layout.positions
    if pos is None:
        raise ValueError(f"layout {layout.name!r}: actuators need positions for coverage")
    return dirs, np.asarray(pos, dtype=float)


def coverage(
    layouts: dict[str, Any],
    body: Body,
    perceivers: Sequence[Perceiver],
    directions: np.ndarray | None = None,
) -> CoverageResult:
    """Angular error of each layout for each direction and held-out participant."""
    if not perceivers:
        raise ValueError("coverage needs at least one held-out participant")
    d = sphere_directions() if directions is None else np.asarray(directions, dtype=float)
    errors: dict[str, np.ndarray] = {}
    for name, layout in layouts.items():
        dirs, pos = _layout_arrays(layout)
        pick = np.argmax(d @ dirs.T, axis=1)
        e = np.empty((len(perceivers), len(d)))
        for i, who in enumerate(perceivers):
            per = who.mean_direction(body, pos)
            e[i] = np.arccos(np.clip(np.sum(per[pick] * d, axis=1), -1.0, 1.0))
        errors[name] = e
    return CoverageResult(d, errors, tuple(p.participant for p in perceivers))
