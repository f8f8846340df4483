"""The perceptual data set: one row per trial of the pointing study.

Schema (``COLUMNS``, in this order):

============  =======  =====================================================
participant   str      participant identifier (non-empty)
actuator      int      actuator id of the cue (>= 0)
repetition    int      repetition index of that actuator for that participant (>= 0)
x, y, z       float    body position of the actuator, metres, body frame FLU
theta         float    perceived direction, rad from +z (up), in [0, pi]
phi           float    perceived direction, rad from +x (forward) towards +y (left),
                       in (-pi, pi] (-pi is accepted and stored as +pi)
time          float    trial time, seconds since the Unix epoch (>= 0)
============  =======  =====================================================

Files are CSV (header row, one trial per line) or Parquet. Every reader and writer
validates; a :class:`DatasetError` names the file, the row (1-based data row; the CSV
line is row + 1) and the field at fault.
"""

from __future__ import annotations

import csv
import io
import math
import os
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from aerohaptix import _durable
from aerohaptix._durable import replacing, torn_path

__all__ = [
    "COLUMNS",
    "DatasetError",
    "append_row",
    "circular_mean",
    "circular_sd",
    "mean_spreads",
    "read_dataset",
    "repair_torn_tail",
    "summarize",
    "torn_path",
    "validate",
    "write_dataset",
]

COLUMNS: tuple[str, ...] = (
    "participant",
    "actuator",
    "repetition",
    "x",
    "y",
    "z",
    "theta",
    "phi",
    "time",
)
_INT_COLUMNS = ("actuator", "repetition")
_FLOAT_COLUMNS = ("x", "y", "z", "theta", "phi", "time")
_ANGLE_TOL = 1e-9
_MAX_POSITION_M = 10.0


class DatasetError(ValueError):
    """A data set that breaks the schema; names the file, row and field at fault."""

    def __init__(
        self,
        source: str,
        message: str,
        *,
        row: int | None = None,
        field: str | None = None,
        value: Any = None,
    ) -> None:
        self.source = str(source)
        self.row = row
        self.field = field
        self.value = value
        where = self.source
        if row is not None:
            where += f": row {row}"
        if field is not None:
            where += f", field {field!r}"
        if value is not None:
            where += f" (value {value!r})"
        super().__init__(f"{where}: {message}")


def _fail_at(
    source: str, frame: pd.DataFrame, mask: np.ndarray, field: str, message: str, raw: pd.Series
) -> None:
    bad = np.flatnonzero(mask)
    if bad.size:
        i = int(bad[0])
        value = raw.iloc[i]
        if isinstance(value, np.generic):
            value = value.item()
        raise DatasetError(source, message, row=i + 1, field=field, value=value)


