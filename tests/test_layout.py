"""Tests for aerohaptix.vest.layout: the JSON format, validation and the built-in layout."""

from __future__ import annotations

import copy
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aerohaptix.protocol import BleCommand
from aerohaptix.vest.layout import (
    BUILTIN_LAYOUTS,
    Actuator,
    Layout,
    LayoutError,
    angles_from_direction,
    builtin_layout,
    direction_from_angles,
    layout_to_json,
    load_layout,
    save_layout,
)

SETTINGS = settings(max_examples=60, deadline=None)
PAPER_THETA = (30, 60, 90, 120)
PAPER_PHI = tuple(range(0, 360, 45))


def _doc() -> dict[str, Any]:
    # the generic format checks run on the idealised layout (ids by chain and address)
    return copy.deepcopy(builtin_layout("ideal-32").to_dict())


_FRAMES = Path(__file__).parent / "data" / "authors-frames"


def _authors_rows() -> list[dict[str, str]]:
    import csv

    with (_FRAMES / "actuators.csv").open(encoding="utf-8") as f:
        return list(csv.DictReader(f))


# ----------------------------------------------------------------------------- built-in


def test_builtin_is_the_authors_vest() -> None:
    """aerohaptix-32 = the authors' actuator file: ids, order, chains, directions, start-up."""
    lay = builtin_layout()
    assert BUILTIN_LAYOUTS == ("aerohaptix-32", "ideal-32")
    assert lay.name == "aerohaptix-32" and lay.firmware == "v1-json"
    assert lay.profile.ble_protocol == "json"
    assert len(lay) == 32 and lay.per_chain == 30 and lay.chains() == [0, 1, 4, 5]
    # the facts: 151-162 (12 units), 31-37 (7), 1-5 (5), 121-128 (8)
    assert sorted(lay.ids.tolist()) == [*range(1, 6), *range(31, 38), *range(121, 129), *range(151, 163)]
    for a in lay:
        assert (a.chain, a.address) == divmod(a.id, 30)
        assert a.position is None
    rows = _authors_rows()
    assert lay.ids.tolist() == [int(r["id"]) for r in rows]  # file order
    raw = np.array([[float(r[f"file_{k}"]) for k in "xyz"] for r in rows])
    np.testing.assert_array_equal(lay.raw_directions, raw)  # as written in their file
    unit = np.array([[float(r[f"dir_{k}"]) for k in "xyz"] for r in rows])
    np.testing.assert_allclose(lay.directions, unit, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(lay.directions, axis=1), 1.0, atol=1e-9)
    # ids 159 and 125 carry 0.867 instead of 0.866 as their up component
    assert lay.raw_directions[lay.index_of(159), 2] == pytest.approx(0.867, abs=1e-4)
    assert lay.raw_directions[lay.index_of(125), 2] == pytest.approx(0.867, abs=1e-4)
    # power converters at ids 0, 30, 120, 150 with duty 1 and the study's "freq": 3, "wave": 1,
    # i.e. frequency index 3 << 1 | 1 = 7 (docs/hardware.md)
    assert [(s.chain * 30 + s.address, s.duty, s.freq, s.start) for s in lay.startup] == [
        (0, 1, 7, True), (30, 1, 7, True), (120, 1, 7, True), (150, 1, 7, True)
    ]


def test_builtin_directions_are_near_the_paper_grid() -> None:
    grid = {(t, p) for t in PAPER_THETA for p in PAPER_PHI}
    for name, tol in (("aerohaptix-32", 6e-4), ("ideal-32", 1e-9)):
        lay = builtin_layout(name)
        found = set()
        for a, d in zip(lay, lay.directions, strict=True):
            theta, phi = angles_from_direction(d)
            key = (round(math.degrees(theta)), round(math.degrees(phi)) % 360)
            found.add(key)
            expected = direction_from_angles(math.radians(key[0]), math.radians(key[1]))
            np.testing.assert_allclose(d, expected, atol=tol)
            assert a.name == f"t{key[0]}-p{key[1]:03d}"
        assert found == grid


def test_ideal_layout_facts() -> None:
    lay = builtin_layout("ideal-32")
    assert lay.name == "ideal-32" and lay.firmware == "v1" and lay.raw_directions is None
    assert lay.per_chain == 30 and lay.chains() == [0, 1, 4, 5]
    for g in lay.chains():
        assert [a.address for a in lay.units_on_chain(g)] == list(range(1, 9))
    assert lay.units_on_chain(2) == ()
    for a in lay:
        assert a.id == a.chain * 30 + a.address
    assert sorted((s.chain, s.address, s.duty, s.freq) for s in lay.startup) == [
        (g, 0, 1, 2) for g in (0, 1, 4, 5)
    ]
    assert all(s.start for s in lay.startup)
    assert lay.positions is None


