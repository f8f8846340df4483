"""Vest layouts: which actuator sits where, on which chain, and how to load one.

A :class:`Layout` is an immutable list of :class:`Actuator` (global id, chain,
address, body-frame direction, optional position and name), the firmware it
runs, the id mapping of the host scripts and the units switched on when the
vest opens (``startup``, e.g. the power converters at address 0). Layouts are
read from and written to the JSON format described in ``docs/layout-format.md``;
every problem raises :class:`LayoutError` naming the file, the JSON path of the
field and the value.

Directions follow the project's body frame FLU (x forward, y left, z up):
``theta`` from straight up, ``phi`` from forward towards the left, in radians.
An actuator may also carry ``raw``: its direction exactly as written in the
source it was taken from (e.g. the authors' actuator file), not normalised; the
``paper`` CBF preset compares obstacle directions with these, as the authors did.
"""

from __future__ import annotations

import difflib
import functools
import json
import math
import os
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from aerohaptix._durable import replace_text
from aerohaptix.protocol import (
    FIRMWARE_PROFILES,
    MAX_ADDRESS,
    MAX_CHAIN,
    MAX_DUTY,
    MAX_FREQ,
    BleCommand,
    FirmwareProfile,
    firmware_profile,
)

__all__ = [
    "BUILTIN_LAYOUTS",
    "DIRECTION_TOLERANCE",
    "LAYOUT_FORMAT",
    "LAYOUT_VERSION",
    "Actuator",
    "Layout",
    "LayoutError",
    "angles_from_direction",
    "builtin_layout",
    "direction_from_angles",
    "layout_to_json",
    "load_layout",
    "save_layout",
]

LAYOUT_FORMAT = "aerohaptix-layout"
LAYOUT_VERSION = 2
"""The newest format version written; files of versions 1 and 2 are read (2 adds ``raw``)."""
_READ_VERSIONS = (1, 2)
DIRECTION_TOLERANCE = 1e-3
"""Largest accepted deviation of a direction's norm from 1."""
BUILTIN_LAYOUTS: tuple[str, ...] = ("aerohaptix-32", "ideal-32")
"""Names :func:`builtin_layout` and :func:`load_layout` accept."""

_MISSING: Any = object()
_FIRMWARES = tuple(FIRMWARE_PROFILES)
_TOP_KEYS = ("format", "version", "name", "firmware", "id_mapping", "actuators", "startup")
_TOP_REQUIRED = ("format", "version", "name", "firmware", "id_mapping", "actuators")
_ACT_KEYS = ("id", "chain", "address", "name", "direction", "raw", "position")
_RAW_AGREEMENT = 1e-2
"""Largest accepted |raw / |raw| - direction| (the two must name the same direction)."""
_START_KEYS = ("chain", "address", "duty", "freq")


class LayoutError(ValueError):
    """A layout that cannot be used; names the file, the field (JSON path) and the value.

    Attributes: ``source`` (file or ``"<dict>"``), ``field`` (e.g.
    ``actuators[3].direction``, or ``None``), ``value`` (the offending value,
    or ``None``) and ``reason``.
    """

    def __init__(
        self, reason: str, *, source: str = "<layout>", field: str | None = None,
        value: Any = _MISSING,
    ) -> None:
        self.source = source
        self.field = field
        self.value = None if value is _MISSING else value
        self.reason = reason
        where = f"{source}: {field}" if field else source
        got = "" if value is _MISSING else f" (got {value!r})"
        super().__init__(f"{where}: {reason}{got}")


# --------------------------------------------------------------------------- field checks


def _join(path: str, key: str | int) -> str:
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else key


def _is_int(v: Any) -> bool:
    return isinstance(v, int | np.integer) and not isinstance(v, bool | np.bool_)


def _is_real(v: Any) -> bool:
    return isinstance(v, int | float | np.integer | np.floating) and not isinstance(
        v, bool | np.bool_
    )


def _int_field(v: Any, lo: int, hi: int | None, path: str, src: str) -> int:
    if not _is_int(v):
        raise LayoutError("must be an integer", source=src, field=path, value=v)
    v = int(v)
    if v < lo or (hi is not None and v > hi):
        rng = f"{lo}..{hi}" if hi is not None else f">= {lo}"
        raise LayoutError(f"must be in {rng}", source=src, field=path, value=v)
    return v


