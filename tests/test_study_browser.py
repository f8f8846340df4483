"""A whole session in headless Chromium: the participant's page is clicked through, every item lands on disk.

Uses the DevTools client of tests/_chromium.py
(skipped without /usr/bin/chromium).  Set AEROHAPTIX_SCREENSHOT=dir to keep a
screenshot of the probe and the form.
"""

from __future__ import annotations

import base64
import os
import threading
import time
from pathlib import Path

import pytest

from _chromium import DevTools, launch, screenshot, skip_without_chromium
from aerohaptix.study.design import make_plan
from aerohaptix.study.flights import LiveFlight, simulated_input
from aerohaptix.study.server import SessionServer
from aerohaptix.study.session import SessionHub, read_journal, run_session, session_items
from aerohaptix.vest import Vest, VirtualTransport, VirtualVest, builtin_layout

pytestmark = skip_without_chromium


@pytest.fixture
def chromium(tmp_path: Path):
    with launch(tmp_path) as tools:
        yield tools


def _shot(tools: DevTools, name: str) -> None:
    where = os.environ.get("AEROHAPTIX_SCREENSHOT")
    if where:
        data = tools.call("Page.captureScreenshot", format="png")["data"]
        Path(where).mkdir(parents=True, exist_ok=True)
        (Path(where) / f"study-{name}.png").write_bytes(base64.b64decode(data))


def _click_selector(tools: DevTools, selector: str) -> None:
    """A real mouse click in the middle of the element (scrolled into view first)."""
    rect = tools.js(f"""(() => {{ const e = document.querySelector({selector!r}); e.scrollIntoView({{block: "center"}});
        const r = e.getBoundingClientRect(); return [r.x + r.width / 2, r.y + r.height / 2]; }})()""")
    tools.click(*rect)


def _fill_form(tools: DevTools) -> None:
    tools.js("""(() => {
      const vals = {mental: 55, physical: 20, temporal: 40, performance: 30, effort: 60, frustration: 10};
      for (const [k, v] of Object.entries(vals)) {
        const r = document.querySelector(`[name="tlx-${k}"]`); r.value = v; r.dispatchEvent(new Event("input"));
      }
      for (const g of new Set([...document.querySelectorAll('input[name^="pair-"]')].map(e => e.name)))
        document.querySelector(`[name="${g}"]`).click();   // the first of each pair
      for (let q = 1; q <= 4; q++) document.querySelector(`[name="likert-control_q${q}"][value="${q + 2}"]`).click();
      return true; })()""")


