"""Scene files: the authors' JSON-lines format and the native JSON format.

**Authors' format** (``.jsonl`` / ``.txt``): one JSON object per line with
``Type`` (``Plane``, ``Cube``, ``Sphere``, ``Cylinder``), ``LocationX/Y/Z`` in
centimetres on Unreal's axes (x forward, y right, z up: left-handed),
``RotationRoll/Pitch/Yaw`` in degrees and ``ScaleX/Y/Z`` = half extents in metres.
A plane's inward normal is its local +z turned by roll, pitch and yaw the way
the authors' loader turned it (about x by -roll, then y by -pitch, then z by
yaw); its ``ScaleX/Y`` are half sizes along its local x and y.  The authors
ignored rotation for obstacles; here a cylinder's roll or pitch of +-90 deg turns
its axis (local z) to y or x (the horizontal cylinders of the upward tunnel),
with ``ScaleZ`` its half length: the scene keeps the true shapes (collisions,
camera).  The authors' loader also dropped the cylinders' rotation, making each
horizontal bar an infinite vertical column; that quirk is reproduced where the
barriers are built, by the ``paper`` preset's ``ignore_rotations``
(:func:`aerohaptix.sim.world.scene_to_cbf`), and is off for ``default``.  The
walls are the file's planes, in file order, with the file's extents.  Conversion to the world frame:
``(x, y, z) = (X, -Y, Z) / 100 - origin``.  Unknown keys are ignored; a ``Name``
key, if present, names the obstacle.

**Native format** (``.json``): a documented JSON object in SI units and the
world frame (see docs/sim.md)::

    {"format": "aerohaptix-scene", "version": 1, "name": "...", "seed": 0,
     "tunnel": {"direction": "forward", "length": 50, "width": 5, "height": 5, "margin": 2},
     "obstacles": [{"id": 0, "name": "cube_0", "kind": "cube",
                    "center": [x, y, z], "half_extents": [hx, hy, hz], "axis": 2}]}

Errors raise :class:`~aerohaptix.sim.scene.SceneError` naming the file, the line
(authors') or JSON path (native) and the field.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from aerohaptix._durable import replace_text
from aerohaptix._limits import InputTooLarge, parse_json, read_text
from aerohaptix.sim.scene import (
    DIRECTIONS,
    MAX_OBSTACLES,
    Obstacle,
    Scene,
    SceneError,
    Tunnel,
    Wall,
)

__all__ = [
    "load_scene",
    "read_authors_scene",
    "read_native_scene",
    "save_scene",
    "scene_from_dict",
    "scene_to_dict",
    "write_authors_scene",
    "write_native_scene",
]

_TYPES = {"Cube": "cube", "Sphere": "sphere", "Cylinder": "cylinder"}
_FORMAT = "aerohaptix-scene"


# ----------------------------------------------------------------------------- authors' format


def _unreal_rotation(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Rotation the authors' loader applied: about x by -roll, about y by -pitch, about z by yaw."""
    a, b, c = math.radians(-roll), math.radians(-pitch), math.radians(yaw)
    rx = np.array([[1, 0, 0], [0, math.cos(a), -math.sin(a)], [0, math.sin(a), math.cos(a)]])
    ry = np.array([[math.cos(b), 0, math.sin(b)], [0, 1, 0], [-math.sin(b), 0, math.cos(b)]])
    rz = np.array([[math.cos(c), -math.sin(c), 0], [math.sin(c), math.cos(c), 0], [0, 0, 1]])
    return rz @ ry @ rx


def _u2w(v: np.ndarray) -> np.ndarray:
    """Unreal axes (x fwd, y right, z up) -> world (x fwd, y left, z up); same for directions."""
    return np.array([v[0], -v[1], v[2]], dtype=float)


def _num(rec: dict, key: str, where: str) -> float:
    if key not in rec:
        raise SceneError(f"{where}: field {key!r} is missing")
    v = rec[key]
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise SceneError(f"{where}: field {key!r}: expected a finite number, got {v!r}")
    return float(v)


def _snap(vec: np.ndarray, k: int) -> tuple[float, float, float]:
    """The axis unit vector ``vec`` is (rotations leave 1e-16 residues that would break exact ties)."""
    out = [0.0, 0.0, 0.0]
    out[k] = 1.0 if vec[k] > 0 else -1.0
    return (out[0], out[1], out[2])


_WALL_NAMES = {0: ("back", "front"), 1: ("right", "left"), 2: ("floor", "ceiling")}