def test_ideal_chain_assignment_snakes() -> None:
    lay = builtin_layout("ideal-32")
    azimuths = {0: (0, 45), 1: (90, 135), 4: (180, 225), 5: (270, 315)}
    for g, (p1, p2) in azimuths.items():
        seq = [(t, p1) for t in PAPER_THETA] + [(t, p2) for t in reversed(PAPER_THETA)]
        for a, (t, p) in zip(lay.units_on_chain(g), seq, strict=True):
            np.testing.assert_allclose(
                a.direction, direction_from_angles(math.radians(t), math.radians(p)), atol=1e-9
            )


def test_ideal_file_equals_directions_from_angles() -> None:
    from importlib import resources

    text = resources.files("aerohaptix").joinpath("data", "ideal-32.json").read_text()
    doc = json.loads(text)
    for entry in doc["actuators"]:
        t, p = (int(x) for x in entry["name"][1:].split("-p"))
        np.testing.assert_allclose(
            entry["direction"],
            direction_from_angles(math.radians(t), math.radians(p)),
            atol=1e-11,
        )


def test_raw_directions_format_rules(tmp_path: Path) -> None:
    doc = builtin_layout().to_dict()
    assert doc["version"] == 2 and all("raw" in a for a in doc["actuators"])
    assert builtin_layout("ideal-32").to_dict()["version"] == 1  # no raw: readable by older readers
    d1 = copy.deepcopy(doc)
    d1["version"] = 1
    with pytest.raises(LayoutError, match=r"actuators\[0\]\.raw: needs format version 2"):
        Layout.from_dict(d1)
    d2 = copy.deepcopy(doc)
    del d2["actuators"][4]["raw"]
    with pytest.raises(LayoutError, match=r"actuators\[4\]\.raw: is missing"):
        Layout.from_dict(d2)
    d3 = copy.deepcopy(doc)
    d3["actuators"][2]["raw"] = [0.0, 1.0, 0.0]
    with pytest.raises(LayoutError, match=r"actuators\[2\]\.raw: does not point where"):
        Layout.from_dict(d3)
    d4 = copy.deepcopy(doc)
    d4["actuators"][2]["raw"] = [0.0, 0.0, 0.0]
    with pytest.raises(LayoutError, match=r"actuators\[2\]\.raw: must not be the zero vector"):
        Layout.from_dict(d4)
    # raw values survive a save and load bit for bit
    f = tmp_path / "vest.json"
    save_layout(builtin_layout(), f)
    back = load_layout(f)
    assert back == builtin_layout()
    np.testing.assert_array_equal(back.raw_directions, builtin_layout().raw_directions)


def test_builtin_is_cached_and_by_name() -> None:
    assert load_layout("aerohaptix-32") is builtin_layout("aerohaptix-32")
    with pytest.raises(LayoutError, match=r"name.*'nope'"):
        builtin_layout("nope")


def test_layout_arrays_are_read_only() -> None:
    lay = builtin_layout()
    with pytest.raises(ValueError):
        lay.directions[0, 0] = 2.0
    with pytest.raises(ValueError):
        lay.ids[0] = 9
    assert lay.directions.dtype == np.float64 and lay.directions.shape == (32, 3)
    with pytest.raises(AttributeError):
        lay.name = "x"  # type: ignore[misc]


def test_index_of_and_iteration() -> None:
    lay = builtin_layout()
    for i, a in enumerate(lay):
        assert lay.index_of(a.id) == i
        assert lay[i] is a
        assert lay.ids[i] == a.id
    assert lay.index_of(np.int64(31)) == 12  # row 12 of the authors' actuator file
    with pytest.raises(LayoutError, match=r"id.*999"):
        lay.index_of(999)


# ----------------------------------------------------------------------------- round trips


def test_save_load_round_trip(tmp_path: Path) -> None:
    lay = builtin_layout()
    p = tmp_path / "vest.json"
    save_layout(lay, p)
    again = load_layout(p)
    assert again == lay
    assert again.source == str(p)
    assert load_layout(str(p)) == lay
    np.testing.assert_array_equal(again.directions, lay.directions)