def test_a_session_clicked_through_in_chromium(chromium: DevTools, tmp_path: Path) -> None:
    plan = make_plan(1, seed=6, probe_range=(5, 9))
    lay = builtin_layout("aerohaptix-32")
    vest = Vest(lay, VirtualTransport(VirtualVest.from_layout(lay)))
    vest.open()
    flight = LiveFlight(lambda w, s, r: simulated_input(w, s, 3, r.condition), vest=vest, realtime=False,
                        tunnel_length=15.0, scene_config={"n_obstacles": 5, "along_range": (4.0, 12.0)}, max_time=30)
    hub = SessionHub()
    result: list = []
    with SessionServer(hub, "127.0.0.1", 0) as server:
        th = threading.Thread(target=lambda: result.append(run_session(plan, "P01", tmp_path, flight, hub,
                                                                        practice_s=0.3)), daemon=True)
        th.start()
        chromium.call("Page.enable")
        chromium.call("Page.navigate", url=server.url)
        seen = -1
        tried_empty_form = False
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and not result:
            seq = hub.state()["seq"]
            if seq == seen or chromium.js("window.shownSeq") != seq:  # the page must show the hub's page
                time.sleep(0.02)
                continue
            kind = chromium.js("window.pageKind")
            if kind == "done":
                break
            if kind == "instructions":
                _click_selector(chromium, "#continue")
            elif kind == "ready":
                _click_selector(chromium, "#start")
            elif kind == "probe":
                assert chromium.js("document.body.classList.contains('blank')")  # the view is blanked
                _click_selector(chromium, "[data-sector='front']")
                _click_selector(chromium, "[data-sector='left']")
                _click_selector(chromium, "[data-sector='left']")  # a second click takes it back
                _click_selector(chromium, "[data-sector='above']")
                _shot(chromium, "probe")
                _click_selector(chromium, "#probe-submit")
            elif kind == "form":
                if not tried_empty_form:
                    tried_empty_form = True
                    _click_selector(chromium, "#form-submit")
                    err = chromium.wait_for("document.getElementById('error').textContent")
                    assert err.startswith("Please answer every question: 25 questions")  # all at once
                    assert "tlx." not in err and "field" not in err  # the participant's words
                    assert chromium.js("document.querySelectorAll('.q.missing').length") == 25
                    continue
                _fill_form(chromium)
                _shot(chromium, "form")
                _click_selector(chromium, "#form-submit")
            else:
                time.sleep(0.02)
                continue
            seen = seq
            if os.environ.get("STUDY_DEBUG"):
                print(kind, seq, chromium.js("document.getElementById('error').textContent"), hub.state()["page"]["kind"])
            chromium.wait_for(f"(async () => (await (await fetch('/state')).json()).seq !== {seq})()", timeout=60)
        th.join(30)
        assert chromium.wait_for("window.pageKind === 'done'", timeout=10)
        assert chromium.js("document.getElementById('done').textContent") == "Done"
    vest.close()
    assert result and result[0].complete
    rec = read_journal(tmp_path / "P01" / "journal.jsonl")
    done = [r["item"] for r in rec if r["type"] in ("instructions", "practice", "trial", "form")]
    assert done == [i.id for i in session_items(plan, 1)]
    probes = [r for r in rec if r["type"] == "probe"]
    assert len(probes) == 9 and all(p["answer"]["sectors"] == ["front", "above"] for p in probes)
    forms = [r for r in rec if r["type"] == "form"]
    vals = {a["item"]: a["value"] for a in forms[0]["rows"]}
    assert vals["tlx_mental"] == 55 and vals["control_q4"] == 6 and vals["tlx_weight_mental"] == 5
    assert sum(v for k, v in vals.items() if k.startswith("tlx_weight_")) == 15


# ----------------------------------------------------------------------------- single pages


def _show(chromium: DevTools, server, hub: SessionHub, page: dict, accept: dict | None = None,
          url_suffix: str = "") -> int:
    seq = hub.show(page, accept or {})
    if chromium.js("location.href") != server.url + url_suffix:
        chromium.call("Page.navigate", url=server.url + url_suffix)
    chromium.wait_for(f"window.shownSeq === {seq}", timeout=20)
    return seq


def _rect(chromium: DevTools, selector: str) -> dict:
    return chromium.js(f"(() => {{ const r = document.querySelector({selector!r}).getBoundingClientRect();"
                       " return {x: r.x + r.width / 2, y: r.y + r.height / 2}; })()")


def _thumb_pixels(png: bytes, rect: list) -> int:
    """Pixels of the slider thumb's blue inside ``rect`` (x, y, w, h) of a screenshot."""
    import io

    import numpy as np
    from PIL import Image

    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=int)
    x, y, w, h = (int(round(v)) for v in rect)
    box = img[max(y, 0):y + h, max(x, 0):x + w]
    return int((np.abs(box - np.array([21, 101, 192])).sum(axis=2) < 40).sum())


