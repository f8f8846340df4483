"""``aerohaptix vest``: commands, their output and their errors."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from aerohaptix.vest.cli import app, parse_assignments


def _run(*args):
    return CliRunner().invoke(app, list(args))


def test_parse_assignments():
    assert parse_assignments(["3=8", " 12 = 0"]) == {3: 8, 12: 0}
    for bad, why in (("3", "expected ID=LEVEL"), ("a=2", "integers"), ("3=16", "0..15")):
        with pytest.raises(ValueError, match=why) as info:
            parse_assignments([bad])
        assert repr(bad) in str(info.value)


def test_set_on_the_virtual_vest():
    r = _run("set", "3=8", "31=15", "--hold", "0")
    assert r.exit_code == 0, r.output
    assert "start duty 8 freq 2" in r.output and "start duty 15 freq 2" in r.output
    assert "chain 0 address 3 duty 8" in r.output and "stopped all" in r.output


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (("set", "3=x"), "'3=x'"),
        (("set", "999=3"), "id 999"),
        (("set",), "at least one"),
        (("set", "3=1", "--layout", "/nonexistent/layout.json"), "no such file"),
        (("set", "3=1", "--transport", "serial"), "--port"),
        (("set", "3=1", "--transport", "pigeon"), "pigeon"),
        (("latency", "--firmware", "v9"), "v9"),
    ],
)
def test_bad_input_exits_2_with_one_line(args, needle):
    r = _run(*args)
    assert r.exit_code == 2
    lines = r.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ") and needle in lines[0]
    assert "Traceback" not in r.output


def test_test_command_checks_every_unit():
    r = _run("test", "--level", "5", "--duration", "0.1")
    assert r.exit_code == 0, r.output
    assert "all 32 actuators ran at level 5 and stopped" in r.output
    assert "FAIL" not in r.output


def test_latency_command():
    r = _run("latency")
    assert r.exit_code == 0, r.output
    for needle in ("End-to-end budget", "2.595", "2.500", "naive", "farthest-first", "Per chain"):
        assert needle in r.output


def test_sweep_command():
    r = _run("sweep", "--step", "0.1")
    assert r.exit_code == 0, r.output
    assert "32 actuators swept; units still running after close: 0" in r.output
    assert "14.345" in r.output  # 14 ms Bluetooth + the wire to address 1
    assert " NO " not in r.output


def test_scan_without_adapter_fails_in_one_line(monkeypatch):
    from aerohaptix.vest.transports import ble
    from aerohaptix.vest.transports.base import TransportError

    def no_adapter(**kw):
        raise TransportError("ble", "no usable Bluetooth adapter or backend")

    monkeypatch.setattr(ble, "scan_devices", no_adapter)
    r = _run("scan", "--timeout", "0.1")
    assert r.exit_code == 1
    assert r.output.strip() == "error: ble transport: no usable Bluetooth adapter or backend"


def test_scan_lists_devices(monkeypatch):
    from aerohaptix.vest.transports import ble

    monkeypatch.setattr(
        ble, "scan_devices",
        lambda **kw: [ble.BleDeviceRecord("QT Py ESP32-S3", "AA:BB:CC:DD:EE:FF", -40)],
    )
    r = _run("scan")
    assert r.exit_code == 0 and "AA:BB:CC:DD:EE:FF" in r.output and "-40" in r.output


def test_latency_per_write_reaches_the_budget_too():
    import json

    r = _run("latency", "--per-write", "20", "--firmware", "v1", "--json")
    assert r.exit_code == 0, r.output
    out = json.loads(r.output)
    assert out["budget"]["full_update"]["writes"] == 2 and out["full_update"]["optimised"]["writes"] == 2


def test_latency_models_the_layouts_firmware_unless_told_otherwise():
    import json

    r = _run("latency", "--json")
    assert r.exit_code == 0, r.output
    out = json.loads(r.output)
    assert out["protocol"] == "json" and out["firmware"] == "v1-json"
    assert out["full_update"]["optimised"]["writes"] == 32
    assert "json protocol" in _run("latency").output
    slots = json.loads(_run("latency", "--json", "--firmware", "v1").output)
    assert slots["protocol"] == "slots" and slots["full_update"]["optimised"]["writes"] == 4
    # the lab's published slots firmware cannot address chains 4 and 5: refused, one line
    r = _run("latency", "--ble-protocol", "slots")
    assert r.exit_code == 2 and "chains 4, 5" in r.output and "v1-toolkit" in r.output
    assert len(r.output.strip().splitlines()) == 1
    assert json.loads(_run("latency", "--json", "--layout", "ideal-32").output)["protocol"] == "slots"
    bad = _run("latency", "--ble-protocol", "morse")
    assert bad.exit_code == 2 and "--ble-protocol" in bad.output


def _authors_ids() -> list[int]:
    import csv
    from pathlib import Path

    with (Path(__file__).parent / "data" / "authors-frames" / "actuators.csv").open() as f:
        return [int(r["id"]) for r in csv.DictReader(f)]


def test_test_command_addresses_exactly_the_authors_ids(monkeypatch):
    """On the built-in layout the JSON writes name exactly the authors' 32 ids (plus the converters)."""
    import json

    from aerohaptix.vest.transports.virtual import VirtualVest

    writes: list[dict] = []
    real = VirtualVest.receive_ble_json

    def spy(self, payload, t=None):
        writes.append(json.loads(payload))
        return real(self, payload, t)

    monkeypatch.setattr(VirtualVest, "receive_ble_json", spy)
    r = _run("test", "--duration", "0")
    assert r.exit_code == 0, r.output
    started = [w["addr"] for w in writes if w["mode"] == 1]
    converters = [0, 30, 120, 150]
    assert started[:4] == converters  # switched on first, duty 1, "freq": 3, "wave": 1
    assert all((w["duty"], w["freq"], w["wave"]) == (1, 3, 1) for w in writes[:4])
    tested = [a for a in started if a not in converters]
    assert tested == _authors_ids()  # every id once, in the authors' file order
    stops = [w["addr"] for w in writes if w["mode"] == 0]
    assert set(stops) == set(_authors_ids())  # the converters are left on, as the study left them
    for gid in _authors_ids():  # each test stop is written twice in a row, as the study's host did
        assert any(stops[i] == stops[i + 1] == gid for i in range(len(stops) - 1))


def test_ble_protocol_option():
    r = _run("test", "--duration", "0", "--ble-protocol", "slots")  # the toolkit's 4-chain control unit
    assert r.exit_code == 2 and "chains 4, 5" in r.output, r.output
    r = _run("test", "--duration", "0", "--layout", "ideal-32", "--ble-protocol", "slots")
    assert r.exit_code == 0 and "all 32 actuators ran" in r.output, r.output
    r = _run("test", "--duration", "0", "--layout", "ideal-32", "--ble-protocol", "json")
    assert r.exit_code == 0 and "all 32 actuators ran" in r.output, r.output
    r = _run("test", "--ble-protocol", "morse")
    assert r.exit_code == 2 and "morse" in r.output and "Traceback" not in r.output