def validate(df: pd.DataFrame, source: str = "<dataframe>") -> pd.DataFrame:
    """Check ``df`` against the schema and return a clean copy (schema columns, dtypes).

    Extra columns are dropped; ``phi == -pi`` is stored as ``+pi``. Raises
    :class:`DatasetError` at the first bad row and field.
    """
    if not isinstance(df, pd.DataFrame):
        raise DatasetError(source, f"expected a pandas DataFrame, got {type(df).__name__}")
    missing = [c for c in COLUMNS if c not in df.columns]
    if missing:
        raise DatasetError(
            source, f"missing column(s) {missing}; expected columns {list(COLUMNS)}"
        )
    frame = df.reset_index(drop=True)
    out = pd.DataFrame(index=frame.index)

    raw = frame["participant"]
    text = raw.astype("string")
    empty = (raw.isna() | (text.str.strip() == "")).to_numpy(dtype=bool)
    _fail_at(source, frame, empty, "participant", "participant must be a non-empty string", raw)
    out["participant"] = text.str.strip().astype(object)

    for name in _INT_COLUMNS:
        raw = frame[name]
        num = pd.to_numeric(raw, errors="coerce")
        vals = num.to_numpy(dtype=float, na_value=np.nan)
        bad = ~np.isfinite(vals)
        _fail_at(source, frame, bad, name, "expected an integer", raw)
        _fail_at(source, frame, vals != np.round(vals), name, "expected an integer", raw)
        _fail_at(source, frame, vals < 0, name, "must be >= 0", raw)
        _fail_at(source, frame, vals > 2**31, name, "must be at most 2**31", raw)
        out[name] = vals.astype(np.int64)

    for name in _FLOAT_COLUMNS:
        raw = frame[name]
        num = pd.to_numeric(raw, errors="coerce")
        vals = num.to_numpy(dtype=float, na_value=np.nan)
        _fail_at(source, frame, ~np.isfinite(vals), name, "expected a finite number", raw)
        out[name] = vals

    theta = out["theta"].to_numpy()
    bad = (theta < -_ANGLE_TOL) | (theta > math.pi + _ANGLE_TOL)
    _fail_at(source, frame, bad, "theta", "theta must lie in [0, pi] rad", frame["theta"])
    out["theta"] = np.clip(theta, 0.0, math.pi)
    phi = out["phi"].to_numpy()
    bad = (phi < -math.pi - _ANGLE_TOL) | (phi > math.pi + _ANGLE_TOL)
    _fail_at(source, frame, bad, "phi", "phi must lie in (-pi, pi] rad", frame["phi"])
    phi = np.where(phi <= -math.pi + _ANGLE_TOL, math.pi, np.minimum(phi, math.pi))
    out["phi"] = phi
    _fail_at(source, frame, out["time"].to_numpy() < 0, "time", "time must be >= 0 s", frame["time"])
    for name in ("x", "y", "z"):  # a point on a torso, metres: 1e300 m is a unit or a typing error
        _fail_at(source, frame, np.abs(out[name].to_numpy()) > _MAX_POSITION_M, name,
                 f"a position on the body must be within {_MAX_POSITION_M:g} m of its origin", frame[name])
    key = ["participant", "actuator", "repetition"]
    dup = out.duplicated(key, keep="first").to_numpy()
    if dup.any():
        i = int(np.flatnonzero(dup)[0])
        p, a, r = (out[k].iloc[i] for k in key)
        first = int(np.flatnonzero(((out[key] == [p, a, r]).all(axis=1)).to_numpy())[0])
        raise DatasetError(
            source, f"participant {p!r}, actuator {int(a)}, repetition {int(r)} already "
            f"recorded in row {first + 1} (each trial once; a file appended twice?)",
            row=i + 1, field="repetition", value=int(r))
    return out[list(COLUMNS)]


def _kind(path: Path) -> str:
    suffix = path.suffix.lower()
    if suffix == ".csv":
        return "csv"
    if suffix in (".parquet", ".pq"):
        return "parquet"
    raise DatasetError(str(path), f"unknown data-set format {suffix!r}; use .csv or .parquet")


def read_dataset(path: str | os.PathLike[str]) -> pd.DataFrame:
    """Read and validate a CSV or Parquet data set."""
    p = Path(path)
    kind = _kind(p)
    if not p.is_file():
        raise DatasetError(str(p), "no such file")
    try:
        if kind == "csv":
            df = pd.read_csv(p, dtype={"participant": str}, keep_default_na=False,
                             na_values=[""], skipinitialspace=True)
        else:
            df = pd.read_parquet(p)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, OSError, ValueError) as err:
        raise DatasetError(str(p), f"cannot read {kind}: {err}") from err
    return validate(df, source=str(p))


def write_dataset(df: pd.DataFrame, path: str | os.PathLike[str]) -> None:
    """Validate ``df`` and write it as CSV or Parquet (by the file suffix)."""
    p = Path(path)
    kind = _kind(p)
    clean = validate(df, source=str(p))
    with replacing(p) as tmp:
        if kind == "csv":
            clean.to_csv(tmp, index=False, float_format="%.17g")
        else:
            clean.to_parquet(tmp, index=False)


def append_row(path: str | os.PathLike[str], row: Mapping[str, Any]) -> None:
    """Append one validated trial to a CSV file and fsync it (header written once).

    Safe to call after every trial of a study: a crash loses at most the trial being
    written. An existing file must start with the schema header.
    """
    p = Path(path)
    if p.suffix.lower() != ".csv":
        raise DatasetError(str(p), "append_row writes CSV only (use a .csv path)")
    extra = [k for k in row if k not in COLUMNS]
    if extra:
        raise DatasetError(str(p), f"unknown field(s) {extra}", field=str(extra[0]))
    clean = validate(pd.DataFrame([dict(row)]), source=str(p))
    rec = clean.iloc[0]
    new = not p.exists() or p.stat().st_size == 0
    if not new:
        with p.open("r", newline="", encoding="utf-8") as fh:
            header = fh.readline().strip()
        if header.split(",") != list(COLUMNS):
            raise DatasetError(
                str(p), f"existing header {header!r} does not match {','.join(COLUMNS)}"
            )
    p.parent.mkdir(parents=True, exist_ok=True)
    values = [
        rec["participant"],
        int(rec["actuator"]),
        int(rec["repetition"]),
        *(repr(float(rec[c])) for c in _FLOAT_COLUMNS),
    ]
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    with p.open("ab+") as fh:
        _durable.lock_file(fh)  # two stations may share one data set: one whole line at a time
        fh.seek(0, os.SEEK_END)
        if fh.tell() == 0:
            writer.writerow(COLUMNS)
        else:
            torn = _durable.cut_torn_tail(fh, p)
            if torn is not None:
                warnings.warn(f"{p}: last line {torn[:80]!r} was incomplete (a crash?); moved it to "
                              f"{torn_path(p)} before appending", RuntimeWarning, stacklevel=2)
        writer.writerow(values)
        fh.write(buf.getvalue().encode("utf-8"))  # one write: the line goes in whole
        fh.flush()
        os.fsync(fh.fileno())