def test_form_starts_unanswered_and_marks_every_missing_item(chromium: DevTools, tmp_path: Path) -> None:
    """No slider looks answered at first; a click at 50 counts; keys work; submit marks every gap at once."""
    from aerohaptix.study.forms import form_spec
    from aerohaptix.study.session import _form_validator

    plan = make_plan(1, seed=6)
    hub = SessionHub()
    with SessionServer(hub, "127.0.0.1", 0) as server:
        _show(chromium, server, hub, {"kind": "form", "form": form_spec("VSC"), "condition": "VSC"},
              {"form": _form_validator("P01", "VSC", plan)})
        state = chromium.js("""[...document.querySelectorAll('input[type=range]')].map(r =>
            [r.classList.contains('untouched'), r.closest('.q').querySelector('.val').textContent])""")
        assert len(state) == 6 and all(u and v == "not answered yet" for u, v in state), state
        rect = chromium.js("""(() => { const r = document.querySelector('[name="tlx-mental"]');
            r.scrollIntoView({block: "center"}); const b = r.getBoundingClientRect();
            return [b.x, b.y, b.width, b.height]; })()""")
        # as the participant sees it: no thumb (blue #1565c0) anywhere on the scale
        assert _thumb_pixels(screenshot(chromium, tmp_path / "form-unanswered.png"), rect) == 0
        # a click in the middle of the mental-demand scale: 50, the value it already had, counts
        chromium.click(rect[0] + rect[2] / 2, rect[1] + rect[3] / 2)
        assert chromium.wait_for("""(() => { const r = document.querySelector('[name="tlx-mental"]');
            return !r.classList.contains('untouched') && r.closest('.q').querySelector('.val').textContent === '50'; })()""")
        time.sleep(0.2)
        assert _thumb_pixels(screenshot(chromium, tmp_path / "form-clicked.png"), rect) > 100  # now it shows
        # keyboard only: focus the next scale, arrow right
        chromium.js("document.querySelector('[name=\"tlx-physical\"]').focus()")
        for kind in ("keyDown", "keyUp"):
            chromium.call("Input.dispatchKeyEvent", type=kind, key="ArrowRight", code="ArrowRight",
                          windowsVirtualKeyCode=39, nativeVirtualKeyCode=39)
        assert chromium.wait_for("""document.querySelector('[name="tlx-physical"]').closest('.q')
            .querySelector('.val').textContent === '55'""")
        # submit with the rest unanswered: every gap marked at once, in plain words, nothing sent
        _click_selector(chromium, "#form-submit")
        err = chromium.wait_for("document.getElementById('error').textContent")
        assert err == "Please answer every question: 23 questions are not answered yet (marked in red)."
        missing = chromium.js("[...document.querySelectorAll('.q.missing')].map(q => q.dataset.field)")
        assert len(missing) == 23 and "tlx.mental" not in missing and "tlx.temporal" in missing
        assert "likert.control_q4" in missing and "pairs.mental|physical" in missing
        assert chromium.js("getComputedStyle(document.querySelector('.q.missing')).borderTopColor") == "rgb(204, 0, 0)"
        screenshot(chromium, tmp_path / "form-missing.png")
        assert hub.state()["seq"] == 1 and hub._answer is None
        # the server refuses an incomplete form the same way (an old page, a script): the fields to mark
        reply = hub.submit(1, "form", {"tlx": {"mental": 50}})
        assert not reply["ok"] and len(reply["fields"]) == 24 and reply["message"].startswith("Please answer")
        # answering a marked item clears its mark
        chromium.js("document.querySelector('[name=\"likert-control_q4\"][value=\"3\"]').click()")
        assert chromium.wait_for("!document.querySelector('[data-field=\"likert.control_q4\"]').classList.contains('missing')")


@pytest.mark.parametrize(("direction", "ahead", "where"), [("forward", "front", "up"), ("right", "right", "right"),
                                                           ("upward", "above", "above")])