def test_with_positions_round_trip(tmp_path: Path) -> None:
    lay = builtin_layout()
    pos = np.random.default_rng(1).normal(size=(32, 3)) * 0.1
    lay2 = lay.with_positions(pos)
    assert lay2 != lay
    np.testing.assert_array_equal(lay2.positions, pos)
    save_layout(lay2, tmp_path / "p.json")
    assert load_layout(tmp_path / "p.json") == lay2
    with pytest.raises(LayoutError, match=r"positions.*\(3, 3\)"):
        lay.with_positions(np.zeros((3, 3)))


def test_minimal_per_chain_document_derives_chain_and_address() -> None:
    doc = {
        "format": "aerohaptix-layout", "version": 1, "name": "two", "firmware": "v2",
        "id_mapping": {"per_chain": 16},
        "actuators": [{"id": 17, "direction": [0, 0, 1]}, {"id": 3, "direction": [1, 0, 0]}],
    }
    lay = Layout.from_dict(doc)
    assert [(a.chain, a.address) for a in lay] == [(1, 1), (0, 3)]
    assert lay.startup == () and lay.profile.name == "v2"
    assert lay.chains() == [0, 1]


_unit = st.tuples(
    st.floats(-1, 1), st.floats(-1, 1), st.floats(-1, 1)
).filter(lambda v: 0.1 < math.sqrt(sum(x * x for x in v)))


@st.composite
def _layouts(draw: st.DrawFn) -> Layout:
    n = draw(st.integers(1, 12))
    # chains 0..7: the boards of v1, v1-json and v2 address 8 (FirmwareProfile.max_chains)
    places = draw(
        st.lists(st.tuples(st.integers(0, 7), st.integers(0, 63)), min_size=n, max_size=n,
                 unique=True)
    )
    ids = draw(st.lists(st.integers(0, 10_000), min_size=n, max_size=n, unique=True))
    acts = []
    with_raw = draw(st.booleans())
    for (g, a), i in zip(places, ids, strict=True):
        v = np.array(draw(_unit))
        d = tuple(v / np.linalg.norm(v))
        pos = draw(st.none() | st.tuples(*[st.floats(-1, 1)] * 3))
        name = draw(st.none() | st.text(max_size=8))
        raw = tuple(float(x) for x in v * draw(st.floats(0.5, 3.0))) if with_raw else None  # as "written"
        acts.append(Actuator(i, g, a, d, pos, name, raw))
    return Layout(draw(st.text(min_size=1, max_size=8)), draw(st.sampled_from(["v1", "v1-json", "v2"])),
                  acts, per_chain=None)


@given(_layouts())
@SETTINGS
def test_any_valid_layout_round_trips_through_json(lay: Layout) -> None:
    text = layout_to_json(lay)
    again = Layout.from_dict(json.loads(text), source="<test>")
    assert again == lay
    assert again.id_mapping == "explicit"
    np.testing.assert_array_equal(again.directions, lay.directions)
    assert json.loads(text)["version"] == (2 if lay.raw_directions is not None else 1)
    if lay.raw_directions is not None:
        np.testing.assert_array_equal(again.raw_directions, lay.raw_directions)


# ----------------------------------------------------------------------------- validation


def _set(doc: dict[str, Any], path: tuple, value: Any) -> None:
    obj: Any = doc
    for k in path[:-1]:
        obj = obj[k]
    if value is _DELETE:
        del obj[path[-1]]
    else:
        obj[path[-1]] = value


_DELETE = object()

