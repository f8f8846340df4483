"""MAVLink's frames (NED, FRD) in the project's frames (world z up, body FLU), and sensor geometry.

The only module where NED and FRD appear.  Pure functions on plain numbers, no
pymavlink, no I/O.

Frames.  MAVLink's local frame is NED (x north, y east, z down) and its body frame
FRD (x forward, y right, z down); attitude is roll, pitch, yaw (ZYX, intrinsic)
from NED to FRD.  Ours are right-handed with z up: the world frame is NED turned
half a turn about x (x north, y west, z up), the body frame FLU.  The same half
turn ``D = diag(1, -1, -1)`` maps both, so

    q_world = D q_ned,   v_world = D v_ned,   p_flu = D p_frd,
    R_world_flu = D R_ned_frd D,   yaw_world = -yaw_ned

(the AirSim adapter in ``aerohaptix.teleop.airsim`` uses the same mapping).

Sensor orientations (``MAV_SENSOR_ORIENTATION``): the name lists rotations in
the order they are applied (``ROLL_180_YAW_45`` = roll 180 deg, then yaw 45 deg:
``R = Rz(45) Rx(180)``), each right-handed about the FRD axes, as ArduPilot's
``Rotation`` enum does; the sensor looks along ``R (1, 0, 0)`` in FRD.  So
``PITCH_270`` looks down, ``PITCH_90`` up, ``YAW_90`` right and ``YAW_270`` left.
(The DISTANCE_SENSOR text in common.xml says "left-facing: ROTATION_YAW_90"; that
contradicts the rotation it names, PX4's drivers, which use YAW_270 = 6 for
left-facing and YAW_90 = 2 for right-facing, and ArduPilot's proximity sectors,
which number clockwise.  We follow the rotation.)
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence

import numpy as np

__all__ = [
    "D",
    "body_to_world_matrix",
    "euler_ned_frd",
    "frd_to_flu",
    "ned_to_world",
    "orientation_direction",
    "orientation_matrix",
    "quaternion_matrix",
    "sector_directions",
]

D = np.diag([1.0, -1.0, -1.0])
"""The half turn about x that maps NED to our world frame and FRD to FLU (its own inverse)."""
D.setflags(write=False)


def ned_to_world(vec: Sequence[float] | np.ndarray) -> np.ndarray:
    """A NED vector (north, east, down) in our world frame (north, west, up)."""
    x, y, z = (float(c) for c in vec)
    return np.array([x, -y, -z]) + 0.0  # + 0.0: no negative zeros in logs


def frd_to_flu(vec: Sequence[float] | np.ndarray) -> np.ndarray:
    """A body FRD vector (forward, right, down) as FLU (forward, left, up)."""
    return ned_to_world(vec)


def _rx(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _ry(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rz(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def euler_ned_frd(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """``R_ned_frd`` (FRD vector -> NED) of MAVLink's ATTITUDE (ZYX intrinsic: yaw, pitch, roll)."""
    return _rz(yaw) @ _ry(pitch) @ _rx(roll)


def quaternion_matrix(w: float, x: float, y: float, z: float) -> np.ndarray:
    """The rotation matrix of a quaternion (w, x, y, z), normalised; ValueError if it is zero or not finite."""
    n = math.sqrt(w * w + x * x + y * y + z * z)
    if not (math.isfinite(n) and n > 1e-9):
        raise ValueError(f"quaternion: not a rotation (got {(w, x, y, z)})")
    w, x, y, z = w / n, x / n, y / n, z / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def body_to_world_matrix(r_ned_frd: np.ndarray) -> np.ndarray:
    """``R_world_flu = D R_ned_frd D``: body FLU vectors to our world frame."""
    return D @ r_ned_frd @ D


_AXES = {"ROLL": _rx, "PITCH": _ry, "YAW": _rz}
_ROT = re.compile(r"(ROLL|PITCH|YAW)_(\d+)")


def _orientation_matrix(name: str) -> np.ndarray:
    """FRD rotation of a ``MAV_SENSOR_ROTATION_*`` name (rotations applied in the listed order)."""
    body = name.removeprefix("MAV_SENSOR_ROTATION_")
    r = np.eye(3)
    if body == "NONE":
        return r
    parts = body.split("_")
    tokens = ["_".join(parts[i : i + 2]) for i in range(0, len(parts), 2)]
    for tok in tokens:
        m = _ROT.fullmatch(tok)
        if m is None:
            raise ValueError(f"orientation: cannot read rotation {name!r}")
        r = _AXES[m.group(1)](math.radians(int(m.group(2)))) @ r
    return r


def orientation_matrix(name: str, quaternion: Sequence[float] | None = None) -> np.ndarray:
    """FRD rotation (sensor frame -> body FRD) of a ``MAV_SENSOR_ROTATION_*`` name.

    ``MAV_SENSOR_ROTATION_CUSTOM`` takes it from ``quaternion`` (w, x, y, z, body FRD,
    as DISTANCE_SENSOR carries it; all zero = invalid -> ValueError).
    """
    if name == "MAV_SENSOR_ROTATION_CUSTOM":
        if quaternion is None or not any(quaternion):
            raise ValueError("orientation: MAV_SENSOR_ROTATION_CUSTOM needs a valid quaternion (got none or zeros)")
        return quaternion_matrix(*(float(c) for c in quaternion))
    return _orientation_matrix(name)


def orientation_direction(name: str, quaternion: Sequence[float] | None = None) -> np.ndarray:
    """Body-FLU unit vector a sensor with this ``MAV_SENSOR_ROTATION_*`` looks along."""
    return frd_to_flu(orientation_matrix(name, quaternion)[:, 0])


def sector_directions(
    first_deg: float, increment_deg: float, count: int, *, spread_deg: float = 10.0
) -> tuple[np.ndarray, np.ndarray]:
    """Horizontal unit directions (FRD/NED plane, angles clockwise from x) covering sectors.

    Sector i is centred at ``first + i * increment`` degrees and ``|increment|`` wide;
    a sector wider than ``spread_deg`` is covered by several rays (at most
    ``spread_deg`` apart, the centre and both edges included) so that an obstacle
    anywhere inside it is represented.  Returns ``(directions (K, 3) in the sector's
    own frame (x, y, 0), sector index (K,))``.
    """
    width = min(abs(float(increment_deg)), 360.0)  # wider than the circle covers the circle (bounded rays)
    k = 1 if width <= spread_deg else 2 * int(math.ceil(width / (2 * spread_deg))) + 1  # odd: centre included
    offs = np.zeros(1) if k == 1 else np.linspace(-width / 2, width / 2, k)
    centres = float(first_deg) + float(increment_deg) * np.arange(count)
    ang = np.radians((centres[:, None] + offs[None, :]).ravel())
    idx = np.repeat(np.arange(count), k)
    dirs = np.column_stack([np.cos(ang), np.sin(ang), np.zeros_like(ang)])
    return dirs, idx
