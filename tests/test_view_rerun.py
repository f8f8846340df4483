"""``aerohaptix log export --to rerun``: the recording, read back with Rerun's own reader."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

rr = pytest.importorskip("rerun")
from typer.testing import CliRunner  # noqa: E402

from aerohaptix.cli import app  # noqa: E402
from aerohaptix.sim.scene import generate_scene  # noqa: E402
from aerohaptix.sim.trial import run_trial  # noqa: E402


@pytest.fixture(scope="module")
def flight_log(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, object]:
    tmp = tmp_path_factory.mktemp("rerun")
    scene = generate_scene("right", seed=3)
    result = run_trial(scene, "VSC", seed=3, max_time=2.0)
    log = result.log.copy()
    log["collided"] = False
    log.loc[20:24, "collided"] = True
    log.loc[20:24, "collision_object"] = 2
    log["probe"] = 0
    log.loc[60:61, "probe"] = 1
    result.log = log
    path = tmp / "flight.parquet"
    result.save_log(path)
    return path, log


def _chunks(path: Path) -> dict[str, list]:
    store = rr.chunk.RrdReader(path).store()
    out: dict[str, list] = {}
    for c in store.stream().to_chunks():
        out.setdefault(str(c.entity_path), []).append(c)
    return out


def test_export_writes_every_stream_and_rerun_reads_it_back(flight_log, tmp_path: Path) -> None:
    from aerohaptix.view.replay import load_flight
    from aerohaptix.view.rerun_export import rerun_streams

    log_path, log = flight_log
    out = tmp_path / "flight.rrd"
    res = CliRunner().invoke(app, ["log", "export", str(log_path), "--to", "rerun", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "wrote" in res.output and out.stat().st_size > 10_000
    flight = load_flight(log_path)
    expected = rerun_streams(flight)
    for needed in ("world/drone", "world/path", "world/drone/u_ref", "world/drone/u_safe",
                   "command/u_ref/x", "command/u_safe/z", "force/x", "world/scene/walls",
                   "events/collisions", "events/probes", "world/collisions"):
        assert needed in expected
    assert sum(p.startswith("vest/felt/") for p in expected) == 32
    assert sum(p.startswith("vest/level/") for p in expected) == 32
    assert sum(p.startswith("world/scene/") for p in expected) == 1 + len(flight.scene.obstacles)
    store = rr.chunk.RrdReader(out).store()
    paths = set(store.schema().entity_paths())
    missing = [p for p in expected if "/" + p not in paths]
    assert not missing, missing
    chunks = _chunks(out)
    # the values are the log's, on the flight-time timeline
    rows = [v[0] for c in chunks["/force/x"] for v in
            c.to_record_batch().column("Scalars:scalars").to_pylist()]
    assert np.allclose(rows, log["force_x"].to_numpy(float))
    times = [t for c in chunks["/force/x"] for t in c.to_record_batch().column("flight_time").to_pylist()]
    assert len(times) == len(log)
    felt = [v[0] for c in chunks["/vest/felt/" + str(flight.layout[5].id)]
            for v in c.to_record_batch().column("Scalars:scalars").to_pylist()]
    assert np.allclose(felt, log["felt_05"].to_numpy(float))
    # one collision event (frames 20-24) and one probe (frame 60)
    n_coll = sum(c.num_rows for c in chunks["/events/collisions"])
    n_probe = sum(c.num_rows for c in chunks["/events/probes"])
    assert (n_coll, n_probe) == (1, 1)
    # a blueprint is stored beside the recording
    assert rr.chunk.RrdReader(out).blueprints()


def test_export_refuses_to_overwrite_without_force(flight_log, tmp_path: Path) -> None:
    log_path, _log = flight_log
    out = tmp_path / "x.rrd"
    out.write_bytes(b"keep")
    res = CliRunner().invoke(app, ["log", "export", str(log_path), "--out", str(out)])
    assert res.exit_code != 0 and "--force" in res.output + str(res.exception)
    assert out.read_bytes() == b"keep"
    res = CliRunner().invoke(app, ["log", "export", str(log_path), "--out", str(out), "--force"])
    assert res.exit_code == 0, res.output
    res = CliRunner().invoke(app, ["log", "export", str(log_path), "--out", str(tmp_path / "no" / "x.rrd")])
    assert res.exit_code != 0 and not (tmp_path / "no").exists()
    res = CliRunner().invoke(app, ["log", "export", str(log_path), "--to", "mcap"])
    assert res.exit_code == 2
