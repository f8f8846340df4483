"""The flight log: one columnar schema for simulated and live flights, Parquet on disk.

The frame step writes one row per frame into preallocated columns (a single numpy
assignment per row for the floats and one for the integers), so logging costs
about a microsecond a frame; the columns grow by doubling when a live flight runs
longer than planned.  :meth:`_LogBuffer.to_frame` assembles the pandas DataFrame
documented column by column in docs/loop.md; :func:`write_log` stores it as Parquet
with the flight's settings, scene and layout in the file's key-value metadata
(key ``aerohaptix``), and :func:`read_log` reads either back.
"""

from __future__ import annotations

import functools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from aerohaptix._durable import replace_text, replacing

__all__ = ["LOG_SCHEMA_VERSION", "STAGES", "FlightLog", "read_log", "write_log"]

LOG_SCHEMA_VERSION = 1
STAGES: tuple[str, ...] = ("state", "operator", "cbf", "world", "feedback", "log")
"""The frame's stages, in order; each one's cost is logged as ``cost_<stage>_ns``.

``state``: the world's state and the camera; ``operator``: what reached the skin,
then the operator's command; ``cbf``: u_ref and the global CBF (and MultiCBF);
``world``: the vehicle command and its contacts; ``feedback``: the vest or the
force device; ``log``: the log row up to its last store, the one that records these
costs (the authors' loop commanded the vehicle before the feedback too)."""

_META_KEY = b"aerohaptix"

# float columns, in the order the frame step writes them
_F = ("t", "qx", "qy", "qz", "vx", "vy", "vz", "yaw", "vcmd_x", "vcmd_y", "vcmd_z", "yaw_input",
      "u_ref_x", "u_ref_y", "u_ref_z", "u_safe_x", "u_safe_y", "u_safe_z", "force_x", "force_y", "force_z",
      "vest_wire_latency_s", "cmd_vx", "cmd_vy", "cmd_vz", "cmd_yaw_rate")
# integer columns
_I = ("collided", "collision_object", "visible_obstacles", "known_obstacles", "vibrating_obstacles",
      "vest_commands", "overrun", "incomplete", "idle")
_WALL = len(_I)  # the integer row's column of wall_ns; the stage costs follow it
_I_WIDTH = len(_I) + 1 + len(STAGES)


def _categorical(codes: np.ndarray, labels: list[str]) -> Any:
    """``pd.Categorical([labels[c] for c in codes])`` (same sorted categories), without a Python loop per frame.

    The categories are built as a plain object index and the codes are not
    re-validated (they index ``labels`` by construction): pandas' inference on
    both costs more than the rest of the column.
    """
    import pandas as pd

    used = np.unique(codes).tolist()
    strs = [labels[c] for c in used]
    cats = sorted(set(strs))
    pos = {x: i for i, x in enumerate(cats)}
    remap = np.zeros(max(len(labels), 1), dtype=np.int64)
    for c, x in zip(used, strs, strict=True):
        remap[c] = pos[x]
    return pd.Categorical.from_codes(remap[codes], dtype=_category_dtype(tuple(cats)), validate=False)


@functools.lru_cache(maxsize=256)
def _category_dtype(cats: tuple[str, ...]) -> Any:
    """The (immutable) categorical dtype of ``cats``: one per set of names, not one per log."""
    import pandas as pd

    return pd.CategoricalDtype(pd.Index(list(cats), dtype=object))


def _codes(values: list[Any]) -> tuple[np.ndarray, list[Any]]:
    """Each value's index in the list of distinct values (in first-seen order), and that list."""
    seen = list(dict.fromkeys(values))  # a frame's status or buttons: a handful of distinct objects
    if len(seen) <= 1:
        return np.zeros(len(values), dtype=np.int64), seen
    index = {x: k for k, x in enumerate(seen)}
    return np.fromiter(map(index.__getitem__, values), dtype=np.int64, count=len(values)), seen


def _fill_forward(changes: list[tuple[int, np.ndarray]], n: int, width: int) -> np.ndarray:
    """Per-frame rows from ``(frame, row)`` changes as a (width, n) int8 array (0 before the first).

    A row holds from its frame to the next change; of two changes in one frame the
    later holds.  Column-major (one contiguous array per actuator), as the
    DataFrame stores its columns.
    """
    out = np.zeros((width, n), dtype=np.int8)
    if not changes or not width or not n:
        return out
    starts = np.fromiter((c[0] for c in changes), dtype=np.int64, count=len(changes))
    rows = np.array([c[1] for c in changes], dtype=np.int8).reshape(len(changes), width)
    idx = np.searchsorted(starts, np.arange(n), side="right") - 1
    first = int(np.searchsorted(idx, 0))  # idx is sorted: frames before the first change stay 0
    out[:, first:] = rows[idx[first:]].T
    return out


