"""The optimised layout: the paper's 32 directions through f, projected onto the body, wired.

Each direction (theta, phi) with theta in {pi/6, pi/3, pi/2, 2pi/3} and phi in 8 steps
of pi/4 goes through the inverse mapping f (:mod:`.mapping`); the raw MLP point (which
usually lies slightly inside the torso) is replaced by its nearest point on the body
surface. Chains and addresses follow the firmware's limits (:func:`assign_chains`) and
the result is a :class:`aerohaptix.vest.Layout` with positions, which the vest and
MultiCBF load unchanged.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from aerohaptix.layoutopt.body import Body, geometric_direction
from aerohaptix.layoutopt.synthetic import unit_vectors

__all__ = [
    "PAPER_PHIS",
    "PAPER_THETAS",
    "ChainAssignment",
    "OptimizedLayout",
    "assign_chains",
    "direction_name",
    "grid_layout",
    "optimize_layout",
    "paper_directions",
]

PAPER_THETAS: tuple[float, ...] = (math.pi / 6, math.pi / 3, math.pi / 2, 2 * math.pi / 3)
PAPER_PHIS: tuple[float, ...] = tuple(k * math.pi / 4 for k in (-3, -2, -1, 0, 1, 2, 3, 4))
_PER_CHAIN_IDS = 30  # the lab's host-script id mapping (id = chain * 30 + address)


def paper_directions() -> tuple[np.ndarray, np.ndarray]:
    """The paper's 32 directions as (theta, phi) arrays, phi-major order."""
    th, ph = np.meshgrid(PAPER_THETAS, PAPER_PHIS, indexing="xy")
    return th.ravel().astype(float), ph.ravel().astype(float)


def direction_name(theta: float, phi: float) -> str:
    """Name like the built-in layout's: ``t60-p315`` (degrees, phi in [0, 360))."""
    return f"t{round(math.degrees(theta))}-p{round(math.degrees(phi)) % 360:03d}"


@dataclass(frozen=True)
class ChainAssignment:
    """Chain and address per actuator, and the cable run (m) each chain needs."""

    chains: np.ndarray
    addresses: np.ndarray
    cable_lengths: dict[int, float]

    @property
    def total_cable(self) -> float:
        return float(sum(self.cable_lengths.values()))


def _path_length(pts: np.ndarray, order: list[int], start: np.ndarray) -> float:
    p = pts[order]
    return float(np.linalg.norm(p[0] - start) + np.sum(np.linalg.norm(np.diff(p, axis=0), axis=1)))


def _chain_order(pts: np.ndarray, start: np.ndarray) -> list[int]:
    """Open path from ``start`` through all points: nearest neighbour, then 2-opt."""
    n = len(pts)
    left = set(range(n))
    cur = start
    order: list[int] = []
    while left:
        j = min(left, key=lambda i: float(np.linalg.norm(pts[i] - cur)))
        order.append(j)
        left.remove(j)
        cur = pts[j]
    best = _path_length(pts, order, start)
    improved = True
    while improved:
        improved = False
        for i in range(n - 1):
            for k in range(i + 1, n):
                cand = order[:i] + order[i:k + 1][::-1] + order[k + 1:]
                length = _path_length(pts, cand, start)
                if length < best - 1e-12:
                    order, best, improved = cand, length, True
    return order