def _axis_of(vec: np.ndarray, where: str, what: str) -> int:
    k = int(np.argmax(np.abs(vec)))
    if abs(abs(vec[k]) - 1.0) > 1e-3:
        raise SceneError(f"{where}: {what} {np.round(vec, 3).tolist()} is not axis-aligned (rotations other "
                         "than multiples of 90 deg are not supported)")
    return k


def read_authors_scene(
    path: str | Path,
    direction: str | None = None,
    origin: tuple[float, float, float] | str = "auto",
    name: str | None = None,
) -> Scene:
    """Read the authors' JSON-lines scene file.

    ``direction`` overrides the flying direction inferred from the walls (the axis
    no wall faces).  ``origin`` (metres, world frame) is subtracted from every
    position; ``"auto"`` centres the tunnel's cross-section on the origin.
    """
    path = Path(path)
    text = _read(path)
    planes: list[tuple[int, np.ndarray, np.ndarray, list[tuple[int, float]], tuple[Any, ...]]] = []
    raw_obs: list[tuple[int, str, np.ndarray, np.ndarray, int, str | None]] = []
    for lineno, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        where = f"{path} line {lineno}"
        try:
            rec = parse_json(line)
        except json.JSONDecodeError as err:
            raise SceneError(f"{where}: not valid JSON ({err.msg} at column {err.colno})") from err
        except InputTooLarge as err:
            raise SceneError(f"{where}: {err}") from None
        if not isinstance(rec, dict):
            raise SceneError(f"{where}: expected a JSON object, got {type(rec).__name__}")
        if len(raw_obs) >= MAX_OBSTACLES:
            raise SceneError(f"{where}: more than {MAX_OBSTACLES} obstacles (the limit per scene)")
        typ = rec.get("Type")
        if typ not in ("Plane", *_TYPES):
            raise SceneError(f"{where}: field 'Type': expected Plane, Cube, Sphere or Cylinder, got {typ!r}")
        loc = _u2w(np.array([_num(rec, f"Location{k}", where) for k in "XYZ"]) / 100.0)
        scale = np.array([_num(rec, f"Scale{k}", where) for k in "XYZ"])
        rot = [float(rec.get(k, 0.0)) if isinstance(rec.get(k, 0.0), int | float) else None
               for k in ("RotationRoll", "RotationPitch", "RotationYaw")]
        for key, val in zip(("RotationRoll", "RotationPitch", "RotationYaw"), rot, strict=True):
            if val is None or not math.isfinite(val):
                raise SceneError(f"{where}: field {key!r}: expected a number, got {rec.get(key)!r}")
        R = _unreal_rotation(*rot)
        if typ == "Plane":
            n = _u2w(R @ np.array([0.0, 0.0, 1.0]))
            o1 = _u2w(R @ np.array([1.0, 0.0, 0.0]))
            o2 = _u2w(R @ np.array([0.0, 1.0, 0.0]))
            kn = _axis_of(n, where, "plane normal")
            k1, k2 = _axis_of(o1, where, "plane x axis"), _axis_of(o2, where, "plane y axis")
            ext = [(k1, scale[0]), (k2, scale[1])]
            if scale[0] <= 0 or scale[1] <= 0:
                raise SceneError(f"{where}: fields 'ScaleX'/'ScaleY': a plane needs positive sizes, got {scale[:2]}")
            n = np.array(_snap(n, kn))
            planes.append((lineno, loc, n, ext, (_snap(o1, k1), _snap(o2, k2), (float(scale[0]), float(scale[1])))))
            continue
        kind = _TYPES[typ]
        if np.any(scale <= 0):
            raise SceneError(f"{where}: fields 'ScaleX/Y/Z': expected positive half extents, got {scale.tolist()}")
        axis = 2
        h = scale.copy()
        if kind == "cylinder":
            ax_vec = _u2w(R @ np.array([0.0, 0.0, 1.0]))
            axis = _axis_of(ax_vec, where, "cylinder axis")
            h = np.full(3, scale[0])
            h[axis] = scale[2]
            if not math.isclose(scale[0], scale[1], rel_tol=1e-6):
                raise SceneError(f"{where}: fields 'ScaleX'/'ScaleY': a cylinder needs equal radii, got {scale[:2]}")
        if kind == "sphere" and not (math.isclose(scale[0], scale[1]) and math.isclose(scale[0], scale[2])):
            raise SceneError(f"{where}: fields 'ScaleX/Y/Z': a sphere needs equal half extents, got {scale.tolist()}")
        nm = rec.get("Name")
        raw_obs.append((lineno, kind, loc, h, axis, str(nm) if nm is not None else None))
    # the tunnel from the walls
    if planes:
        normals_axes = sorted({int(np.argmax(np.abs(p[2]))) for p in planes})
        if len(normals_axes) != 2 or len(planes) != 4:
            raise SceneError(
                f"{path}: expected 4 planes facing two axes (a tunnel), got {len(planes)} facing axes {normals_axes}"
            )
        along_axis = 3 - sum(normals_axes)
        inferred = {0: "forward", 1: "right", 2: "upward"}[along_axis]
        lo, hi = np.zeros(3), np.zeros(3)
        a_lo, a_hi = [], []
        for _lineno, loc, n, ext, _w in planes:
            k = int(np.argmax(np.abs(n)))
            if n[k] > 0:
                lo[k] = loc[k]
            else:
                hi[k] = loc[k]
            for ax, half in ext:
                if ax == along_axis:
                    a_lo.append(loc[ax] - half)
                    a_hi.append(loc[ax] + half)
        if not a_lo:
            raise SceneError(f"{path}: no plane extends along the tunnel axis {along_axis}")
        lo[along_axis], hi[along_axis] = min(a_lo), max(a_hi)
    else:
        inferred = None
    direction = direction or inferred
    if direction is None:
        raise SceneError(f"{path}: no planes to infer the tunnel from; give the direction")
    if direction not in DIRECTIONS:
        raise SceneError(f"direction: expected one of {DIRECTIONS}, got {direction!r}")
    if planes and direction != inferred:
        raise SceneError(f"{path}: the walls make a {inferred} tunnel, not {direction}")
    if isinstance(origin, str):
        if origin != "auto":
            raise SceneError(f"origin: expected 'auto' or 3 numbers, got {origin!r}")
        off = np.zeros(3)
        if planes:
            for k in range(3):
                if k != along_axis:
                    off[k] = 0.5 * (lo[k] + hi[k])
    else:
        off = np.asarray(origin, dtype=float)
    if planes:
        lo, hi = lo - off, hi - off
        t_axis = along_axis
        sign = 1 if direction != "right" else -1
        cross = [k for k in range(3) if k != t_axis]
        width, height = hi[cross[0]] - lo[cross[0]], hi[cross[1]] - lo[cross[1]]
        if sign > 0:
            margin, end = -lo[t_axis], hi[t_axis]
        else:
            margin, end = hi[t_axis], -lo[t_axis]
        try:
            tunnel = Tunnel(direction=direction, length=float(end - margin), width=float(width),
                            height=float(height), margin=float(margin))
        except SceneError as err:
            raise SceneError(f"{path}: the walls give {err}") from None
        # the file's walls, in file order (the authors' obstacle order) with their own extents
        walls = []
        for i, (_lineno, loc, n, _ext, (t1, t2, half)) in enumerate(planes):
            k = int(np.argmax(np.abs(n)))
            walls.append(Wall(id=i, name=f"wall_{_WALL_NAMES[k][0 if n[k] > 0 else 1]}",
                              point=tuple(float(x) for x in loc - off), normal=(float(n[0]), float(n[1]), float(n[2])),
                              t1=t1, t2=t2, half_size=half))
    else:
        tunnel = Tunnel(direction=direction)
        walls = []
    obstacles = []
    for i, (lineno, kind, loc, h, axis, nm) in enumerate(raw_obs):
        try:
            obstacles.append(Obstacle(id=i, kind=kind, center=tuple(loc - off), half_extents=tuple(h),
                                      axis=axis, name=nm or ""))
        except SceneError as err:
            raise SceneError(f"{path} line {lineno}: {err}") from err
    try:
        return Scene(tunnel=tunnel, obstacles=tuple(obstacles), name=name or path.stem, walls=tuple(walls))
    except SceneError as err:
        raise SceneError(f"{path}: {err}") from None


