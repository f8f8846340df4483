"""The simulated study, the demo, `sim run` and `study run` default to one preset: the study's."""

from __future__ import annotations

import inspect

import pytest


def _default(fn, name="preset"):
    return inspect.signature(fn).parameters[name].default


def test_every_study_entry_point_defaults_to_the_study_preset():
    from aerohaptix.sim import cli as sim_cli
    from aerohaptix.sim.demo import demo, run_demo
    from aerohaptix.study import cli as study_cli
    from aerohaptix.study import sensitivity
    from aerohaptix.study.simulate import STUDY_PRESET, flight_jobs, simulate_study

    assert STUDY_PRESET == "default"
    fns = [simulate_study, flight_jobs, sensitivity.seed_robustness, sensitivity.one_at_a_time, sensitivity.sobol,
           run_demo, demo, sim_cli.run, study_cli.simulate, study_cli.sensitivity, study_cli.run]
    for fn in fns:
        assert _default(fn) == STUDY_PRESET, fn.__qualname__


def test_the_study_preset_has_the_true_geometry_and_a_bounded_qp_and_paper_has_neither():
    import numpy as np

    from aerohaptix.cbf import get_preset
    from aerohaptix.cbf.presets import AUTHORITY
    from aerohaptix.study.simulate import STUDY_PRESET

    study = get_preset(STUDY_PRESET)
    assert study.ignore_rotations is False
    assert np.linalg.norm(study.bounds.upper) == pytest.approx(AUTHORITY)
    assert np.linalg.norm(study.bounds.lower) == pytest.approx(AUTHORITY)
    assert study.force_limit == pytest.approx(8.9)
    paper = get_preset("paper")
    assert paper.ignore_rotations is True and paper.bounds is None and paper.force_limit is None
