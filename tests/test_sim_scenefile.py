"""Scene files: the authors' JSON lines (Unreal cm, axes, half-extent scale) and native JSON."""

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from aerohaptix.sim.scene import DIRECTIONS, SceneError, generate_scene
from aerohaptix.sim.scenefile import load_scene, read_authors_scene, save_scene, scene_from_dict


def _same(a, b):
    assert a.tunnel == b.tunnel
    assert len(a.obstacles) == len(b.obstacles)
    for x, y in zip(a.obstacles, b.obstacles, strict=True):
        assert (x.kind, x.axis, x.name) == (y.kind, y.axis, y.name)
        np.testing.assert_allclose(x.center, y.center, atol=1e-6)
        np.testing.assert_allclose(x.half_extents, y.half_extents, atol=1e-6)
    for w, v in zip(a.walls, b.walls, strict=True):
        np.testing.assert_allclose(w.point, v.point, atol=1e-6)
        np.testing.assert_allclose(w.normal, v.normal, atol=1e-9)


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 10_000), direction=st.sampled_from(DIRECTIONS))
def test_authors_format_round_trips(tmp_path_factory, seed, direction):
    s = generate_scene(direction, seed)
    p = tmp_path_factory.mktemp("s") / "map.txt"
    save_scene(s, p)
    _same(s, load_scene(p))


@pytest.mark.parametrize("direction", DIRECTIONS)
def test_native_format_round_trips(tmp_path, direction):
    s = generate_scene(direction, 4)
    p = tmp_path / "map.json"
    save_scene(s, p)
    assert load_scene(p) == s


def test_authors_units_and_axes(tmp_path):
    lines = [
        {"Type": "Cube", "LocationX": 1000, "LocationY": 200, "LocationZ": -50, "RotationRoll": 0,
         "RotationPitch": 0, "RotationYaw": 0, "ScaleX": 0.5, "ScaleY": 0.25, "ScaleZ": 1.0},
        {"Type": "Cylinder", "LocationX": 2000, "LocationY": -100, "LocationZ": 0, "RotationRoll": 0,
         "RotationPitch": 0, "RotationYaw": 0, "ScaleX": 0.3, "ScaleY": 0.3, "ScaleZ": 2.5},
    ]
    p = tmp_path / "cubes.txt"
    p.write_text("\n".join(json.dumps(x) for x in lines))
    s = read_authors_scene(p, direction="forward")
    cube, cyl = s.obstacles
    assert cube.kind == "cube"
    np.testing.assert_allclose(cube.center, (10.0, -2.0, -0.5))  # Unreal y right -> world y left
    np.testing.assert_allclose(cube.half_extents, (0.5, 0.25, 1.0))
    assert cyl.axis == 2 and cyl.radius == pytest.approx(0.3)
    np.testing.assert_allclose(cyl.center, (20.0, 1.0, 0.0))


def test_authors_plane_normals_follow_their_rotation(tmp_path):
    s = generate_scene("forward", 1)
    p = tmp_path / "m.txt"
    save_scene(s, p)
    recs = [json.loads(x) for x in p.read_text().splitlines()]
    planes = [r for r in recs if r["Type"] == "Plane"]
    assert len(planes) == 4
    floor = [r for r in planes if r["LocationZ"] < 0][0]
    assert (floor["RotationRoll"], floor["RotationPitch"]) == (0.0, 0.0)  # normal +z: no rotation
    right = [r for r in planes if r["LocationY"] > 0][0]  # the right wall (Unreal +y)
    assert right["RotationRoll"] == -90.0  # normal -y in Unreal: into the tunnel


@pytest.mark.parametrize(
    "line, match",
    [
        ('{"Type": "Cube", "LocationX": "a"}', r"line 2: field 'LocationX'"),
        ('{"Type": "Cone", "LocationX": 1}', r"line 2: field 'Type'"),
        ('{"Type": "Cube", "LocationX": 1, "LocationY": 1, "LocationZ": 1, "ScaleX": 1, "ScaleY": 1}',
         r"line 2: field 'ScaleZ' is missing"),
        ("not json", r"line 2: not valid JSON"),
        ('{"Type": "Sphere", "LocationX": 1, "LocationY": 1, "LocationZ": 1, "ScaleX": 1, "ScaleY": 2, '
         '"ScaleZ": 1}', r"line 2: .*sphere"),
    ],
)
def test_authors_errors_name_line_and_field(tmp_path, line, match):
    ok = ('{"Type": "Cube", "LocationX": 1000, "LocationY": 0, "LocationZ": 0, "ScaleX": 1, "ScaleY": 1, '
          '"ScaleZ": 1}')
    p = tmp_path / "bad.txt"
    p.write_text(ok + "\n" + line + "\n")
    with pytest.raises(SceneError, match=match):
        read_authors_scene(p, direction="forward")


def test_native_errors_name_json_path(tmp_path):
    s = generate_scene("forward", 0)
    from aerohaptix.sim.scenefile import scene_to_dict

    d = scene_to_dict(s)
    d["obstacles"][3]["center"] = [1, 2]
    with pytest.raises(SceneError, match=r"obstacles\[3\]\.center"):
        scene_from_dict(d, "x.json")
    d = scene_to_dict(s)
    d["obstacles"][1]["kind"] = "blob"
    with pytest.raises(SceneError, match=r"obstacles\[1\].*kind"):
        scene_from_dict(d, "x.json")
    d = scene_to_dict(s)
    d["tunnel"]["direction"] = "down"
    with pytest.raises(SceneError, match="direction"):
        scene_from_dict(d, "x.json")
    p = tmp_path / "broken.json"
    p.write_text("{\n  oops")
    with pytest.raises(SceneError, match="broken.json: not valid JSON .line 2"):
        load_scene(p)