# (path to change, new value, expected field path in message, expected value text)
_CASES = [
    (("format",), "aerohaptix-vest", "format", "'aerohaptix-vest'"),
    (("format",), _DELETE, "format", "missing"),
    (("version",), 3, "version", "3"),
    (("version",), _DELETE, "version", "missing"),
    (("version",), "1", "version", "'1'"),
    (("name",), 7, "name", "7"),
    (("firmware",), "v9", "firmware", "'v9'"),
    (("id_mapping",), {"per_chian": 30}, "id_mapping.per_chian", "per_chain"),
    (("id_mapping",), "implicit", "id_mapping", "'implicit'"),
    (("id_mapping",), {"per_chain": 0}, "id_mapping.per_chain", "0"),
    (("actuators",), {}, "actuators", "dict"),
    (("actuators",), [], "actuators", "[]"),
    (("actuators", 3, "directon"), [1, 0, 0], "actuators[3].directon", "direction"),
    (("actuators", 3, "direction"), _DELETE, "actuators[3].direction", "missing"),
    (("actuators", 3, "direction"), [1, 0], "actuators[3].direction", "[1, 0]"),
    (("actuators", 3, "direction"), [1, 0, "0"], "actuators[3].direction", "'0'"),
    (("actuators", 3, "direction"), [1e400, 0, 0], "actuators[3].direction", "inf"),
    (("actuators", 3, "direction"), [1.2, 0, 0], "actuators[3].direction", "norm is 1.2"),
    (("actuators", 3, "direction"), [1.0011, 0, 0], "actuators[3].direction", "1.0011"),
    (("actuators", 3, "position"), [0, 0], "actuators[3].position", "[0, 0]"),
    (("actuators", 3, "position"), [0, float("nan"), 0], "actuators[3].position", "nan"),
    (("actuators", 3, "name"), 5, "actuators[3].name", "5"),
    (("actuators", 3, "id"), 4.0, "actuators[3].id", "4.0"),
    (("actuators", 3, "id"), True, "actuators[3].id", "True"),
    (("actuators", 3, "id"), -4, "actuators[3].id", "-4"),
    (("actuators", 3, "id"), 484, "actuators[3].id", "484"),  # chain 16
    (("actuators", 3, "chain"), 1, "actuators[3].chain", "1"),  # disagrees with id 4
    (("actuators", 3, "address"), 5, "actuators[3].address", "5"),  # disagrees with id 4
    (("actuators", 3, "address"), 64, "actuators[3].address", "64"),
    (("actuators", 3, "chain"), 16, "actuators[3].chain", "16"),
    (("actuators", 3), [1, 0, 0], "actuators[3]", "[1, 0, 0]"),
    (("startup", 0, "duty"), 16, "startup[0].duty", "16"),
    (("startup", 0, "freq"), 8, "startup[0].freq", "8"),
    (("startup", 0, "chain"), -1, "startup[0].chain", "-1"),
    (("startup", 0, "address"), 1, "actuators[0].address", "1"),  # clashes with actuator
    (("startup", 0, "duty"), _DELETE, "startup[0].duty", "missing"),
    (("startup", 0, "start"), True, "startup[0].start", "known"),
    (("startup",), {}, "startup", "dict"),
    (("extra",), 1, "extra", "unknown key"),
]


@pytest.mark.parametrize(("path", "value", "field", "shown"), _CASES,
                         ids=[f"{c[2]}={c[1]!r}"[:40] for c in _CASES])
def test_each_validation_error_names_field_and_value(
    path: tuple, value: Any, field: str, shown: str, tmp_path: Path
) -> None:
    doc = _doc()
    _set(doc, path, value)
    f = tmp_path / "bad.json"
    f.write_text(json.dumps(doc))
    with pytest.raises(LayoutError) as e:
        load_layout(f)
    msg = str(e.value)
    assert msg.startswith(f"{f}: ")
    assert f": {field}: " in msg
    assert shown in msg
    assert e.value.field == field and e.value.source == str(f)


def test_duplicate_place_with_explicit_mapping() -> None:
    doc = _doc()
    doc["id_mapping"] = "explicit"
    doc["actuators"][5]["id"] = 1000  # explicit ids need not follow chain*30+address
    doc["actuators"][5]["address"] = 2
    with pytest.raises(LayoutError, match=r"actuators\[5\]\.address: chain 0 address 2 is "
                                          r"already used by actuators\[1\] \(got 2\)"):
        Layout.from_dict(doc)


def test_duplicate_id() -> None:
    doc = _doc()
    doc["id_mapping"] = "explicit"
    doc["actuators"][3]["id"] = 2
    with pytest.raises(LayoutError, match=r"actuators\[3\]\.id: duplicate id: actuators\[1\] "
                                          r"has it too \(got 2\)"):
        Layout.from_dict(doc)
    doc = _doc()
    for a in doc["actuators"]:
        del a["chain"], a["address"]
    doc["actuators"][3]["id"] = 2
    with pytest.raises(LayoutError, match=r"actuators\[3\]\.id: duplicate"):
        Layout.from_dict(doc)


def test_explicit_mapping_requires_chain_and_address() -> None:
    doc = _doc()
    doc["id_mapping"] = "explicit"
    del doc["actuators"][2]["chain"]
    with pytest.raises(LayoutError, match=r"actuators\[2\]\.chain: is missing"):
        Layout.from_dict(doc)