def _vec3(v: Any, path: str, src: str) -> tuple[float, float, float]:
    if isinstance(v, np.ndarray):
        v = v.tolist()
    if not isinstance(v, list | tuple) or len(v) != 3 or not all(_is_real(x) for x in v):
        raise LayoutError("must be a list of 3 numbers", source=src, field=path, value=v)
    out = (float(v[0]), float(v[1]), float(v[2]))
    if not all(math.isfinite(x) for x in out):
        raise LayoutError("must be 3 finite numbers", source=src, field=path, value=list(v))
    return out


def _direction(v: Any, path: str, src: str) -> tuple[float, float, float]:
    d = _vec3(v, path, src)
    norm = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
    if abs(norm - 1.0) > DIRECTION_TOLERANCE:
        raise LayoutError(
            f"must be a unit vector: its norm is {norm:.6g} (tolerance {DIRECTION_TOLERANCE:g}; "
            "layouts are not normalised silently, fix the file)",
            source=src, field=path, value=list(d),
        )
    return d


def _raw(v: Any, direction: tuple[float, float, float], path: str, src: str
         ) -> tuple[float, float, float]:
    r = _vec3(v, path, src)
    n = math.sqrt(r[0] * r[0] + r[1] * r[1] + r[2] * r[2])
    if n == 0.0:
        raise LayoutError("must not be the zero vector", source=src, field=path, value=list(r))
    dev = max(abs(r[k] / n - direction[k]) for k in range(3))
    if dev > _RAW_AGREEMENT:
        raise LayoutError(
            f"does not point where direction {list(direction)} does (they differ by {dev:.3g} "
            f"after normalising; tolerance {_RAW_AGREEMENT:g})", source=src, field=path, value=list(r))
    return r


def _check_keys(obj: Mapping[str, Any], known: Sequence[str], path: str, src: str) -> None:
    for k in obj:
        if k not in known:
            close = difflib.get_close_matches(str(k), known, n=1)
            hint = f"; did you mean {close[0]!r}?" if close else ""
            raise LayoutError(
                f"unknown key {k!r}{hint} (known: {', '.join(known)})",
                source=src, field=_join(path, str(k)),
            )


def _require(obj: Mapping[str, Any], keys: Sequence[str], path: str, src: str) -> None:
    for k in keys:
        if k not in obj:
            raise LayoutError("is missing", source=src, field=_join(path, k))


# --------------------------------------------------------------------------- values


@dataclass(frozen=True)
class Actuator:
    """One vibration unit of the vest.

    ``id`` is the global id used by host scripts, ``chain``/``address`` where it
    sits on the wire, ``direction`` the body-frame unit vector it renders,
    ``position`` its place on the body (metres, body frame) if known, ``raw``
    the direction as written in its source (not normalised), if known.
    """

    id: int
    chain: int
    address: int
    direction: tuple[float, float, float]
    position: tuple[float, float, float] | None = None
    name: str | None = None
    raw: tuple[float, float, float] | None = None

    def __post_init__(self) -> None:
        src = "<Actuator>"
        s = object.__setattr__
        s(self, "id", _int_field(self.id, 0, None, "id", src))
        s(self, "chain", _int_field(self.chain, 0, MAX_CHAIN, "chain", src))
        s(self, "address", _int_field(self.address, 0, MAX_ADDRESS, "address", src))
        s(self, "direction", _direction(self.direction, "direction", src))
        if self.position is not None:
            s(self, "position", _vec3(self.position, "position", src))
        if self.name is not None and not isinstance(self.name, str):
            raise LayoutError("must be a string", source=src, field="name", value=self.name)
        if self.raw is not None:
            s(self, "raw", _raw(self.raw, self.direction, "raw", src))

    def to_dict(self, *, with_wire: bool = True) -> dict[str, Any]:
        """JSON-ready dict (``chain``/``address`` left out when ``with_wire`` is false)."""
        d: dict[str, Any] = {"id": self.id}
        if with_wire:
            d["chain"] = self.chain
            d["address"] = self.address
        if self.name is not None:
            d["name"] = self.name
        d["direction"] = list(self.direction)
        if self.raw is not None:
            d["raw"] = list(self.raw)
        if self.position is not None:
            d["position"] = list(self.position)
        return d


