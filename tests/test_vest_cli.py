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
    r = _run("latency", "--per-write", "20")
    assert r.exit_code == 0, r.output
    assert "(2 writes," in r.output and "(4 writes," not in r.output