def test_probe_says_where_ahead_is_in_each_tunnel(chromium: DevTools, tmp_path: Path, direction: str, ahead: str,
                                                  where: str) -> None:
    """The probe text and figure of each tunnel: the sector ahead in the tunnel is marked where the participant sees it."""
    from aerohaptix.study.probe import SECTORS, orientation

    hub = SessionHub()
    with SessionServer(hub, "127.0.0.1", 0) as server:
        o = orientation(direction)
        _show(chromium, server, hub, {"kind": "probe", "title": "t", "sectors": list(SECTORS), "question": "q",
                                      "direction": direction, "orientation": o}, {"probe": lambda d: d})
        text = chromium.js("document.getElementById('orientation').textContent")
        assert text == o["text"] and "top of the screen" not in chromium.js("document.body.innerText")
        marked = chromium.js("[...document.querySelectorAll('button.ahead')].map(b => b.dataset.sector)")
        assert marked == [ahead]
        assert "ahead in the tunnel" in chromium.js(f"document.querySelector('[data-sector=\"{ahead}\"]').textContent")
        drone, button = _rect(chromium, ".drone"), _rect(chromium, f'[data-sector="{ahead}"]')
        if where == "up":  # ahead is drawn above the drone in the figure (the camera's side)
            assert button["y"] < drone["y"] - 20 and abs(button["x"] - drone["x"]) < 5
        elif where == "right":
            assert button["x"] > drone["x"] + 20 and abs(button["y"] - drone["y"]) < 5
        else:  # the "above" button under the figure
            assert ahead == "above" and button["y"] > drone["y"]
        screenshot(chromium, tmp_path / f"probe-{direction}.png")


def test_abort_asks_first_and_the_done_page_counts_right(chromium: DevTools) -> None:
    """One click on abort only asks; "yes, abort" sends it.  The done page says all N done, not item N+1 of N."""
    hub = SessionHub()
    with SessionServer(hub, "127.0.0.1", 0) as server:
        _show(chromium, server, hub, {"kind": "ready", "title": "t", "device": "simulated operator",
                                      "progress": [3, 16]}, {"start": lambda d: d}, "?experimenter=1")
        assert chromium.js("document.getElementById('device').textContent") == "Device: simulated operator"
        assert chromium.js("document.getElementById('view-link')") is None  # no view in this session: it says so
        hub.info["view_url"] = "http://127.0.0.1:8080/"
        _show(chromium, server, hub, {"kind": "flight", "title": "t", "progress": [3, 16]}, None, "?experimenter=1")
        assert chromium.js("document.getElementById('view-link').href") == "http://127.0.0.1:8080/"
        _show(chromium, server, hub, {"kind": "ready", "title": "t", "device": "simulated operator",
                                      "progress": [3, 16]}, {"start": lambda d: d}, "?experimenter=1")
        assert chromium.wait_for("document.getElementById('progress').textContent") == "item 4 of 16"
        _click_selector(chromium, "#ctl-abort")
        assert chromium.wait_for("document.getElementById('abort-confirm').classList.contains('on')")
        time.sleep(0.3)
        assert hub._controls == []  # nothing sent yet
        _click_selector(chromium, "#ctl-abort-no")
        assert not chromium.js("document.getElementById('abort-confirm').classList.contains('on')")
        _click_selector(chromium, "#ctl-abort")
        _click_selector(chromium, "#ctl-abort-yes")
        deadline = time.monotonic() + 5
        while hub._controls != ["abort"] and time.monotonic() < deadline:
            time.sleep(0.02)
        assert hub._controls == ["abort"]
        # the experimenter's bar says when the probe is on (the participant's page is blank then)
        assert not chromium.js("document.getElementById('exp-probe').classList.contains('on')")
        _show(chromium, server, hub, {"kind": "probe", "title": "t", "question": "q", "direction": "forward"},
              {"probe": lambda d: d}, "?experimenter=1")
        assert chromium.js("document.getElementById('exp-probe').classList.contains('on')")
        assert "PROBE ON" in chromium.js("document.body.innerText")
        _show(chromium, server, hub, {"kind": "done", "text": "ok", "progress": [16, 16]}, None, "?experimenter=1")
        assert chromium.wait_for("document.getElementById('progress').textContent") == "all 16 items done"