def _startup_command(chain: Any, address: Any, duty: Any, freq: Any, path: str, src: str
                     ) -> BleCommand:
    return BleCommand(
        _int_field(chain, 0, MAX_CHAIN, _join(path, "chain"), src),
        _int_field(address, 0, MAX_ADDRESS, _join(path, "address"), src),
        True,
        _int_field(duty, 0, MAX_DUTY, _join(path, "duty"), src),
        _int_field(freq, 0, MAX_FREQ, _join(path, "freq"), src),
    )


class Layout:
    """An immutable vest description: actuators in layout order plus start-up units.

    ``per_chain`` is the host scripts' id mapping (``chain = id // per_chain``,
    ``address = id % per_chain``; the lab used 30 and 16) or ``None`` for an
    explicit mapping. ``startup`` holds the start commands (as
    :class:`~aerohaptix.protocol.BleCommand`) the vest sends when it opens.
    Cross-field rules (unique ids and wire places, units per chain, mapping
    agreement) are checked here; errors name ``actuators[i]``/``startup[i]``
    in ``source``.
    """

    __slots__ = (
        "_name", "_firmware", "_actuators", "_startup", "_per_chain", "_source",
        "_directions", "_raw", "_ids", "_index", "_by_chain",
    )

    def __init__(
        self,
        name: str,
        firmware: str,
        actuators: Iterable[Actuator],
        startup: Iterable[BleCommand] = (),
        *,
        per_chain: int | None = None,
        source: str = "<Layout>",
    ) -> None:
        src = source
        if not isinstance(name, str) or not name:
            raise LayoutError("must be a non-empty string", source=src, field="name", value=name)
        if firmware not in _FIRMWARES:
            raise LayoutError(
                f"must be one of {', '.join(map(repr, _FIRMWARES))}",
                source=src, field="firmware", value=firmware,
            )
        profile = firmware_profile(firmware)
        if per_chain is not None:
            per_chain = _int_field(per_chain, 1, MAX_ADDRESS + 1, "id_mapping.per_chain", src)
        acts = tuple(actuators)
        for i, a in enumerate(acts):
            if not isinstance(a, Actuator):
                raise LayoutError("must be an Actuator", source=src, field=f"actuators[{i}]",
                                  value=a)
        boot = tuple(startup)
        for i, c in enumerate(boot):
            if not isinstance(c, BleCommand) or not c.start:
                raise LayoutError("must be a start BleCommand", source=src,
                                  field=f"startup[{i}]", value=c)
        if not acts:
            raise LayoutError("must list at least one actuator", source=src, field="actuators",
                              value=[])

        index: dict[int, int] = {}
        places: dict[tuple[int, int], str] = {}
        counts: dict[int, int] = {}

        def claim(p: str, chain: int, address: int) -> None:
            """Check the unit at ``p`` against the firmware and the units before it."""
            if chain >= profile.max_chains:
                raise LayoutError(f"must be < {profile.max_chains} for firmware {firmware}",
                                  source=src, field=f"{p}.chain", value=chain)
            if (chain, address) in places:
                raise LayoutError(f"chain {chain} address {address} is already used by "
                                  f"{places[chain, address]}", source=src,
                                  field=f"{p}.address", value=address)
            places[chain, address] = p
            counts[chain] = counts.get(chain, 0) + 1

        for i, c in enumerate(boot):
            claim(f"startup[{i}]", c.chain, c.address)
        for i, a in enumerate(acts):
            p = f"actuators[{i}]"
            if a.id in index:
                raise LayoutError(f"duplicate id: actuators[{index[a.id]}] has it too",
                                  source=src, field=f"{p}.id", value=a.id)
            index[a.id] = i
            if per_chain is not None:
                if a.address >= per_chain:
                    raise LayoutError(f"must be < per_chain = {per_chain}", source=src,
                                      field=f"{p}.address", value=a.address)
                if a.chain * per_chain + a.address != a.id:
                    raise LayoutError(
                        f"does not match chain {a.chain} address {a.address} under "
                        f"per_chain = {per_chain} (expected id {a.chain * per_chain + a.address})",
                        source=src, field=f"{p}.id", value=a.id)
            claim(p, a.chain, a.address)
            if counts[a.chain] > profile.max_units_per_chain:
                raise LayoutError(
                    f"chain {a.chain} carries more than {profile.max_units_per_chain} units "
                    f"(the limit of firmware {firmware}, start-up units included)",
                    source=src, field=f"{p}.chain", value=a.chain)

        self._name = name
        self._firmware = firmware
        self._actuators = acts
        self._startup = boot
        self._per_chain = per_chain
        self._source = source
        self._index = index
        d = np.array([a.direction for a in acts], dtype=np.float64).reshape(-1, 3)
        d.flags.writeable = False
        self._directions = d
        with_raw = [a.raw is not None for a in acts]
        if any(with_raw) and not all(with_raw):
            i = with_raw.index(False)
            raise LayoutError("is missing: give raw directions for every actuator or for none",
                              source=src, field=f"actuators[{i}].raw")
        raw = None
        if all(with_raw):
            raw = np.array([a.raw for a in acts], dtype=np.float64).reshape(-1, 3)
            raw.flags.writeable = False
        self._raw = raw
        ids = np.array([a.id for a in acts], dtype=np.int64)
        ids.flags.writeable = False
        self._ids = ids
        by_chain: dict[int, list[Actuator]] = {}
        for a in acts:
            by_chain.setdefault(a.chain, []).append(a)
        self._by_chain = {g: tuple(sorted(v, key=lambda a: a.address))
                          for g, v in sorted(by_chain.items())}

    # ------------------------------------------------------------------ read-only views
    @property
    def name(self) -> str:
        """The layout's name."""
        return self._name

    @property
    def firmware(self) -> str:
        """Firmware profile name ("v1" or "v2")."""
        return self._firmware

    @property
    def profile(self) -> FirmwareProfile:
        """The :class:`~aerohaptix.protocol.FirmwareProfile` of :attr:`firmware`."""
        return firmware_profile(self._firmware)

    @property
    def actuators(self) -> tuple[Actuator, ...]:
        """Actuators in layout order."""
        return self._actuators

    @property
    def startup(self) -> tuple[BleCommand, ...]:
        """Start commands sent when the vest opens (e.g. power converters)."""
        return self._startup

    @property
    def per_chain(self) -> int | None:
        """Units per chain of the id mapping, or ``None`` for an explicit mapping."""
        return self._per_chain

    @property
    def id_mapping(self) -> dict[str, int] | str:
        """The id mapping as written in the file: ``{"per_chain": n}`` or ``"explicit"``."""
        return "explicit" if self._per_chain is None else {"per_chain": self._per_chain}

    @property
    def source(self) -> str:
        """Where the layout came from (file path, builtin name or ``<dict>``)."""
        return self._source

    @property
    def directions(self) -> np.ndarray:
        """(N, 3) float64 read-only body-frame unit vectors, in layout order."""
        return self._directions

    @property
    def raw_directions(self) -> np.ndarray | None:
        """(N, 3) float64 read-only directions as written in the source (not normalised), or None."""
        return self._raw

    @property
    def ids(self) -> np.ndarray:
        """(N,) int64 read-only actuator ids, in layout order."""
        return self._ids

    @property
    def positions(self) -> np.ndarray | None:
        """(N, 3) float64 positions if every actuator has one, else ``None``."""
        if any(a.position is None for a in self._actuators):
            return None
        p = np.array([a.position for a in self._actuators], dtype=np.float64)
        p.flags.writeable = False
        return p

    def index_of(self, actuator_id: int) -> int:
        """Position in layout order of the actuator with id ``actuator_id``."""
        try:
            return self._index[int(actuator_id)]
        except (KeyError, TypeError, ValueError):
            raise LayoutError("no actuator with this id", source=self._source, field="id",
                              value=actuator_id) from None

    def chains(self) -> list[int]:
        """Sorted chains that carry actuators."""
        return list(self._by_chain)

    def units_on_chain(self, chain: int) -> tuple[Actuator, ...]:
        """Actuators on ``chain``, sorted by address (empty if none)."""
        return self._by_chain.get(chain, ())

    def with_positions(self, positions: Any) -> Layout:
        """A copy with ``positions`` ((N, 3), metres, body frame) set in layout order."""
        p = np.asarray(positions, dtype=np.float64)
        if p.shape != (len(self), 3):
            raise LayoutError(f"must have shape ({len(self)}, 3)", source=self._source,
                              field="positions", value=p.shape)
        acts = [
            Actuator(a.id, a.chain, a.address, a.direction, tuple(p[i]), a.name, a.raw)
            for i, a in enumerate(self._actuators)
        ]
        return Layout(self._name, self._firmware, acts, self._startup,
                      per_chain=self._per_chain, source=self._source)

    def __len__(self) -> int:
        return len(self._actuators)

    def __iter__(self) -> Iterator[Actuator]:
        return iter(self._actuators)

    def __getitem__(self, i: int) -> Actuator:
        return self._actuators[i]

    def _key(self) -> tuple[Any, ...]:
        return (self._name, self._firmware, self._actuators, self._startup, self._per_chain)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Layout):
            return NotImplemented
        return self._key() == other._key()

    def __hash__(self) -> int:
        return hash(self._key())

    def __repr__(self) -> str:
        return (f"Layout(name={self._name!r}, firmware={self._firmware!r}, "
                f"{len(self)} actuators on chains {self.chains()}, "
                f"{len(self._startup)} start-up units)")

    # ------------------------------------------------------------------ dict form
    def to_dict(self) -> dict[str, Any]:
        """The JSON document of this layout (see ``docs/layout-format.md``)."""
        return {
            "format": LAYOUT_FORMAT,
            # the oldest version that holds this layout, so older readers still read it
            "version": LAYOUT_VERSION if self._raw is not None else 1,
            "name": self._name,
            "firmware": self._firmware,
            "id_mapping": self.id_mapping,
            "actuators": [a.to_dict() for a in self._actuators],
            "startup": [
                {"chain": c.chain, "address": c.address, "duty": c.duty, "freq": c.freq}
                for c in self._startup
            ],
        }

    @classmethod
    def from_dict(cls, d: Any, source: str = "<dict>") -> Layout:
        """Build a layout from its JSON document, checking every field."""
        src = source
        if not isinstance(d, Mapping):
            raise LayoutError("the document must be a JSON object", source=src,
                              value=type(d).__name__)
        fmt = d.get("format", _MISSING)
        if fmt is _MISSING:
            raise LayoutError(f"is missing (expected {LAYOUT_FORMAT!r})", source=src,
                              field="format")
        if fmt != LAYOUT_FORMAT:
            raise LayoutError(f"must be {LAYOUT_FORMAT!r}", source=src, field="format",
                              value=fmt)
        ver = d.get("version", _MISSING)
        if ver is _MISSING:
            raise LayoutError(f"is missing (expected {LAYOUT_VERSION})", source=src,
                              field="version")
        if not _is_int(ver) or ver not in _READ_VERSIONS:
            raise LayoutError(
                f"unsupported version; this aerohaptix reads {', '.join(map(str, _READ_VERSIONS))}",
                source=src, field="version", value=ver)
        _check_keys(d, _TOP_KEYS, "", src)
        _require(d, _TOP_REQUIRED, "", src)

        name = d["name"]
        if not isinstance(name, str) or not name:
            raise LayoutError("must be a non-empty string", source=src, field="name", value=name)
        firmware = d["firmware"]
        if firmware not in _FIRMWARES:
            raise LayoutError(f"must be one of {', '.join(map(repr, _FIRMWARES))}",
                              source=src, field="firmware", value=firmware)

        mapping = d["id_mapping"]
        per_chain: int | None
        if mapping == "explicit":
            per_chain = None
        elif isinstance(mapping, Mapping):
            _check_keys(mapping, ("per_chain",), "id_mapping", src)
            _require(mapping, ("per_chain",), "id_mapping", src)
            per_chain = _int_field(mapping["per_chain"], 1, MAX_ADDRESS + 1,
                                   "id_mapping.per_chain", src)
        else:
            raise LayoutError('must be "explicit" or {"per_chain": n}', source=src,
                              field="id_mapping", value=mapping)

        raw_acts = d["actuators"]
        if not isinstance(raw_acts, list):
            raise LayoutError("must be a list", source=src, field="actuators",
                              value=type(raw_acts).__name__)
        acts = [_actuator_from_dict(a, i, per_chain, src, int(ver)) for i, a in enumerate(raw_acts)]

        raw_boot = d.get("startup", [])
        if not isinstance(raw_boot, list):
            raise LayoutError("must be a list", source=src, field="startup",
                              value=type(raw_boot).__name__)
        boot = []
        for i, s in enumerate(raw_boot):
            p = f"startup[{i}]"
            if not isinstance(s, Mapping):
                raise LayoutError("must be an object", source=src, field=p, value=s)
            _check_keys(s, _START_KEYS, p, src)
            _require(s, _START_KEYS, p, src)
            boot.append(_startup_command(s["chain"], s["address"], s["duty"], s["freq"], p, src))
        return cls(name, firmware, acts, boot, per_chain=per_chain, source=source)