def assign_chains(
    positions: Any,
    *,
    firmware: str = "v1",
    n_chains: int | None = None,
    controller: Any = (-0.13, 0.0, -0.20),
    reference: Any = (0.0, 0.0, 0.0),
    first_address: int = 1,
) -> ChainAssignment:
    """Wire actuators into chains within the firmware's limits, with short cable runs.

    The actuators are split by azimuth about the body axis into ``n_chains`` contiguous
    sectors of near-equal size (default: four, front-left, front-right, back-left and
    back-right as on the lab's vest, or more if a chain would exceed the firmware's
    ``max_units_per_chain``). Each chain starts at the controller (``controller``, body
    frame, default the small of the back) and runs through its units in the order of a
    short open path (nearest neighbour + 2-opt, straight-line lengths). Addresses count
    from ``first_address`` (address 0 is the power converter of the lab's chains).
    """
    from aerohaptix.protocol import MAX_ADDRESS, MAX_CHAIN, firmware_profile

    pts = np.asarray(positions, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
        raise ValueError(f"positions: expected shape (N, 3) with N >= 1, got {pts.shape}")
    profile = firmware_profile(firmware)
    cap = min(profile.max_units_per_chain, MAX_ADDRESS + 1 - first_address)
    max_chains = min(getattr(profile, "max_chains", MAX_CHAIN + 1), MAX_CHAIN + 1)
    need = math.ceil(len(pts) / cap)
    k = n_chains if n_chains is not None else max(need, min(4, len(pts)))
    if not isinstance(k, int) or k < need:
        raise ValueError(f"n_chains: {len(pts)} units need at least {need} chains of {cap}, got {k!r}")
    if k > max_chains:
        raise ValueError(f"n_chains: firmware {firmware!r} allows {max_chains} chains, need {k}")
    ref = np.asarray(reference, dtype=float)
    ctrl = np.asarray(controller, dtype=float)
    rel = pts - ref
    az = np.arctan2(rel[:, 1], rel[:, 0])
    c_az = math.atan2(ctrl[1] - ref[1], ctrl[0] - ref[0])
    sweep = np.mod(az - c_az, 2 * math.pi)  # 0 at the controller's side
    idx = np.argsort(sweep, kind="stable")
    groups = np.array_split(idx, k)
    chains = np.zeros(len(pts), dtype=int)
    addresses = np.zeros(len(pts), dtype=int)
    lengths: dict[int, float] = {}
    for c, g in enumerate(groups):
        order = _chain_order(pts[g], ctrl)
        for a, j in enumerate(order):
            chains[g[j]] = c
            addresses[g[j]] = first_address + a
        lengths[c] = _path_length(pts[g], order, ctrl) if len(g) else 0.0
    return ChainAssignment(chains, addresses, lengths)


@dataclass(frozen=True)
class OptimizedLayout:
    """An optimised layout and how it was made."""

    layout: Any  # aerohaptix.vest.Layout
    theta: np.ndarray
    phi: np.ndarray
    raw_positions: np.ndarray
    positions: np.ndarray
    wiring: ChainAssignment

    def angular_errors(self, body: Body) -> np.ndarray:
        """Angle (rad) between each target direction and the geometric direction of its place."""
        d = unit_vectors(self.theta, self.phi)
        g = geometric_direction(body, self.positions)
        return np.arccos(np.clip(np.sum(d * g, axis=1), -1.0, 1.0))


def _make_layout(name: str, firmware: str, dirs: np.ndarray, pos: np.ndarray,
                 names: list[str], wiring: ChainAssignment, converters: bool) -> Any:
    from aerohaptix.protocol import BleCommand
    from aerohaptix.vest.layout import Actuator, Layout

    acts = []
    for i in range(len(dirs)):
        c, a = int(wiring.chains[i]), int(wiring.addresses[i])
        acts.append(Actuator(id=c * _PER_CHAIN_IDS + a, chain=c, address=a,
                             direction=tuple(float(v) for v in dirs[i]),
                             position=tuple(float(v) for v in pos[i]), name=names[i]))
    acts.sort(key=lambda x: (x.chain, x.address))
    startup = []
    if converters:
        startup = [BleCommand(c, 0, True, 1, 2) for c in sorted(set(wiring.chains.tolist()))]
    return Layout(name, firmware, acts, startup, per_chain=_PER_CHAIN_IDS)


def optimize_layout(
    model: Any,
    body: Body,
    *,
    theta: Any = None,
    phi: Any = None,
    name: str = "aerohaptix-optimized",
    firmware: str = "v1",
    n_chains: int | None = None,
    controller: Any = (-0.13, 0.0, -0.20),
    converters: bool = True,
) -> OptimizedLayout:
    """Place one actuator per direction (default: the paper's 32) with ``model`` on ``body``.

    ``model`` is a :class:`~.mapping.MappingModel` (anything with ``predict(theta, phi)``).
    ``converters`` reserves address 0 on each chain and switches it on at start-up
    (duty 1, frequency 2), as the lab's vest and the built-in layout do.
    """
    if theta is None and phi is None:
        th, ph = paper_directions()
    else:
        th = np.atleast_1d(np.asarray(theta, dtype=float))
        ph = np.atleast_1d(np.asarray(phi, dtype=float))
        if th.shape != ph.shape:
            raise ValueError(f"theta and phi differ in shape: {th.shape} vs {ph.shape}")
    raw = np.asarray(model.predict(th, ph), dtype=float)
    pos = body.project(raw)
    dirs = unit_vectors(th, ph)
    wiring = assign_chains(pos, firmware=firmware, n_chains=n_chains, controller=controller,
                           reference=body.reference, first_address=1 if converters else 0)
    names = [direction_name(t, p) for t, p in zip(th, ph, strict=True)]
    layout = _make_layout(name, firmware, dirs, pos, names, wiring, converters)
    return OptimizedLayout(layout, th, ph, raw, pos, wiring)


def grid_layout(
    body: Body,
    *,
    name: str = "aerohaptix-uniform-46",
    firmware: str = "v1",
    converters: bool = True,
) -> Any:
    """The uniform 46-actuator study grid as a Layout (directions = geometric directions)."""
    from aerohaptix.layoutopt.body import initial_grid

    grid = initial_grid(body)
    dirs = geometric_direction(body, grid.positions)
    wiring = assign_chains(grid.positions, firmware=firmware, reference=body.reference,
                           first_address=1 if converters else 0)
    return _make_layout(name, firmware, dirs, np.asarray(grid.positions), list(grid.names),
                        wiring, converters)