def _plane_rotation(normal_u: np.ndarray) -> tuple[float, float, float]:
    k = int(np.argmax(np.abs(normal_u)))
    s = normal_u[k] > 0
    return {
        (2, True): (0.0, 0.0, 0.0),
        (2, False): (180.0, 0.0, 0.0),
        (0, True): (0.0, -90.0, 0.0),
        (0, False): (0.0, 90.0, 0.0),
        (1, True): (90.0, 0.0, 0.0),
        (1, False): (-90.0, 0.0, 0.0),
    }[(k, bool(s))]


def _r(x: float) -> float:
    return round(float(x), 6) + 0.0


def write_authors_scene(scene: Scene, path: str | Path, origin: tuple[float, float, float] = (0.0, 0.0, 0.0)) -> None:
    """Write the authors' JSON-lines file (4 planes, then the obstacles)."""
    off = np.asarray(origin, dtype=float)
    lines = []
    for w in scene.walls:
        n_u = _u2w(np.asarray(w.normal))
        roll, pitch, yaw = _plane_rotation(n_u)
        R = _unreal_rotation(roll, pitch, yaw)
        o1 = _u2w(R @ np.array([1.0, 0.0, 0.0]))
        o2 = _u2w(R @ np.array([0.0, 1.0, 0.0]))
        t1_axis = int(np.argmax(np.abs(w.t1)))
        sizes = []
        for o in (o1, o2):
            k = int(np.argmax(np.abs(o)))
            sizes.append(w.half_size[0] if k == t1_axis else w.half_size[1])
        loc = _u2w(np.asarray(w.point) + off) * 100.0
        lines.append({"Type": "Plane", "LocationX": _r(loc[0]), "LocationY": _r(loc[1]), "LocationZ": _r(loc[2]),
                      "RotationRoll": roll, "RotationPitch": pitch, "RotationYaw": yaw,
                      "ScaleX": _r(sizes[0]), "ScaleY": _r(sizes[1]), "ScaleZ": 1.0})
    inv = {v: k for k, v in _TYPES.items()}
    for o in scene.obstacles:
        loc = _u2w(np.asarray(o.center) + off) * 100.0
        roll = pitch = 0.0
        scale = list(o.half_extents)
        if o.kind == "cylinder":
            r = o.radius
            scale = [r, r, o.half_extents[o.axis]]
            if o.axis == 0:
                pitch = -90.0
            elif o.axis == 1:
                roll = 90.0
        lines.append({"Type": inv[o.kind], "Name": o.name, "LocationX": _r(loc[0]), "LocationY": _r(loc[1]),
                      "LocationZ": _r(loc[2]), "RotationRoll": roll, "RotationPitch": pitch, "RotationYaw": 0.0,
                      "ScaleX": _r(scale[0]), "ScaleY": _r(scale[1]), "ScaleZ": _r(scale[2])})
    replace_text(path, "".join(json.dumps(rec) + "\n" for rec in lines))


