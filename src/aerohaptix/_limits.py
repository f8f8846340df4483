"""Size and nesting limits for the files the project reads (scenes, layouts, plans, models).

A file far beyond any real one (a 74 GiB tunnel, a layout nested a million
levels deep) must end in one clear error naming the file, not in a
MemoryError or RecursionError traceback. Each reader calls these and turns
:class:`InputTooLarge` into its own error type (``SceneError``, ``LayoutError``, ...).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

__all__ = ["MAX_FILE_BYTES", "MAX_JSON_DEPTH", "InputTooLarge", "parse_json", "read_text"]

MAX_FILE_BYTES = 64 * 2**20
"""Largest scene, layout or plan file read (64 MiB; real ones are kilobytes)."""

MAX_JSON_DEPTH = 32
"""Deepest JSON nesting accepted (the formats need at most 5 levels)."""


class InputTooLarge(ValueError):
    """A file or document beyond the limits above; the message says which limit."""


def read_text(path: str | os.PathLike[str], max_bytes: int = MAX_FILE_BYTES) -> str:
    """The UTF-8 text of ``path``, refusing a file over ``max_bytes`` before reading it.

    ``OSError`` and ``UnicodeDecodeError`` pass through for the caller to name.
    """
    p = Path(path)
    with p.open("rb") as fh:
        data = fh.read(max_bytes + 1)
    if len(data) > max_bytes:
        raise InputTooLarge(f"more than {max_bytes} bytes (the limit for this kind of file)")
    return data.decode("utf-8")


def _depth_ok(doc: Any, max_depth: int) -> bool:
    stack: list[tuple[Any, int]] = [(doc, 1)]
    while stack:
        v, d = stack.pop()
        if isinstance(v, dict):
            if d > max_depth:
                return False
            stack.extend((x, d + 1) for x in v.values())
        elif isinstance(v, list):
            if d > max_depth:
                return False
            stack.extend((x, d + 1) for x in v)
    return True


def parse_json(text: str, max_depth: int = MAX_JSON_DEPTH) -> Any:
    """``json.loads`` that refuses nesting deeper than ``max_depth`` (:class:`InputTooLarge`).

    ``json.JSONDecodeError`` passes through for the caller to name.
    """
    try:
        doc = json.loads(text)
    except RecursionError:
        raise InputTooLarge(f"JSON nested deeper than {max_depth} levels") from None
    except json.JSONDecodeError:
        raise
    except ValueError as exc:  # an integer beyond Python's digit limit (sys.get_int_max_str_digits)
        raise InputTooLarge(f"a number too long to read ({str(exc).split(':')[0]})") from None
    if not _depth_ok(doc, max_depth):
        raise InputTooLarge(f"JSON nested deeper than {max_depth} levels")
    return doc