def repair_torn_tail(path: str | os.PathLike[str]) -> bool:
    """Move a torn last line of the CSV at ``path`` to :func:`torn_path` (under the file lock); True if one was."""
    return _durable.repair_torn_tail(path, "that trial will be played again", lock=True)


# --------------------------------------------------------------------------- statistics


def circular_mean(angles: np.ndarray) -> float:
    """Circular mean of angles (rad), in (-pi, pi]."""
    a = np.asarray(angles, dtype=float)
    m = math.atan2(float(np.mean(np.sin(a))), float(np.mean(np.cos(a))))
    return math.pi if m <= -math.pi else m


def circular_sd(angles: np.ndarray) -> float:
    """Circular standard deviation sqrt(-2 ln R) (rad), R the mean resultant length."""
    a = np.asarray(angles, dtype=float)
    r = math.hypot(float(np.mean(np.sin(a))), float(np.mean(np.cos(a))))
    return math.sqrt(-2.0 * math.log(min(max(r, 1e-300), 1.0)))


def _unit(theta: np.ndarray, phi: np.ndarray) -> np.ndarray:
    st = np.sin(theta)
    return np.stack([st * np.cos(phi), st * np.sin(phi), np.cos(theta)], axis=-1)


def summarize(df: pd.DataFrame) -> pd.DataFrame:
    """Per-actuator summary of a validated data set.

    Columns: ``actuator, n, x, y, z`` (mean body position), ``theta_mean`` (arithmetic),
    ``theta_sd`` (sample SD, ddof=1; theta is not periodic on [0, pi]), ``phi_mean``
    (circular mean), ``phi_sd`` (circular SD sqrt(-2 ln R)), ``mean_theta, mean_phi``
    (direction of the mean unit vector) and ``angular_dev`` (mean angle, rad, between each
    trial and that mean direction). The paper's spreads are the means of ``theta_sd``
    and ``phi_sd`` over actuators (:func:`mean_spreads`).
    """
    clean = validate(df)
    rows = []
    for act, g in clean.groupby("actuator", sort=True):
        th = g["theta"].to_numpy()
        ph = g["phi"].to_numpy()
        u = _unit(th, ph)
        m = u.mean(axis=0)
        norm = float(np.linalg.norm(m))
        md = m / norm if norm > 0 else np.array([0.0, 0.0, 1.0])
        ang = np.arccos(np.clip(u @ md, -1.0, 1.0))
        rows.append(
            {
                "actuator": int(act),
                "n": len(g),
                "x": float(g["x"].mean()),
                "y": float(g["y"].mean()),
                "z": float(g["z"].mean()),
                "theta_mean": float(th.mean()),
                "theta_sd": float(th.std(ddof=1)) if len(g) > 1 else 0.0,
                "phi_mean": circular_mean(ph),
                "phi_sd": circular_sd(ph),
                "mean_theta": float(math.acos(max(-1.0, min(1.0, md[2])))),
                "mean_phi": float(math.atan2(md[1], md[0])) if norm > 0 else 0.0,
                "angular_dev": float(ang.mean()),
            }
        )
    return pd.DataFrame(rows)


def mean_spreads(df_or_summary: pd.DataFrame) -> tuple[float, float]:
    """(mean theta SD, mean phi circular SD) over actuators, rad (the paper's 0.18, 0.53)."""
    s = df_or_summary
    if "theta_sd" not in s.columns:
        s = summarize(s)
    return float(s["theta_sd"].mean()), float(s["phi_sd"].mean())
