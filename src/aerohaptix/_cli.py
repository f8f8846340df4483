"""The command line's shared conventions: option names, ``--json``, ``--force``, progress, errors.

Every ``aerohaptix`` command module builds its options from here so that one
concept has one spelling everywhere (docs/contracts.md lists the conventions):

* ``--out/-o`` the file or folder a command writes, ``--force`` to overwrite it
  (without it an existing output is refused: recorded data is never replaced);
* ``--json`` prints the command's table or summary as JSON on stdout;
* ``--seed`` the command's own seed, ``--scene-seed`` the seed of a generated scene,
  ``--operator-seed`` the seed of a simulated operator;
* ``--layout``, ``--transport``, ``--port``, ``--serial-mode``, ``--chain``,
  ``--ble-name``, ``--ble-address`` for the vest, ``--preset`` for the CBF;
* errors: one line ``error: ...`` on stderr, exit 2 for bad input, 1 for a
  failure (:func:`one_line` formats typer's/click's own errors the same way);
* long commands show a progress bar with the time remaining (:func:`progress`),
  after every option has been checked.

Imports only typer (and rich inside :func:`progress`), so the command line starts fast
and works on the core install.
"""

from __future__ import annotations

import json
from collections.abc import Iterable
from pathlib import Path
from typing import Any, NoReturn

import typer

__all__ = [
    "SERIAL_MODES",
    "SHARED_OPTIONS",
    "TRANSPORTS",
    "OptionError",
    "OutputExistsError",
    "ble_address_option",
    "ble_name_option",
    "ble_protocol_option",
    "chain_option",
    "check_choice",
    "check_serial_chain",
    "fail",
    "force_option",
    "json_option",
    "layout_option",
    "one_line",
    "json_batch_option",
    "open_transport",
    "open_vest",
    "operator_seed_option",
    "out_option",
    "port_option",
    "preset_option",
    "print_json",
    "progress",
    "refuse_overwrite",
    "resolve_ble_protocol",
    "scene_seed_option",
    "seed_option",
    "serial_mode_option",
    "set_background_compile",
    "transport_option",
    "wire_log_option",
]

TRANSPORTS = ("virtual", "ble", "serial")
SERIAL_MODES = ("chain", "control-unit")

SHARED_OPTIONS: dict[str, tuple[str, ...]] = {
    "out": ("--out", "-o"),
    "force": ("--force",),
    "as_json": ("--json",),
    "seed": ("--seed",),
    "scene_seed": ("--scene-seed",),
    "operator_seed": ("--operator-seed",),
    "layout": ("--layout",),
    "transport": ("--transport",),
    "port": ("--port",),
    "serial_mode": ("--serial-mode",),
    "chain": ("--chain",),
    "ble_name": ("--ble-name",),
    "ble_address": ("--ble-address",),
    "ble_protocol": ("--ble-protocol",),
    "wire_log": ("--wire-log",),
    "json_batch": ("--json-batch",),
    "preset": ("--preset",),
}
"""Python parameter name -> the flags every command spells it with (tests check this)."""


# --------------------------------------------------------------------------- options


def out_option(help: str) -> Any:
    """``--out/-o``: what the command writes (a file or a folder; see ``help``)."""
    return typer.Option("--out", "-o", help=help)


def force_option() -> Any:
    """``--force``: overwrite outputs that exist (refused without it)."""
    return typer.Option("--force", help="Overwrite the output if it exists (refused without --force).")


def json_option(what: str = "the result") -> Any:
    """``--json``: print the table or summary as JSON on stdout."""
    return typer.Option("--json", help=f"Print {what} as JSON on stdout instead of tables.")


def seed_option(help: str, **checks: Any) -> Any:
    """``--seed``: the command's own seed (what it seeds is in ``help``; ``checks`` e.g. min=0)."""
    return typer.Option("--seed", help=help, **checks)


def scene_seed_option(help: str = "Seed of the generated scene.") -> Any:
    """``--scene-seed``: the seed of a generated scene."""
    return typer.Option("--scene-seed", help=help)


def operator_seed_option(help: str = "Seed of the simulated operator's parameters (sample_operator).") -> Any:
    """``--operator-seed``: which simulated operator (participant) flies."""
    return typer.Option("--operator-seed", help=help)


def layout_option(help: str = "Vest layout: built-in name or layout file.") -> Any:
    """``--layout``: a built-in layout name or a layout file."""
    return typer.Option("--layout", help=help)


def transport_option(help: str = "Vest transport: virtual, ble or serial.") -> Any:
    """``--transport``: virtual, ble or serial."""
    return typer.Option("--transport", help=help)


def port_option() -> Any:
    """``--port``: the serial device (``--transport serial``)."""
    return typer.Option("--port", help="Serial port or pyserial URL (--transport serial).")


def serial_mode_option() -> Any:
    """``--serial-mode``: chain (USB-UART into one chain) or control-unit."""
    return typer.Option("--serial-mode", help="--transport serial: 'chain' (a USB-UART adapter into one "
                        "chain) or 'control-unit' (the control unit on USB).")


