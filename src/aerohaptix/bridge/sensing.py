"""Obstacle sensing from MAVLink messages as world-frame points, with a documented expiry.

Pure functions and one small store; no pymavlink, no I/O.  The semantics follow
the MAVLink common message set (common.xml) field by field:

OBSTACLE_DISTANCE (id 330), one value per sector, centimetres:

- ``UINT16_MAX`` (65535): unknown / not used -> *no information* (the sector keeps
  what it had until that expires);
- ``max_distance + 1``: no obstacle -> the sector is *cleared*; any other value
  above ``max_distance`` is read the same way (beyond what the sensor measures);
- ``0``: valid, the obstacle practically touches the sensor -> a point 1 cm away
  (a point exactly at the vehicle has no direction);
- any other value (also below ``min_distance``: a reading is kept, being near is
  what matters) -> an obstacle point at that distance.

Sector ``i`` is centred at ``angle_offset + i * increment`` degrees, clockwise
(``increment_f`` if non-zero, else the integer ``increment``; a negative
``increment_f`` runs counter-clockwise).  ``frame``: ``MAV_FRAME_BODY_FRD`` (12)
measures from the vehicle's nose; ``MAV_FRAME_GLOBAL`` (0, the default when the
extension field is absent) and ``MAV_FRAME_LOCAL_NED`` (1) from north.  The scan
is horizontal: body-frame sectors turn with the vehicle's yaw only (as PX4's
collision prevention reads them); other frames are refused.  Sectors wider than
10 deg are covered by several rays (centre and edges).  Bounded: a message with
more than 72 sectors, or sectors wider than 360 deg, is refused (so one message
gives at most 72 x 37 rays), and an :class:`ObstacleMemory` refuses readings beyond
``max_points`` (100,000) points held.

DISTANCE_SENSOR (id 132), one ray fixed to the airframe, turned with the full
attitude:

- ``min_distance <= current_distance <= max_distance``: an obstacle point;
- ``current_distance > max_distance``: nothing in range -> *cleared*;
- ``current_distance < min_distance`` or ``signal_quality == 1`` (invalid signal):
  *no information* (the previous point stays until it expires);
- ``covariance`` (cm^2, 255 unknown): the point is moved ``sigma_k`` standard
  deviations towards the vehicle (conservative);
- ``horizontal_fov`` (rad, 0 unknown): a wide beam is covered by several rays
  across it (at most 10 deg apart);
- orientation ``MAV_SENSOR_ROTATION_*``, or ``CUSTOM`` with the quaternion.

Expiry: every point belongs to a (source, sector) slot; a slot is replaced by the
next reading of that sector, cleared by a "no obstacle" reading, and forgotten
``expiry`` seconds (default 0.5 s, the timeout ArduPilot's MAVLink proximity
backend uses) after the reading that set it.  Points are placed in the world with
the vehicle's pose at the time the reading arrived, so they stay put while the
vehicle moves.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from aerohaptix.bridge.frames import D, _rz, orientation_matrix, sector_directions

__all__ = [
    "UINT16_MAX",
    "Pose",
    "ObstacleMemory",
    "SensingError",
    "distance_sensor_points",
    "obstacle_distance_points",
]

UINT16_MAX = 65535
MAV_FRAME_GLOBAL = 0
MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_BODY_FRD = 12
_TOUCH_M = 0.01
_SPREAD_DEG = 10.0
_MAX_SECTOR_DEG = 360.0
_MAX_SECTORS = 72  # OBSTACLE_DISTANCE.distances is uint16_t[72]
_MAX_POINTS = 100_000  # an ObstacleMemory's bound: 72 sectors x 37 rays from 37 full-width sensors


class SensingError(ValueError):
    """A sensing message that cannot be read; names the message field and value."""

    def __init__(self, reason: str, *, field: str, value: object = None) -> None:
        self.field = field
        self.value = value
        super().__init__(f"{field}: {reason} (got {value!r})")


@dataclass(frozen=True, slots=True)
class Pose:
    """The vehicle's pose in our frames: position ``q`` (world, m), ``r`` body FLU -> world, ``yaw`` (rad)."""

    q: np.ndarray
    r: np.ndarray
    yaw: float


Sectors = dict[int, np.ndarray | None]
"""Readings of one message: sector -> points (K, 3) in the world, or None (cleared); absent = no information."""


