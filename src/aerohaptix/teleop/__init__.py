"""Live teleoperation: gamepad or Falcon input, the simulator or AirSim, the vest or the Falcon's force.

Typical use::

    from aerohaptix.sim import generate_scene
    from aerohaptix.teleop import GamepadInput, SimWorld, TeleopLoop
    from aerohaptix.vest import Vest

    scene = generate_scene("forward", seed=0)
    with Vest("aerohaptix-32") as vest:
        TeleopLoop(SimWorld(scene), GamepadInput(), vest=vest, condition="VSC", log="flight.parquet").run(60)

See docs/teleop.md.  Public names load on first use, so ``aerohaptix teleop``
starts quickly; pygame and the AirSim client load only when a device needs them.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "inputs": ("GamepadInput", "InputCommand", "InputDevice", "InputError", "ScriptedInput", "XboxAxes"),
    "loop": ("CONDITIONS", "Collision", "ForceDevice", "FrameLog", "SimWorld", "TeleopError", "TeleopLoop",
             "TeleopResult", "World"),
    "airsim": ("AirSimError", "AirSimWorld"),
    "falcon": ("FalconClient", "FalconError", "FalconInput"),
}
_WHERE = {name: mod for mod, names in _EXPORTS.items() for name in names}


def __getattr__(name: str) -> Any:
    mod = _WHERE.get(name)
    if mod is None:
        raise AttributeError(f"module 'aerohaptix.teleop' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"aerohaptix.teleop.{mod}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


__all__ = sorted(_WHERE)