def chain_option() -> Any:
    """``--chain``: the chain wired in serial chain mode."""
    return typer.Option("--chain", min=0, max=15, help="--serial-mode chain: the chain wired (0..15).")


def ble_name_option() -> Any:
    """``--ble-name``: the Bluetooth LE device name."""
    return typer.Option("--ble-name", help="Bluetooth LE device name (--transport ble; default: the vest's).")


def ble_address_option() -> Any:
    """``--ble-address``: the Bluetooth LE device address (skips the name scan)."""
    return typer.Option("--ble-address", help="Bluetooth LE device address (--transport ble; skips the "
                        "name scan).")


def ble_protocol_option() -> Any:
    """``--ble-protocol``: the control unit's firmware format (json or slots)."""
    return typer.Option("--ble-protocol", help="Control-unit firmware format: 'json' (the study's: one JSON "
                        "object per write) or 'slots' (the toolkit's 3-byte slots). Default: the layout's "
                        "firmware profile (aerohaptix-32: json).")


def resolve_ble_protocol(layout: Any, protocol: str | None) -> str:
    """The BLE protocol to speak: ``--ble-protocol``'s, else the layout's firmware profile's."""
    from aerohaptix.protocol import BLE_PROTOCOLS

    if protocol is None:
        return layout.profile.ble_protocol
    return check_choice("--ble-protocol", protocol, BLE_PROTOCOLS)


def preset_option() -> Any:
    """``--preset``: the CBF preset."""
    return typer.Option("--preset", help="CBF preset: 'paper' (the authors' constants) or 'default'.")


# --------------------------------------------------------------------------- checks and output


class OutputExistsError(ValueError):
    """An output file exists and ``--force`` was not given (bad input: exit 2)."""

    def __init__(self, path: Path) -> None:
        self.field = "--out"
        self.value = str(path)
        super().__init__(f"{path}: exists; give --force to overwrite it")


def refuse_overwrite(paths: Path | Iterable[Path], force: bool) -> None:
    """Raise :class:`OutputExistsError` for the first of ``paths`` that exists, unless ``force``.

    Also an ``OSError`` naming the first that cannot be written (a read-only folder,
    a parent that is a file).  Call it before any work, so nothing is computed for
    an output that cannot be written.
    """
    from aerohaptix._durable import check_writable

    paths = [Path(paths)] if isinstance(paths, str | Path) else [Path(p) for p in paths]
    if not force:
        for p in paths:
            if p.exists() and not (p.is_dir() and not any(p.iterdir())):
                raise OutputExistsError(p)
    check_writable(*paths)


class OptionError(ValueError):
    """A bad option value (exit 2); the message starts with the option's flag."""

    def __init__(self, option: str, message: str, value: Any = None) -> None:
        self.field = option
        self.value = value
        super().__init__(f"{option}: {message}")


def check_choice(option: str, value: str, choices: Iterable[str]) -> str:
    """``value`` if it is one of ``choices``, else an :class:`OptionError` naming ``option``."""
    choices = tuple(choices)
    if value not in choices:
        raise OptionError(option, f"expected one of {', '.join(choices)}, got {value!r}", value)
    return value


def fail(message: str, code: int = 2) -> NoReturn:
    """Print ``error: message`` on stderr and exit with ``code`` (2 bad input, 1 failure)."""
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


def one_line(exc: BaseException) -> str:
    """typer's/click's own error as one line: ``--flag: what is wrong``."""
    msg = exc.format_message() if hasattr(exc, "format_message") else str(exc)
    hint = None
    param = getattr(exc, "param", None)
    if getattr(exc, "param_hint", None):
        hint = exc.param_hint  # type: ignore[attr-defined]
        if isinstance(hint, list | tuple):
            hint = " / ".join(hint)
    elif param is not None:
        hint = getattr(param, "human_readable_name", None) or "/".join(getattr(param, "opts", ()))
    cls = type(exc).__name__
    if cls == "BadParameter" and hint is not None:
        msg = f"{hint}: {exc.message}"  # type: ignore[attr-defined]
    elif cls == "MissingParameter" and hint is not None:
        what = "argument" if getattr(param, "param_type_name", "") == "argument" else "option"
        msg = f"{hint}: missing {what} (required)"
    msg = " ".join(line.strip() for line in str(msg).splitlines() if line.strip())
    return msg.replace("'", "") if msg.startswith("Invalid value for") else msg


def print_json(obj: Any) -> None:
    """Print ``obj`` as indented JSON on stdout (numpy scalars and arrays, paths converted)."""
    typer.echo(json.dumps(obj, indent=2, default=_json_default))


def _json_default(o: Any) -> Any:
    if hasattr(o, "tolist"):
        return o.tolist()
    if hasattr(o, "item"):
        return o.item()
    if isinstance(o, Path):
        return str(o)
    return str(o)