def obstacle_distance_points(
    distances: Sequence[int],
    *,
    increment: int,
    increment_f: float,
    angle_offset: float,
    min_distance: int,
    max_distance: int,
    frame: int,
    pose: Pose,
) -> Sectors:
    """OBSTACLE_DISTANCE as per-sector world points (see the module docstring for each value)."""
    inc = float(increment_f) if increment_f else float(increment)
    if not math.isfinite(inc) or inc == 0.0:
        raise SensingError("sector width is zero or not finite", field="OBSTACLE_DISTANCE.increment", value=(increment, increment_f))
    if abs(inc) > _MAX_SECTOR_DEG:
        # wider than the whole circle: no sensor measures that; refused, so rays stay bounded
        raise SensingError(f"sector width beyond {_MAX_SECTOR_DEG:g} deg", field="OBSTACLE_DISTANCE.increment",
                           value=(increment, increment_f))
    if len(distances) > _MAX_SECTORS:
        raise SensingError(f"more than {_MAX_SECTORS} sectors", field="OBSTACLE_DISTANCE.distances", value=len(distances))
    if not math.isfinite(float(angle_offset)):
        raise SensingError("not finite", field="OBSTACLE_DISTANCE.angle_offset", value=angle_offset)
    if frame == MAV_FRAME_BODY_FRD:
        to_world = _rz(pose.yaw) @ D  # FRD heading plane -> FLU -> world, yaw only
    elif frame in (MAV_FRAME_GLOBAL, MAV_FRAME_LOCAL_NED):
        to_world = D  # north-aligned NED plane -> world
    else:
        raise SensingError("frame must be MAV_FRAME_BODY_FRD (12), MAV_FRAME_GLOBAL (0) or MAV_FRAME_LOCAL_NED (1)",
                           field="OBSTACLE_DISTANCE.frame", value=frame)
    d = np.asarray(distances, dtype=np.int64)
    dirs, idx = sector_directions(float(angle_offset), inc, d.shape[0], spread_deg=_SPREAD_DEG)
    dirs_w = dirs @ to_world.T
    out: Sectors = {}
    for i, cm in enumerate(d.tolist()):
        if cm == UINT16_MAX:
            continue  # unknown / not used
        if cm > max_distance:
            out[i] = None  # max_distance + 1 (or beyond): no obstacle
            continue
        rng = max(cm / 100.0, _TOUCH_M)
        out[i] = pose.q + rng * dirs_w[idx == i]
    return out


def distance_sensor_points(
    *,
    current_distance: int,
    min_distance: int,
    max_distance: int,
    orientation: str,
    quaternion: Sequence[float] | None,
    horizontal_fov: float,
    covariance: int,
    signal_quality: int,
    pose: Pose,
    sigma_k: float = 2.0,
) -> Sectors:
    """DISTANCE_SENSOR as world points in one slot (0): see the module docstring."""
    if signal_quality == 1 or current_distance < min_distance:
        return {}  # invalid signal / below what the sensor measures: no information
    if current_distance > max_distance:
        return {0: None}
    try:
        look_frd = orientation_matrix(orientation, quaternion)
    except ValueError as err:
        raise SensingError(str(err), field="DISTANCE_SENSOR.orientation", value=(orientation, list(quaternion or ()))) from err
    rng = current_distance / 100.0
    if covariance != 255 and covariance > 0:
        rng -= sigma_k * math.sqrt(covariance) / 100.0
    rng = max(rng, _TOUCH_M)
    fov = math.degrees(float(horizontal_fov)) if math.isfinite(float(horizontal_fov)) else 0.0
    fov = min(fov, _MAX_SECTOR_DEG)  # a beam wider than the circle covers the circle
    if fov > 0.0:
        dirs, _ = sector_directions(0.0, fov, 1, spread_deg=_SPREAD_DEG)
    else:
        dirs = np.array([[1.0, 0.0, 0.0]])
    rays_flu = (dirs @ look_frd.T) @ D  # sensor frame -> FRD -> FLU (D is symmetric)
    return {0: pose.q + rng * (rays_flu @ pose.r.T)}


class ObstacleMemory:
    """Latest points per (source, sector) slot, each forgotten ``expiry`` seconds after its reading."""

    def __init__(self, expiry: float = 0.5, max_points: int = _MAX_POINTS) -> None:
        if not (math.isfinite(expiry) and expiry > 0):
            raise SensingError("must be finite and > 0", field="expiry", value=expiry)
        if not max_points > 0:
            raise SensingError("must be > 0", field="max_points", value=max_points)
        self.expiry = float(expiry)
        self.max_points = int(max_points)
        self._slots: dict[tuple[object, int], tuple[np.ndarray, float]] = {}
        self._n = 0  # points held
        self.version = 0

    def update(self, source: object, sectors: Sectors, t: float) -> None:
        """Apply one message's readings (replace, clear; absent sectors untouched).

        Raises :class:`SensingError` (nothing applied) when the memory would hold more
        than ``max_points``: many sources cannot grow the obstacle cloud without bound.
        """
        grow = sum(len(p) if p is not None else 0 for p in sectors.values()) - sum(
            len(self._slots[(source, i)][0]) for i in sectors if (source, i) in self._slots)
        if grow > 0 and self._n + grow > self.max_points:
            raise SensingError(f"more than {self.max_points} obstacle points held", field="points",
                               value=self._n + grow)
        for i, pts in sectors.items():
            key = (source, i)
            old = self._slots.pop(key, None)
            if old is not None:
                self._n -= len(old[0])
                self.version += 1
            if pts is not None:
                self._slots[key] = (pts, t)
                self._n += len(pts)
                self.version += 1

    def expire(self, now: float) -> None:
        """Forget slots older than ``expiry``."""
        old = [k for k, (_, t) in self._slots.items() if now - t > self.expiry]
        for k in old:
            self._n -= len(self._slots.pop(k)[0])
        if old:
            self.version += 1

    def clear(self) -> None:
        """Forget everything (e.g. when the link is lost)."""
        if self._slots:
            self._slots.clear()
            self._n = 0
            self.version += 1

    def points(self) -> np.ndarray:
        """Every remembered point (K, 3), world frame."""
        if not self._slots:
            return np.zeros((0, 3))
        return np.concatenate([p for p, _ in self._slots.values()])

    def __len__(self) -> int:
        return len(self._slots)