def test_too_many_units_on_a_chain_counts_startup() -> None:
    doc = _doc()
    # chain 0 has 1 start-up unit + 8 actuators; add 12 more -> 21 > 20
    for k in range(12):
        doc["actuators"].append({"id": 9 + k, "direction": [0, 0, 1]})
    with pytest.raises(LayoutError, match=r"actuators\[43\]\.chain: chain 0 carries more than "
                                          r"20 units.*start-up units included.*\(got 0\)"):
        Layout.from_dict(doc)
    doc["actuators"].pop()  # 20 units: fine
    assert len(Layout.from_dict(doc)) == 43


def test_address_at_least_per_chain() -> None:
    doc = _doc()
    doc["id_mapping"] = {"per_chain": 16}
    doc["actuators"] = [{"id": 0, "chain": 0, "address": 20, "direction": [0, 0, 1]}]
    doc["startup"] = []
    with pytest.raises(LayoutError, match=r"actuators\[0\]\.address: must be < per_chain = 16 "
                                          r"\(got 20\)"):
        Layout.from_dict(doc)


def test_invalid_json_names_file_line_and_column(tmp_path: Path) -> None:
    f = tmp_path / "broken.json"
    f.write_text('{\n  "format": "aerohaptix-layout",\n  "version": 1,,\n}')
    with pytest.raises(LayoutError, match=rf"{f}: invalid JSON at line 3, column 16"):
        load_layout(f)


def test_not_an_object_and_missing_file(tmp_path: Path) -> None:
    f = tmp_path / "list.json"
    f.write_text("[]")
    with pytest.raises(LayoutError, match="JSON object"):
        load_layout(f)
    with pytest.raises(LayoutError, match=r"nothere\.json: no such file.*aerohaptix-32"):
        load_layout(tmp_path / "nothere.json")


def test_actuator_validates_itself() -> None:
    with pytest.raises(LayoutError, match=r"direction.*norm is 2"):
        Actuator(0, 0, 0, (2.0, 0.0, 0.0))
    with pytest.raises(LayoutError, match=r"address.*64"):
        Actuator(0, 0, 64, (1.0, 0.0, 0.0))
    a = Actuator(np.int64(1), 0, 1, np.array([0.0, 0.0, 1.0]), [0, 0, 0])
    assert a.direction == (0.0, 0.0, 1.0) and a.position == (0.0, 0.0, 0.0)
    assert type(a.id) is int


def test_layout_constructor_checks() -> None:
    a = Actuator(31, 1, 1, (1.0, 0.0, 0.0))
    assert len(Layout("x", "v1", [a], per_chain=30)) == 1
    with pytest.raises(LayoutError, match=r"actuators\[0\]\.id: does not match.*expected id 17"):
        Layout("x", "v1", [a], per_chain=16)
    with pytest.raises(LayoutError, match=r"startup\[0\]"):
        Layout("x", "v1", [a], [BleCommand(0, 0, False)])
    with pytest.raises(LayoutError, match=r"firmware.*'v3'"):
        Layout("x", "v3", [a])


# ----------------------------------------------------------------------------- angles


@given(st.floats(1e-3, math.pi - 1e-3), st.floats(0, 2 * math.pi - 1e-9))
@SETTINGS
def test_angles_round_trip(theta: float, phi: float) -> None:
    d = direction_from_angles(theta, phi)
    assert d.shape == (3,)
    assert np.linalg.norm(d) == pytest.approx(1.0)
    t2, p2 = angles_from_direction(d)
    assert t2 == pytest.approx(theta, abs=1e-9)
    dphi = (p2 - phi + math.pi) % (2 * math.pi) - math.pi
    assert dphi == pytest.approx(0.0, abs=1e-6)
    assert 0 <= p2 < 2 * math.pi


def test_direction_conventions_and_broadcasting() -> None:
    np.testing.assert_allclose(direction_from_angles(0, 0), [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(direction_from_angles(math.pi / 2, 0), [1, 0, 0], atol=1e-15)
    np.testing.assert_allclose(direction_from_angles(math.pi / 2, math.pi / 2), [0, 1, 0],
                               atol=1e-15)
    grid = direction_from_angles(np.radians([30, 60])[:, None], np.radians([0, 90, 180]))
    assert grid.shape == (2, 3, 3)
    t, p = angles_from_direction(grid)
    assert t.shape == (2, 3)
    with pytest.raises(ValueError, match="non-zero"):
        angles_from_direction([0, 0, 0])
    with pytest.raises(ValueError, match="length 3"):
        angles_from_direction([1, 0])
