"""Optional dependencies: import them when needed, or say how to install them."""

from __future__ import annotations

import importlib
from types import ModuleType

__all__ = ["EXTRA_OF", "MissingDependencyError", "extra_for", "require"]

EXTRA_OF: dict[str, str] = {
    # sim: scenes, trials, the demo and its report
    "pandas": "sim", "scipy": "sim", "pyarrow": "sim",
    # study: statistics and figures
    "pingouin": "study", "matplotlib": "study", "statsmodels": "study",
    # layout: the mapping MLP, body meshes, the pointing page
    "torch": "layout", "trimesh": "layout", "rtree": "layout", "websockets": "layout",
    # teleop: gamepad and AirSim
    "pygame": "teleop", "cosysairsim": "teleop",
    "viser": "view", "rerun": "rerun", "pylsl": "lsl", "pymavlink": "mavlink", "ray": "ray", "SALib": "sensitivity",
    # fast: the compiled CBF kernel
    "numba": "fast", "llvmlite": "fast",
}
"""Top-level optional module -> the extra of pyproject.toml that installs it."""


def extra_for(module: str, default: str = "all") -> str:
    """The extra that installs ``module`` (its top-level package), or ``default``."""
    return EXTRA_OF.get(module.split(".")[0], default)


class MissingDependencyError(RuntimeError):
    """An optional dependency that this feature needs is not installed."""

    def __init__(self, module: str, extra: str, purpose: str) -> None:
        self.module = module
        self.extra = extra
        super().__init__(
            f"{purpose} needs the Python package {module!r}, which is not installed; "
            f"install it with: pip install 'aerohaptix[{extra}]'"
        )


def require(module: str, *, extra: str | None = None, purpose: str) -> ModuleType:
    """Import ``module`` or raise :class:`MissingDependencyError` naming the extra
    (``extra``, or the one :data:`EXTRA_OF` lists for the module)."""
    try:
        return importlib.import_module(module)
    except ImportError as err:
        raise MissingDependencyError(module, extra or extra_for(module), purpose) from err