# ----------------------------------------------------------------------------- native format


def scene_to_dict(scene: Scene) -> dict[str, Any]:
    """The native JSON object of a scene."""
    t = scene.tunnel
    return {
        "format": _FORMAT,
        "version": 1,
        "units": "m",
        "frame": "world: right-handed, z up; forward tunnel +x, right tunnel -y, upward tunnel +z",
        "name": scene.name,
        "seed": scene.seed,
        "tunnel": {"direction": t.direction, "length": t.length, "width": t.width, "height": t.height,
                   "margin": t.margin},
        "obstacles": [
            {"id": o.id, "name": o.name, "kind": o.kind, "center": list(o.center),
             "half_extents": list(o.half_extents), "axis": o.axis}
            for o in scene.obstacles
        ],
    }


def _get(d: dict, key: str, where: str, types: tuple, default: Any = ...) -> Any:
    if key not in d:
        if default is not ...:
            return default
        raise SceneError(f"{where}.{key}: missing")
    v = d[key]
    if not isinstance(v, types) or isinstance(v, bool) and bool not in types:
        raise SceneError(f"{where}.{key}: expected {'/'.join(t.__name__ for t in types)}, got {v!r}")
    return v


def _vec(d: dict, key: str, where: str) -> tuple[float, float, float]:
    v = _get(d, key, where, (list,))
    if len(v) != 3 or not all(isinstance(x, int | float) and not isinstance(x, bool) and math.isfinite(x) for x in v):
        raise SceneError(f"{where}.{key}: expected 3 finite numbers, got {v!r}")
    return (float(v[0]), float(v[1]), float(v[2]))