def _actuator_from_dict(a: Any, i: int, per_chain: int | None, src: str, version: int = 2
                        ) -> Actuator:
    p = f"actuators[{i}]"
    if not isinstance(a, Mapping):
        raise LayoutError("must be an object", source=src, field=p, value=a)
    _check_keys(a, _ACT_KEYS, p, src)
    if "raw" in a and version < 2:
        raise LayoutError("needs format version 2 (set \"version\": 2)", source=src,
                          field=f"{p}.raw")
    _require(a, ("id", "direction") if per_chain is not None else
             ("id", "chain", "address", "direction"), p, src)
    aid = _int_field(a["id"], 0, None, f"{p}.id", src)
    if per_chain is not None:
        chain_from_id, addr_from_id = divmod(aid, per_chain)
        if chain_from_id > MAX_CHAIN:
            raise LayoutError(f"gives chain {chain_from_id} under per_chain = {per_chain}; "
                              f"chains go 0..{MAX_CHAIN}", source=src, field=f"{p}.id", value=aid)
    chain = a.get("chain", _MISSING)
    address = a.get("address", _MISSING)
    if chain is not _MISSING:
        chain = _int_field(chain, 0, MAX_CHAIN, f"{p}.chain", src)
    if address is not _MISSING:
        address = _int_field(address, 0, MAX_ADDRESS, f"{p}.address", src)
    if per_chain is not None:
        if address is not _MISSING and address >= per_chain:
            raise LayoutError(f"must be < per_chain = {per_chain}", source=src,
                              field=f"{p}.address", value=address)
        if chain is _MISSING:
            chain = chain_from_id
        elif chain != chain_from_id:
            raise LayoutError(f"disagrees with id {aid} // per_chain {per_chain} = "
                              f"{chain_from_id}", source=src, field=f"{p}.chain", value=chain)
        if address is _MISSING:
            address = addr_from_id
        elif address != addr_from_id:
            raise LayoutError(f"disagrees with id {aid} % per_chain {per_chain} = "
                              f"{addr_from_id}", source=src, field=f"{p}.address", value=address)
    name = a.get("name")
    if name is not None and not isinstance(name, str):
        raise LayoutError("must be a string", source=src, field=f"{p}.name", value=name)
    direction = _direction(a["direction"], f"{p}.direction", src)
    position = a.get("position")
    if position is not None:
        position = _vec3(position, f"{p}.position", src)
    raw = a.get("raw")
    if raw is not None:
        raw = _raw(raw, direction, f"{p}.raw", src)
    return Actuator(aid, chain, address, direction, position, name, raw)


