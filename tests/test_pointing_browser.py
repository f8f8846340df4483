"""The pointing page in headless Chromium: a click on the sphere records that direction.

Drives Chromium over the DevTools protocol with the ``websockets`` package (no
selenium needed).  Skipped when /usr/bin/chromium is not installed (Debian packages
``chromium``; CI installs it).  Set AEROHAPTIX_SCREENSHOT=path.png to keep a screenshot.
"""

from __future__ import annotations

import base64
import itertools
import json
import math
import os
import shutil
import subprocess
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

from aerohaptix.layoutopt import dataset
from aerohaptix.layoutopt.collect import CollectSettings, run_collection, study_layout
from aerohaptix.layoutopt.pointing import PointingHub, PointingServer
from aerohaptix.vest import Vest, VirtualTransport, VirtualVest

CHROMIUM = "/usr/bin/chromium"
pytestmark = pytest.mark.skipif(not os.path.exists(CHROMIUM),
                                reason="headless browser test needs /usr/bin/chromium "
                                       "(apt-get install chromium)")

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--no-first-run", "--remote-debugging-port=0", "--window-size=1100,700"]


class DevTools:
    """A minimal Chrome DevTools protocol client for one page."""

    def __init__(self, ws) -> None:
        self._ws = ws
        self._ids = itertools.count(1)

    def call(self, method: str, **params):
        i = next(self._ids)
        self._ws.send(json.dumps({"id": i, "method": method, "params": params}))
        while True:
            msg = json.loads(self._ws.recv(timeout=15))
            if msg.get("id") == i:
                if "error" in msg:
                    raise RuntimeError(f"{method}: {msg['error']}")
                return msg["result"]

    def js(self, expression: str):
        res = self.call("Runtime.evaluate", expression=expression, returnByValue=True,
                        awaitPromise=True)
        if "exceptionDetails" in res:
            raise RuntimeError(f"{expression}: {res['exceptionDetails']}")
        return res["result"].get("value")

    def wait_for(self, expression: str, timeout: float = 10.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            value = self.js(expression)
            if value:
                return value
            time.sleep(0.02)
        raise AssertionError(f"timed out waiting for {expression}")

    def click(self, x: float, y: float) -> None:
        self.call("Input.dispatchMouseEvent", type="mouseMoved", x=x, y=y)
        for kind in ("mousePressed", "mouseReleased"):
            self.call("Input.dispatchMouseEvent", type=kind, x=x, y=y, button="left",
                      buttons=1 if kind == "mousePressed" else 0, clickCount=1)

    def drag(self, x0: float, y0: float, x1: float, y1: float, steps: int = 8) -> None:
        self.call("Input.dispatchMouseEvent", type="mouseMoved", x=x0, y=y0)
        self.call("Input.dispatchMouseEvent", type="mousePressed", x=x0, y=y0, button="left",
                  buttons=1, clickCount=1)
        for k in range(1, steps + 1):
            x = x0 + (x1 - x0) * k / steps
            y = y0 + (y1 - y0) * k / steps
            self.call("Input.dispatchMouseEvent", type="mouseMoved", x=x, y=y, button="left",
                      buttons=1)
        self.call("Input.dispatchMouseEvent", type="mouseReleased", x=x1, y=y1, button="left",
                  buttons=0, clickCount=1)

    def press_enter(self) -> None:
        for kind in ("keyDown", "keyUp"):
            self.call("Input.dispatchKeyEvent", type=kind, key="Enter", code="Enter",
                      windowsVirtualKeyCode=13, nativeVirtualKeyCode=13)



@pytest.fixture
def chromium(tmp_path: Path):
    profile = tmp_path / "chromium-profile"
    proc = subprocess.Popen([CHROMIUM, *FLAGS, f"--user-data-dir={profile}", "about:blank"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        port_file = profile / "DevToolsActivePort"
        deadline = time.monotonic() + 20
        while not (port_file.exists() and port_file.read_text().count("\n") >= 1):
            if proc.poll() is not None or time.monotonic() > deadline:
                pytest.fail("chromium did not start its DevTools endpoint")
            time.sleep(0.05)
        port = int(port_file.read_text().split()[0])
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/json/list", timeout=10) as r:
            targets = json.load(r)
        page = next(t for t in targets if t["type"] == "page")
        from websockets.sync.client import connect

        with connect(page["webSocketDebuggerUrl"], max_size=None, open_timeout=10) as ws:
            tools = DevTools(ws)
            tools.call("Emulation.setDeviceMetricsOverride", width=1100, height=700,
                       deviceScaleFactor=1, mobile=False)
            yield tools
    finally:
        proc.terminate()
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
        shutil.rmtree(profile, ignore_errors=True)


def _unit(theta: float, phi: float) -> list[float]:
    return [math.sin(theta) * math.cos(phi), math.sin(theta) * math.sin(phi), math.cos(theta)]


def _angle(a, b) -> float:
    return math.degrees(math.acos(max(-1.0, min(1.0, float(np.dot(a, b))))))


def test_click_on_the_sphere_records_that_direction(chromium: DevTools, tmp_path: Path) -> None:
    full = study_layout("initial")
    layout = full.__class__(full.name, full.firmware, full.actuators[:2], full.startup)
    out = tmp_path / "browser.csv"
    hub = PointingHub()
    settings = CollectSettings(duration_s=0.05, gap_s=0.0, break_every=0)
    errors: list[BaseException] = []
    result: dict = {}

    def run() -> None:
        vest = Vest(layout, VirtualTransport(VirtualVest.from_layout(layout)), keepalive_hz=0,
                    install_signal_handlers=False)
        try:
            with vest:
                result["r"] = run_collection(vest, layout, hub, out, "B01", repetitions=1,
                                             settings=settings)
        except BaseException as exc:  # reported by the test below
            errors.append(exc)

    with PointingServer(hub, port=0) as server:
        chromium.call("Page.navigate", url=server.url)
        chromium.wait_for("window.aeroPointing && window.aeroPointing.connected")
        runner = threading.Thread(target=run, daemon=True)
        runner.start()
        try:
            # trial 1: the view as it opens; click a direction up-left-behind, confirm with Enter
            chromium.wait_for("window.aeroPointing.status.state === 'waiting'")
            # not mirrored: the page opens behind the figure, so the body's right (-y) is on
            # the screen's right and up is up (checks project() against the body frame,
            # which the click round trip below cannot: it inverts project() itself)
            side = {k: chromium.js(f"window.aeroPointing.project({json.dumps(v)})")
                    for k, v in (("left", [0, 1, 0]), ("right", [0, -1, 0]),
                                 ("up", [0, 0, 1]), ("down", [0, 0, -1]))}
            assert side["right"]["x"] > side["left"]["x"] + 100
            assert side["up"]["y"] < side["down"]["y"] - 100
            first = _unit(1.1, 2.4)
            p = chromium.js(f"window.aeroPointing.project({json.dumps(first)})")
            assert p["depth"] > 0.2  # on the visible half
            chromium.click(p["x"], p["y"])
            aim = chromium.wait_for("window.aeroPointing.aim")
            assert _angle(aim, first) < 1.5  # the pixel click lands within 1.5 degrees
            assert "Trial 1 of 2" in chromium.js("document.getElementById('trial').textContent")
            if os.environ.get("AEROHAPTIX_SCREENSHOT"):
                shot = chromium.call("Page.captureScreenshot", format="png")["data"]
                Path(os.environ["AEROHAPTIX_SCREENSHOT"]).write_bytes(base64.b64decode(shot))
            chromium.press_enter()
            ack = chromium.wait_for("window.aeroPointing.lastAck")
            assert ack["trial"] == 0 and _angle(ack["direction"], first) < 1.5

            # trial 2: drag the view round to face the front, click there, press Confirm
            chromium.wait_for("window.aeroPointing.status.state === 'waiting' && "
                              "window.aeroPointing.status.index === 1")
            az0 = chromium.js("window.aeroPointing.view.az")
            chromium.drag(400, 350, 640, 330)
            assert abs(chromium.js("window.aeroPointing.view.az") - az0) > 0.3
            assert chromium.js("window.aeroPointing.aim") is None  # a drag does not point
            second = _unit(1.9, -0.6)
            p = chromium.js(f"window.aeroPointing.project({json.dumps(second)})")
            if p["depth"] < 0.2:  # still behind: turn by keys until it faces the viewer
                for _ in range(60):
                    chromium.call("Input.dispatchKeyEvent", type="keyDown", key="ArrowLeft",
                                  code="ArrowLeft", windowsVirtualKeyCode=37)
                    p = chromium.js(f"window.aeroPointing.project({json.dumps(second)})")
                    if p["depth"] > 0.5:
                        break
            chromium.click(p["x"], p["y"])
            chromium.wait_for("window.aeroPointing.aim")
            chromium.wait_for("!document.getElementById('confirm').disabled")
            box = chromium.js("(() => { const r = document.getElementById('confirm')"
                              ".getBoundingClientRect(); return {x: r.x + r.width / 2, "
                              "y: r.y + r.height / 2}; })()")
            chromium.click(box["x"], box["y"])
            runner.join(15)
            assert not runner.is_alive() and not errors, errors
            chromium.wait_for("window.aeroPointing.status.state === 'done'")
            assert "Done" in chromium.js("document.getElementById('trial').textContent")
        finally:
            hub.close()
            runner.join(5)

    assert result["r"].complete
    data = dataset.read_dataset(out)
    assert len(data) == 2
    for row, target in zip(data.itertuples(), (first, second), strict=True):
        assert _angle(_unit(row.theta, row.phi), target) < 1.5


def test_page_has_no_outside_references() -> None:
    from importlib import resources

    web = resources.files("aerohaptix").joinpath("web")
    html = web.joinpath("pointing.html").read_text()
    js = web.joinpath("pointing.js").read_text()
    for text in (html, js):
        assert "http://" not in text and "https://" not in text and "//cdn" not in text
    assert '<script src="pointing.js">' in html