class _LogBuffer:
    """Preallocated columns for ``capacity`` frames of ``n_act`` actuators and ``m_obs`` barrier rows.

    Levels sent and felt are recorded where they change (``lev_changes``,
    ``felt_changes``) and filled forward when the frame is assembled.
    """

    def __init__(self, capacity: int, n_act: int, m_obs: int, per_obstacle: bool) -> None:
        cap = max(int(capacity), 16)
        self.cap = cap
        self.n_act = n_act
        self.m_obs = m_obs
        self.per_obstacle = per_obstacle
        self.F = np.zeros((cap, len(_F)))
        # the integer columns, then wall_ns and each stage's cost: one row, one assignment a frame
        self.I = np.zeros((cap, _I_WIDTH), dtype=np.int64)
        self.cpos = np.full((cap, 3), np.nan)
        self.olev = np.zeros((cap, m_obs if per_obstacle else 0), dtype=np.int8)
        self.oact = np.full((cap, m_obs if per_obstacle else 0), -1, dtype=np.int16)
        self.status: list[Any] = []
        self.buttons: list[frozenset[str]] = []
        self.lev_changes: list[tuple[int, np.ndarray]] = []
        self.felt_changes: list[tuple[int, np.ndarray]] = []
        self.errors: dict[int, tuple[str, str]] = {}
        self.n = 0

    def grow(self) -> None:
        """Double the capacity (a live flight that runs longer than planned)."""
        cap = self.cap * 2
        for name in ("F", "I", "cpos", "olev", "oact"):
            old = getattr(self, name)
            new = np.empty((cap, *old.shape[1:]), dtype=old.dtype)
            new[: self.cap] = old
            if name == "cpos":
                new[self.cap:] = np.nan
            elif name == "oact":
                new[self.cap:] = -1
            else:
                new[self.cap:] = 0
            setattr(self, name, new)
        self.cap = cap

    @property
    def wall_ns(self) -> np.ndarray:
        """Each frame's wall clock at its start (ns since the epoch; 0 when not recorded)."""
        return self.I[:, _WALL]

    @property
    def stage(self) -> np.ndarray:
        """Each frame's cost per stage of :data:`STAGES` (ns)."""
        return self.I[:, _WALL + 1 :]

    def _along(self, scene: Any, Ft: np.ndarray) -> np.ndarray:
        """Metres along the scene's tunnel per frame (NaN without a scene), from the float columns ``Ft``."""
        if scene is None:
            return np.full(Ft.shape[1], np.nan)
        return Ft[1 + scene.tunnel.axis] * scene.tunnel.sign

    def columns(self) -> tuple[np.ndarray, np.ndarray]:
        """The float and integer columns so far, one contiguous row per column (copies).

        :meth:`to_frame` and :meth:`metrics` take them, so a finished flight
        transposes its log once.
        """
        n = self.n
        return np.ascontiguousarray(self.F[:n].T), np.ascontiguousarray(self.I[:n].T)

    def metrics(
        self, *, scene: Any, barrier: Any = None, goal: float = math.inf,
        columns: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> dict[str, Any]:
        """:func:`~aerohaptix.loop.metrics.compute_metrics` of the log, from these columns (no DataFrame)."""
        from aerohaptix.loop.metrics import metrics_from_arrays

        Ft, It = columns if columns is not None else self.columns()
        return metrics_from_arrays(Ft[0], Ft[1:4].T, self._along(scene, Ft), Ft[8:11].T, Ft[11],
                                   It[0].astype(bool), It[1], Ft[12:15].T, Ft[15:18].T,
                                   goal=goal, barrier=barrier)

    def to_frame(
        self,
        *,
        collider_names: tuple[str, ...] | None,
        obstacle_names: list[str] | None,
        scene: Any,
        columns: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> Any:
        """The log as a pandas DataFrame (columns: docs/loop.md); ``columns``: :meth:`columns`, if made already."""
        import pandas as pd

        n = self.n
        sl = slice(0, n)
        # one contiguous array per column (a copy: the log does not change when the flight goes on)
        Ft, It = columns if columns is not None else self.columns()
        n_act = self.n_act
        st_codes, st_seen = _codes(self.status[:n])
        obj = It[1]
        yaw_l = Ft[7]
        along = self._along(scene, Ft)
        names = collider_names or ()  # live worlds may not name their objects
        cols: dict[str, Any] = {
            "frame": np.arange(n),
            "t": Ft[0],
            "t_ns": np.round(Ft[0] * 1e9).astype(np.int64),
            "qx": Ft[1], "qy": Ft[2], "qz": Ft[3],
            "vx": Ft[4], "vy": Ft[5], "vz": Ft[6],
            "yaw": yaw_l,
            "quat_w": np.cos(yaw_l / 2), "quat_x": np.zeros(n), "quat_y": np.zeros(n),
            "quat_z": np.sin(yaw_l / 2),
            "along": along,
            "collided": It[0].astype(bool),
            "collision_object": obj,
            "collision_name": _categorical(obj + 1 if names else np.zeros(n, dtype=np.int64), ["", *names]),
        }
        cpos = np.ascontiguousarray(self.cpos[sl].T)
        cols.update({
            "collision_x": cpos[0], "collision_y": cpos[1], "collision_z": cpos[2],
            "vcmd_x": Ft[8], "vcmd_y": Ft[9], "vcmd_z": Ft[10],
            "yaw_input": Ft[11],
            "u_ref_x": Ft[12], "u_ref_y": Ft[13], "u_ref_z": Ft[14],
            "u_safe_x": Ft[15], "u_safe_y": Ft[16], "u_safe_z": Ft[17],
            "solver_status": _categorical(st_codes, [str(getattr(x, "value", x)) for x in st_seen]),
        })
        du = Ft[15:18] - Ft[12:15]
        c_y, s_y = np.cos(yaw_l), np.sin(yaw_l)
        cols["input_diff_x"] = c_y * du[0] + s_y * du[1]
        cols["input_diff_y"] = -s_y * du[0] + c_y * du[1]
        cols["input_diff_z"] = du[2]
        cols["input_disagreement"] = np.sqrt(du[0] * du[0] + du[1] * du[1] + du[2] * du[2])
        small = It[2:6].astype(np.int16)
        cols["visible_obstacles"] = small[0]
        cols["known_obstacles"] = small[1]
        cols["vibrating_obstacles"] = small[2]
        cols.update({_F[k]: Ft[k] for k in (18, 19, 20)})  # force_x/y/z
        cols["vest_commands"] = small[3]
        cols.update({_F[k]: Ft[k] for k in range(21, 26)})  # vest_wire_latency_s, cmd_vx/vy/vz, cmd_yaw_rate
        b_codes, b_seen = _codes(self.buttons[:n])
        cols["buttons"] = _categorical(b_codes, [",".join(sorted(b)) for b in b_seen])
        flags = It[6:9].astype(bool)
        cols["idle"] = flags[2]
        cols["overrun"] = flags[0]
        cols["incomplete"] = flags[1]
        # where and why a frame was cut short: nearly always nothing, so categorical
        err_codes = np.zeros(n, dtype=np.int64)
        stage_codes = np.zeros(n, dtype=np.int64)
        err_labels, stage_labels = [""], ["", *STAGES]
        for i, (st, e) in self.errors.items():
            if i < n:
                stage_codes[i] = stage_labels.index(st) if st in stage_labels else 0
                err_codes[i] = len(err_labels)
                err_labels.append(e)
        cols["stage"] = _categorical(stage_codes, stage_labels)
        cols["error"] = _categorical(err_codes, err_labels)
        cols["wall_ns"] = It[_WALL]
        for s_i, s_name in enumerate(STAGES):
            cols[f"cost_{s_name}_ns"] = It[_WALL + 1 + s_i]
        lev = _fill_forward(self.lev_changes, n, n_act)
        felt = _fill_forward(self.felt_changes, n, n_act)
        for k in range(n_act):
            cols[f"level_{k:02d}"] = lev[k]
        for k in range(n_act):
            cols[f"felt_{k:02d}"] = felt[k]
        if self.per_obstacle:
            olev = np.ascontiguousarray(self.olev[sl].T)
            oact = np.ascontiguousarray(self.oact[sl].T)
            for k, nm in enumerate(obstacle_names or [f"row_{j}" for j in range(self.m_obs)]):
                cols[f"obstacle_level_{nm}"] = olev[k]
                cols[f"obstacle_actuator_{nm}"] = oact[k]
        return pd.DataFrame(cols, copy=False)


@dataclass
class FlightLog:
    """A flight log read back: the per-frame ``frame`` (DataFrame) and the flight's ``meta`` (dict)."""

    frame: Any
    meta: dict[str, Any] = field(default_factory=dict)
    path: Path | None = None

    @property
    def scene(self) -> Any:
        """The flight's scene (:class:`aerohaptix.sim.Scene`), or ``None`` when the log has none."""
        d = self.meta.get("scene")
        if not d:
            return None
        from aerohaptix.sim.scenefile import scene_from_dict

        return scene_from_dict(d, source=f"{self.path or '<log>'}: metadata scene")

    @property
    def layout(self) -> Any:
        """The vest layout (:class:`aerohaptix.vest.Layout`) the flight used, or ``None``."""
        d = self.meta.get("layout")
        if not d:
            return None
        from aerohaptix.vest import Layout

        return Layout.from_dict(d, source=f"{self.path or '<log>'}: metadata layout")


def _jsonable(x: Any) -> Any:
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    if isinstance(x, Path):
        return str(x)
    return x


def write_log(frame: Any, path: str | Path, meta: dict[str, Any] | None = None) -> Path:
    """Write a flight log as Parquet with ``meta`` in its metadata (or CSV for ``.csv``, meta beside it).

    A CSV log keeps its metadata in ``<name>.meta.json`` beside it.  The file is
    written to a temporary name and renamed, so a crash never leaves half a log
    under the final name.
    """
    path = Path(path)
    meta = {"schema": LOG_SCHEMA_VERSION, **(meta or {})}
    text = json.dumps(_jsonable(meta), separators=(",", ":"))
    if path.suffix.lower() == ".csv":
        with replacing(path) as tmp:
            frame.to_csv(tmp, index=False)
            # the metadata before the log's rename: a log under its final name has its own beside it
            replace_text(path.with_name(path.name + ".meta.json"), text + "\n")
        return path
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.Table.from_pandas(frame, preserve_index=False)
    table = table.replace_schema_metadata({**(table.schema.metadata or {}), _META_KEY: text.encode()})
    with replacing(path) as tmp:
        pq.write_table(table, tmp)
    return path


def read_log(path: str | Path) -> FlightLog:
    """Read a flight log (Parquet from :func:`write_log`, or CSV) with its metadata.

    Raises :class:`~aerohaptix.loop.LoopError` naming the file when it is missing
    or not a flight log.
    """
    from aerohaptix.loop.interfaces import LoopError

    path = Path(path)
    if not path.is_file():
        raise LoopError("log", str(path), "no such file")
    if path.suffix.lower() == ".csv":
        import pandas as pd

        try:
            df = pd.read_csv(path, keep_default_na=False, na_values=[""])
        except (ValueError, UnicodeDecodeError) as err:
            raise LoopError("log", str(path), f"not a CSV flight log ({err})") from None
        side = path.with_name(path.name + ".meta.json")
        meta = _parse_meta(side.read_text(), path) if side.is_file() else {}
    else:
        import pyarrow as pa
        import pyarrow.parquet as pq

        try:
            table = pq.read_table(path)
        except (pa.ArrowException, OSError, ValueError) as err:
            raise LoopError("log", str(path), f"not a Parquet flight log ({err})") from None
        raw = (table.schema.metadata or {}).get(_META_KEY)
        meta = _parse_meta(raw, path) if raw else {}
        try:
            df = table.to_pandas()
        except (pa.ArrowException, ValueError, TypeError) as err:
            raise LoopError("log", str(path), f"not a Parquet flight log ({err})") from None
    for col in ("t", "qx", "qy", "qz"):
        if col not in df.columns:
            raise LoopError("log", str(path), f"not a flight log: no column {col!r}")
        _check_finite_column(df, col, path)
    return FlightLog(df, meta if isinstance(meta, dict) else {}, path)


def _parse_meta(raw: str | bytes, path: Path) -> Any:
    """A log's metadata JSON (depth and size limited); a bad one is a :class:`LoopError` naming the file."""
    from aerohaptix._limits import InputTooLarge, parse_json
    from aerohaptix.loop.interfaces import LoopError

    try:
        return parse_json(raw.decode("utf-8") if isinstance(raw, bytes) else raw)
    except InputTooLarge as err:
        raise LoopError("log", str(path), f"its aerohaptix metadata is refused ({err})") from None
    except ValueError:  # JSONDecodeError, UnicodeDecodeError
        raise LoopError("log", str(path), "its aerohaptix metadata is not JSON") from None


def _check_finite_column(df: Any, col: str, path: Path) -> None:
    """Time and position are numbers, finite on every row (a flight never writes otherwise)."""
    import pandas as pd

    from aerohaptix.loop.interfaces import LoopError

    raw = df[col]
    if not pd.api.types.is_numeric_dtype(raw) or pd.api.types.is_bool_dtype(raw):
        num = pd.to_numeric(raw, errors="coerce")
        i = int(np.flatnonzero(num.isna().to_numpy())[0]) if num.isna().any() else 0
        raise LoopError("log", str(path), f"column {col!r}: expected numbers, got {raw.dtype} "
                                          f"(row {i + 1} is {raw.iloc[i]!r})" if len(raw) else
                        f"column {col!r}: expected numbers, got {raw.dtype}")
    bad = np.flatnonzero(~np.isfinite(raw.to_numpy(dtype=float)))
    if bad.size:
        i = int(bad[0])
        raise LoopError("log", str(path), f"column {col!r}: expected a finite number on every row, "
                                          f"row {i + 1} is {raw.iloc[i]!r}")
