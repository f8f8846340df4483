"""The one frame pipeline reproduces the simulated trials recorded before it existed, bit for bit.

tests/data/golden_trials.json was written by tests/data/make_golden_trials.py: first
from the code before the frame moved to aerohaptix.loop (commit f192fb3), and again,
on purpose, when issue 20 changed the simulated operator and the default preset (the
script's docstring says why): metrics and a digest of the per-frame log (state,
input, u_ref, u_safe, force, collisions, vest commands, wire latency, every level
and felt column) for every condition on four fixed scenes, both presets as they
are now and fixed seeds.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import pytest

DATA = Path(__file__).parent / "data"
GOLDEN = json.loads((DATA / "golden_trials.json").read_text())

_spec = importlib.util.spec_from_file_location("_make_golden", DATA / "make_golden_trials.py")
_mk = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_mk)


@pytest.fixture(scope="module")
def layout():
    from aerohaptix.vest import load_layout

    return load_layout(_mk.LAYOUT)


@pytest.mark.parametrize("case", GOLDEN, ids=lambda c: f"{c['direction']}-{c['preset']}-{c['condition']}")
def test_trial_matches_golden(case, layout, monkeypatch):
    from dataclasses import replace

    from aerohaptix.protocol import FIRMWARE_PROFILES
    from aerohaptix.sim import load_scene, run_trial, sample_operator

    # Recorded when the emulator drove the chains in parallel; issue 19 found that every control unit
    # writes them one after another (EspSoftwareSerial), which moves the wire times of a frame's
    # commands on different chains by a byte time or two. This test checks the frame pipeline, so it
    # replays the wire as recorded; tests/test_virtual_vest.py and test_latency.py check the new timing.
    monkeypatch.setitem(FIRMWARE_PROFILES, layout.firmware,
                        replace(FIRMWARE_PROFILES[layout.firmware], sequential_chains=False))

    scene = load_scene(_mk.scene_path(case["direction"], case["scene_seed"]))
    res = run_trial(scene, case["condition"], sample_operator(case["operator_seed"]), seed=case["seed"],
                    preset=case["preset"], layout=layout)
    assert res.frames == case["frames"]
    # the recorded metrics bit for bit (the authors' and, since issue 20, contacts and bounded disagreement)
    assert {k: res.metrics[k] for k in case["metrics"]} == case["metrics"]
    assert _mk.log_digest(res.log) == case["log_digest"]