# --------------------------------------------------------------------------- files


def _dumps_compact(obj: Any) -> str:
    return json.dumps(obj, separators=(", ", ": "), allow_nan=False)


def layout_to_json(layout: Layout) -> str:
    """The layout's JSON text: one actuator or start-up unit per line."""
    d = layout.to_dict()
    lines = ["{"]
    for key in ("format", "version", "name", "firmware", "id_mapping"):
        lines.append(f"  {json.dumps(key)}: {_dumps_compact(d[key])},")
    for key in ("actuators", "startup"):
        items = d[key]
        if not items:
            lines.append(f"  {json.dumps(key)}: [],")
            continue
        lines.append(f"  {json.dumps(key)}: [")
        lines += [f"    {_dumps_compact(x)}," for x in items]
        lines[-1] = lines[-1][:-1]
        lines.append("  ],")
    lines[-1] = lines[-1][:-1]
    lines.append("}")
    return "\n".join(lines) + "\n"


def save_layout(layout: Layout, path: str | os.PathLike[str]) -> None:
    """Write ``layout`` to ``path`` in the layout JSON format."""
    if not isinstance(layout, Layout):
        raise LayoutError("must be a Layout", source=str(path), field="layout", value=layout)
    replace_text(path, layout_to_json(layout))


def _loads(text: str, source: str) -> Layout:
    from aerohaptix._limits import InputTooLarge, parse_json

    try:
        doc = parse_json(text)
    except json.JSONDecodeError as err:
        raise LayoutError(f"invalid JSON at line {err.lineno}, column {err.colno}: {err.msg}",
                          source=source) from None
    except InputTooLarge as err:
        raise LayoutError(str(err), source=source) from None
    return Layout.from_dict(doc, source=source)


