"""Optional dependencies fail with the extra to install, not an ImportError."""

from __future__ import annotations

import pytest

from aerohaptix._optional import MissingDependencyError, require


def test_require_returns_an_installed_module() -> None:
    import json

    assert require("json", extra="layout", purpose="x") is json


def test_missing_module_names_the_extra_to_install() -> None:
    with pytest.raises(MissingDependencyError, match=r"pip install 'aerohaptix\[layout\]'") as info:
        require("aerohaptix_no_such_module", extra="layout", purpose="fitting the mapping")
    assert "fitting the mapping" in str(info.value)
    assert isinstance(info.value, RuntimeError)


def test_fit_without_torch_says_how_to_install(monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    import pandas as pd

    from aerohaptix.layoutopt.mapping import fit_mapping

    monkeypatch.setitem(sys.modules, "torch", None)  # import torch -> ImportError
    with pytest.raises(MissingDependencyError, match="torch"):
        fit_mapping(pd.DataFrame())