def scene_from_dict(d: Any, source: str = "<dict>") -> Scene:
    """Build a scene from the native JSON object; errors name ``source`` and the JSON path."""
    if not isinstance(d, dict):
        raise SceneError(f"{source}: expected a JSON object, got {type(d).__name__}")
    if d.get("format") != _FORMAT:
        raise SceneError(f"{source}: format: expected {_FORMAT!r}, got {d.get('format')!r}")
    if d.get("version") != 1:
        raise SceneError(f"{source}: version: expected 1, got {d.get('version')!r}")
    td = _get(d, "tunnel", source, (dict,))
    try:
        tunnel = Tunnel(
            direction=_get(td, "direction", f"{source}: tunnel", (str,)),
            length=float(_get(td, "length", f"{source}: tunnel", (int, float), 50.0)),
            width=float(_get(td, "width", f"{source}: tunnel", (int, float), 5.0)),
            height=float(_get(td, "height", f"{source}: tunnel", (int, float), 5.0)),
            margin=float(_get(td, "margin", f"{source}: tunnel", (int, float), 2.0)),
        )
    except SceneError as err:
        raise SceneError(f"{source}: {err}") if not str(err).startswith(source) else err from None
    obs = []
    listed = _get(d, "obstacles", source, (list,))
    if len(listed) > MAX_OBSTACLES:
        raise SceneError(f"{source}: obstacles: at most {MAX_OBSTACLES} per scene, got {len(listed)}")
    for i, od in enumerate(listed):
        where = f"{source}: obstacles[{i}]"
        if not isinstance(od, dict):
            raise SceneError(f"{where}: expected an object, got {od!r}")
        try:
            obs.append(
                Obstacle(
                    id=int(_get(od, "id", where, (int,), i)),
                    kind=_get(od, "kind", where, (str,)),
                    center=_vec(od, "center", where),
                    half_extents=_vec(od, "half_extents", where),
                    axis=int(_get(od, "axis", where, (int,), 2)),
                    name=str(_get(od, "name", where, (str,), "")),
                )
            )
        except SceneError as err:
            msg = str(err)
            raise SceneError(msg if msg.startswith(where) else f"{where}: {msg}") from None
    seed = d.get("seed")
    if seed is not None and (not isinstance(seed, int) or isinstance(seed, bool)):
        raise SceneError(f"{source}: seed: expected an integer or null, got {seed!r}")
    try:
        return Scene(tunnel=tunnel, obstacles=tuple(obs), name=str(d.get("name") or ""), seed=seed)
    except SceneError as err:
        raise SceneError(f"{source}: {err}") from None


def write_native_scene(scene: Scene, path: str | Path) -> None:
    replace_text(path, json.dumps(scene_to_dict(scene), indent=2) + "\n")


def read_native_scene(path: str | Path) -> Scene:
    path = Path(path)
    text = _read(path)
    try:
        d = parse_json(text)
    except json.JSONDecodeError as err:
        raise SceneError(f"{path}: not valid JSON (line {err.lineno}, column {err.colno}: {err.msg})") from err
    except InputTooLarge as err:
        raise SceneError(f"{path}: {err}") from None
    return scene_from_dict(d, source=str(path))


def _read(path: Path) -> str:
    """The text of a scene file (either format), within the file-size limit."""
    try:
        return read_text(path)
    except InputTooLarge as err:
        raise SceneError(f"{path}: {err}") from None
    except UnicodeDecodeError as err:
        raise SceneError(f"{path}: not UTF-8 text ({err.reason} at byte {err.start})") from None
    except OSError as err:
        raise SceneError(f"{path}: cannot read ({err.strerror or err})") from err


def _fmt(path: Path, fmt: str) -> str:
    if fmt != "auto":
        if fmt not in ("authors", "native"):
            raise SceneError(f"format: expected 'auto', 'authors' or 'native', got {fmt!r}")
        return fmt
    return "native" if path.suffix.lower() == ".json" else "authors"


def load_scene(path: str | Path, fmt: str = "auto", direction: str | None = None) -> Scene:
    """Read a scene file (``.json``: native; anything else: the authors' JSON lines)."""
    path = Path(path)
    if _fmt(path, fmt) == "native":
        scene = read_native_scene(path)
        if direction is not None and direction != scene.direction:
            raise SceneError(f"{path}: the scene is a {scene.direction} tunnel, not {direction}")
        return scene
    return read_authors_scene(path, direction=direction)


def save_scene(scene: Scene, path: str | Path, fmt: str = "auto") -> None:
    """Write a scene file (``.json``: native; anything else: the authors' JSON lines)."""
    path = Path(path)
    if _fmt(path, fmt) == "native":
        write_native_scene(scene, path)
    else:
        write_authors_scene(scene, path)
