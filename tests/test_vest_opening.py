"""Issue 19: every command opens the vest through one function, in the protocol of the layout's firmware.

Each command runs in process with :func:`aerohaptix.vest.opening.open_vest` wrapped: the wrapper builds
the real vest (not opened: no radio here), records it, and stops the command. The test then reads what
was built: the firmware profile, the transport, its protocol, name and service.
"""

from __future__ import annotations

import json
import threading
from pathlib import Path

import pytest

from aerohaptix.cli import main
from aerohaptix.vest import opening
from aerohaptix.vest.layout import builtin_layout


class _Stop(RuntimeError):
    pass


@pytest.fixture
def opened(monkeypatch: pytest.MonkeyPatch) -> list:
    seen: list = []
    real = opening.open_vest

    def spy(layout, transport="virtual", **kw):
        kw["open"] = False
        kw.pop("wire_log", None)
        vest = real(layout, transport, **kw)
        seen.append(vest)
        raise _Stop("opened")

    monkeypatch.setattr(opening, "open_vest", spy)
    return seen


def _study_plan(tmp_path: Path) -> Path:
    from aerohaptix.study.design import make_plan, save_plan

    save_plan(make_plan(1, seed=2), tmp_path / "plan.json")
    return tmp_path / "plan.json"


def _commands(tmp_path: Path) -> dict[str, list[str]]:
    return {
        "vest test": ["vest", "test", "--duration", "0"],
        "vest set": ["vest", "set", "1=3", "--hold", "0"],
        "vest sweep": ["vest", "sweep"],
        "vest panel": ["vest", "panel", "--http-port", "0"],
        "sim run": ["sim", "run", "--max-time", "1"],
        "teleop fly": ["teleop", "fly", "--input", "scripted", "--fast", "--duration", "1", "--no-view"],
        "study run": ["study", "run", str(_study_plan(tmp_path)), "--participant", "P01", "--input", "simulated",
                      "--http-port", "0", "--no-view"],
    }


@pytest.mark.parametrize("command", ["vest test", "vest set", "vest sweep", "vest panel", "sim run",
                                     "teleop fly", "study run"])
def test_each_command_opens_the_study_vest_in_json(command: str, opened: list, tmp_path: Path) -> None:
    argv = _commands(tmp_path)[command]
    try:
        main(argv)
    except _Stop:
        pass
    assert len(opened) == 1, f"{command} did not open the vest through open_vest"
    vest = opened[0]
    assert vest.profile.name == "v1-json" and vest.transport.protocol == "json"
    assert vest.keepalive_hz == 0 and vest.changes_only


@pytest.mark.parametrize("command", ["vest test", "teleop fly", "study run"])
def test_over_bluetooth_the_transport_finds_the_study_control_unit(command: str, opened: list,
                                                                   tmp_path: Path) -> None:
    argv = _commands(tmp_path)[command] + ["--transport", "ble"]
    try:
        main(argv)
    except _Stop:
        pass
    tr = opened[0].transport
    assert type(tr).__name__ == "BleTransport" and tr.protocol == "json"
    # VibraForge 84488ab adafruit_esp32_ble_peripheral.ino: name line 199, service line 10
    assert tr.device_name == "FEATHER_ESP32" and tr.service_uuid == "f10016f6-542b-460a-ac8b-bbb0b2010597"
    assert tr.keep_on == {(0, 0), (1, 0), (4, 0), (5, 0)}  # the converters stay on at close


def test_a_slots_layout_opens_slots(opened: list) -> None:
    try:
        main(["vest", "test", "--layout", "ideal-32", "--transport", "ble", "--duration", "0"])
    except _Stop:
        pass
    tr = opened[0].transport
    assert tr.protocol == "slots" and tr.device_name == "QT Py ESP32-S3" and tr.service_uuid.endswith("0599")
    assert opened[0].keepalive_hz == 2.0


def test_bridge_mavlink_opens_the_layouts_protocol(opened: list) -> None:
    pytest.importorskip("pymavlink")
    from _standin_autopilot import StandInAutopilot, free_udp_port

    port = free_udp_port()
    with StandInAutopilot(port):
        codes: list = []

        def go() -> None:
            try:
                codes.append(main(["bridge", "mavlink", "--connect", f"udpin:127.0.0.1:{port}", "--duration", "1"]))
            except _Stop:
                codes.append("stopped")

        th = threading.Thread(target=go)
        th.start()
        th.join(timeout=60)
    assert opened and opened[0].transport.protocol == "json" and opened[0].profile.name == "v1-json"


def test_layout_collect_opens_the_layouts_protocol(opened: list, tmp_path: Path) -> None:
    try:
        main(["layout", "collect", "--participant", "P01", "--out", str(tmp_path / "d.csv"), "--pointer", "udp",
              "--udp-port", "0"])
    except _Stop:
        pass
    assert opened
    vest = opened[0]
    assert vest.transport.protocol == vest.layout.profile.ble_protocol


def test_a_layout_the_board_cannot_address_is_refused_in_one_line(tmp_path: Path, capsys) -> None:
    lay = builtin_layout("aerohaptix-32").to_dict()
    lay["firmware"] = "v1-toolkit"  # the lab's published slots control unit: serial_group[4]
    lay["actuators"] = [a for a in lay["actuators"] if a["chain"] < 4]
    lay["startup"] = [s for s in lay["startup"] if s["chain"] < 4]
    ok = tmp_path / "ok.json"
    ok.write_text(json.dumps(lay))
    assert main(["vest", "test", "--layout", str(ok), "--duration", "0"]) == 0
    # the built-in aerohaptix-32 (chains 0, 1, 4, 5) on that control unit: refused at open
    capsys.readouterr()
    assert main(["vest", "set", "1=3", "--ble-protocol", "slots"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "chains 4, 5" in err and "v1-toolkit" in err
    with pytest.raises(ValueError, match="chains 4, 5"):
        opening.open_vest("aerohaptix-32", ble_protocol="slots", open=False)
    # every built-in layout is valid for its own profile
    for name in ("aerohaptix-32", "ideal-32"):
        opening.check_board(builtin_layout(name), builtin_layout(name).profile)
