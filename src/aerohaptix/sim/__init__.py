"""Flight simulation with simulated operators: tunnels, the UAV, trials and the demo.

Typical use::

    from aerohaptix.sim import generate_scene, run_trial, sample_operator
    scene = generate_scene("right", seed=3)
    result = run_trial(scene, "VSC", sample_operator(7), seed=1)
    result.metrics["collision_events"], result.log.head()

See docs/sim.md for the models, their parameters and sources, the file formats
and the metrics.
"""

from __future__ import annotations

import importlib
from typing import Any

# Public names load on first use (PEP 562), so `aerohaptix sim ...` and
# `aerohaptix demo` start quickly: numpy, pandas and scipy load when needed.
_EXPORTS = {
    "metrics": ("METRIC_NAMES", "compute_metrics", "count_collision_events"),
    "pilot": ("Observation", "OperatorCommand", "OperatorParams", "SimulatedOperator", "sample_operator"),
    "scene": ("DIRECTIONS", "KINDS", "GeneratorConfig", "Obstacle", "Scene", "SceneError", "Tunnel", "Wall",
              "free_path_exists", "generate_scene", "validate_scene"),
    "scenefile": ("load_scene", "save_scene"),
    "trial": ("CONDITIONS", "STAGES", "TrialResult", "run_trial"),
    "world": ("Camera", "CameraParams", "Collider", "Vehicle", "VehicleParams", "scene_to_cbf"),
}
_WHERE = {name: mod for mod, names in _EXPORTS.items() for name in names}


def __getattr__(name: str) -> Any:
    mod = _WHERE.get(name)
    if mod is None:
        raise AttributeError(f"module 'aerohaptix.sim' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"aerohaptix.sim.{mod}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


__all__ = [
    "CONDITIONS",
    "DIRECTIONS",
    "KINDS",
    "METRIC_NAMES",
    "STAGES",
    "Camera",
    "CameraParams",
    "Collider",
    "GeneratorConfig",
    "Observation",
    "Obstacle",
    "OperatorCommand",
    "OperatorParams",
    "Scene",
    "SceneError",
    "SimulatedOperator",
    "TrialResult",
    "Tunnel",
    "Vehicle",
    "VehicleParams",
    "Wall",
    "compute_metrics",
    "count_collision_events",
    "free_path_exists",
    "generate_scene",
    "load_scene",
    "run_trial",
    "sample_operator",
    "save_scene",
    "scene_to_cbf",
    "validate_scene",
]