def load_layout(path_or_builtin_name: str | os.PathLike[str]) -> Layout:
    """Read a layout file, or a built-in layout by name (see :data:`BUILTIN_LAYOUTS`).

    An existing file wins over a built-in of the same name.
    """
    p = Path(path_or_builtin_name)
    if isinstance(path_or_builtin_name, str) and path_or_builtin_name in BUILTIN_LAYOUTS \
            and not p.is_file():
        return builtin_layout(path_or_builtin_name)
    from aerohaptix._limits import InputTooLarge, read_text

    try:
        text = read_text(p)
    except FileNotFoundError:
        raise LayoutError(
            f"no such file (built-in layouts: {', '.join(BUILTIN_LAYOUTS)})", source=str(p)
        ) from None
    except InputTooLarge as err:
        raise LayoutError(str(err), source=str(p)) from None
    except (OSError, UnicodeDecodeError) as err:
        raise LayoutError(f"cannot read: {err}", source=str(p)) from None
    return _loads(text, str(p))


@functools.cache
def _builtin(name: str) -> Layout:
    text = resources.files("aerohaptix").joinpath("data", f"{name}.json").read_text("utf-8")
    return _loads(text, f"<builtin {name}>")


def builtin_layout(name: str = "aerohaptix-32") -> Layout:
    """A layout shipped with aerohaptix.

    ``aerohaptix-32``: the authors' vest (their ids, chains, directions as written
    in their actuator file and its order; JSON control-unit firmware ``v1-json``).
    ``ideal-32``: the idealised 4 x 8 grid of the paper's directions (ids by chain,
    exact directions, ``v1`` slots firmware), the built-in before 0.2.
    """
    if name not in BUILTIN_LAYOUTS:
        raise LayoutError(f"unknown built-in layout; known: {', '.join(BUILTIN_LAYOUTS)}",
                          source="<builtin>", field="name", value=name)
    return _builtin(name)