def progress(*, console: Any = None, disable: bool = False, transient: bool = False, note: bool = False) -> Any:
    """A rich progress bar on stderr: what, bar, done/total, elapsed and the time remaining.

    ``note``: a column for the task's ``note`` field after the count (what is happening now).
    """
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    middle = (TextColumn("{task.fields[note]}"),) if note else ()
    return Progress(
        TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(), *middle, TimeElapsedColumn(),
        TextColumn("left"), TimeRemainingColumn(), console=console or Console(stderr=True),
        disable=disable, transient=transient,
    )


def _check_vest_options(kind: str, layout: Any, port: str | None, serial_mode: str, chain: int,
                        ble_protocol: str | None) -> None:
    """The shared vest options checked before anything is opened (errors name the option)."""
    check_choice("--transport", kind, TRANSPORTS)
    check_choice("--serial-mode", serial_mode, SERIAL_MODES)
    if ble_protocol is not None:
        resolve_ble_protocol(layout, ble_protocol)
    if kind == "serial":
        if not port:
            raise OptionError("--port", "--transport serial needs --port (e.g. /dev/ttyUSB0)")
        check_serial_chain(layout, serial_mode, chain)


def open_transport(
    kind: str,
    layout: Any,
    *,
    port: str | None = None,
    ble_name: str | None = None,
    ble_address: str | None = None,
    serial_mode: str = "chain",
    chain: int = 0,
    ble_protocol: str | None = None,
    clock: Any = None,
) -> Any:
    """The vest transport the shared options describe (checked; errors name the option).

    The transport :func:`aerohaptix.vest.opening.open_vest` would build (the profile
    ``ble_protocol`` selects, the layout refused if that board cannot address it); prefer
    :func:`open_vest`, which also opens the vest with the profile's host behaviour.
    """
    from aerohaptix.vest.opening import check_board, select_profile, vest_transport

    _check_vest_options(kind, layout, port, serial_mode, chain, ble_protocol)
    profile = select_profile(layout, ble_protocol, kind)
    check_board(layout, profile)
    return vest_transport(kind, layout, profile, port=port, ble_name=ble_name, ble_address=ble_address,
                          serial_mode=serial_mode, chain=chain, clock=clock)


def open_vest(
    kind: str,
    layout: Any,
    *,
    port: str | None = None,
    ble_name: str | None = None,
    ble_address: str | None = None,
    serial_mode: str = "chain",
    chain: int = 0,
    ble_protocol: str | None = None,
    wire_log: str | None = None,
    json_batch: int = 1,
    **options: Any,
) -> Any:
    """:func:`aerohaptix.vest.opening.open_vest` with the shared options checked (errors name the option)."""
    from aerohaptix.vest.opening import open_vest as _open

    _check_vest_options(kind, layout, port, serial_mode, chain, ble_protocol)
    return _open(layout, kind, port=port, ble_name=ble_name, ble_address=ble_address, serial_mode=serial_mode,
                 chain=chain, ble_protocol=ble_protocol, wire_log=wire_log, json_batch=json_batch, **options)


def wire_log_option() -> Any:
    """``--wire-log FILE``: one JSON line per write the host makes to the vest."""
    return typer.Option("--wire-log", help="Record every write to the vest in FILE, one JSON line each: "
                        "t, transport, protocol (json/slots/chain), payload (hex), text (JSON). "
                        "An existing file is refused.")


def json_batch_option() -> Any:
    """``--json-batch N``: JSON objects per write (the study's firmware executes up to 7)."""
    return typer.Option("--json-batch", min=1, max=7, help="JSON firmware: objects per BLE write, 1..7 "
                        "(default 1, as the study flew; the firmware executes at most 7 and drops the rest).")


def check_serial_chain(layout: Any, serial_mode: str, chain: int = 0) -> None:
    """Refuse, before any port is opened, a layout a bare serial chain cannot reach (exit 2).

    In ``chain`` mode the port is one chain's wire: a layout with actuators (or
    start-up commands) on other chains would fail only at its first frame.
    """
    if serial_mode != "chain":
        return
    chains = {int(a.chain) for a in layout} | {int(s.chain) for s in getattr(layout, "startup", ())}
    other = sorted(chains - {int(chain)})
    if other:
        raise OptionError("--serial-mode", f"layout {layout.name!r} has units on chain(s) {sorted(chains)}, but a bare "
                          f"serial chain (--serial-mode chain) reaches chain {chain} only; use --serial-mode "
                          f"control-unit (a control unit's USB port) or a layout on chain {chain}", serial_mode)


def set_background_compile() -> None:
    """Let the CBF kernel compile in a background process while the numpy path serves.

    The command line's first run on a machine then starts at once instead of waiting
    10-15 s for numba (results are the same to 1e-12); later runs load the cache.
    """
    import os

    os.environ.setdefault("AEROHAPTIX_NUMBA_COMPILE", "background")