# --------------------------------------------------------------------------- angles


def direction_from_angles(theta: Any, phi: Any) -> np.ndarray:
    """Body-frame unit vector(s) for ``theta`` from up and ``phi`` from forward to left.

    Radians; broadcasts, returning shape ``broadcast(theta, phi).shape + (3,)``:
    forward = sin theta cos phi, left = sin theta sin phi, up = cos theta.
    """
    t = np.asarray(theta, dtype=np.float64)
    p = np.asarray(phi, dtype=np.float64)
    st = np.sin(t)
    return np.stack(np.broadcast_arrays(st * np.cos(p), st * np.sin(p), np.cos(t)), axis=-1)


def angles_from_direction(d: Any) -> tuple[Any, Any]:
    """(theta, phi) in radians of direction(s) ``d`` (..., 3); phi in [0, 2 pi).

    ``d`` need not be unit length; a zero vector raises ``ValueError``.
    """
    v = np.asarray(d, dtype=np.float64)
    if v.shape[-1:] != (3,):
        raise ValueError(f"direction must have a last axis of length 3, got shape {v.shape}")
    n = np.linalg.norm(v, axis=-1)
    if np.any(n == 0) or not np.all(np.isfinite(n)):
        raise ValueError(f"direction must be finite and non-zero, got {v.tolist()!r}")
    theta = np.arccos(np.clip(v[..., 2] / n, -1.0, 1.0))
    phi = np.mod(np.arctan2(v[..., 1], v[..., 0]), 2 * np.pi)
    phi = np.where(phi >= 2 * np.pi, 0.0, phi)
    if v.ndim == 1:
        return float(theta), float(phi)
    return theta, phi
