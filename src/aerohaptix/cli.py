"""The one ``aerohaptix`` command: subcommands per area.

Every area owns a ``typer.Typer`` app; this module mounts them and turns errors
into one clear line on stderr (exit 2 for bad input, 1 for a failure), never a
traceback.  Set ``AEROHAPTIX_DEBUG=1`` to see the traceback anyway.
"""

from __future__ import annotations

import os
import sys

import typer

from aerohaptix import __version__
from aerohaptix._cli import one_line, set_background_compile
from aerohaptix.bridge.cli import app as _bridge_app
from aerohaptix.layoutopt.cli import app as _layout_app
from aerohaptix.sim.cli import app as _sim_app
from aerohaptix.sim.demo import demo as _demo
from aerohaptix.study.cli import app as _study_app
from aerohaptix.teleop.cli import app as _teleop_app
from aerohaptix.vest.cli import app as _vest_app
from aerohaptix.view.cli import app as _view_app
from aerohaptix.view.log_cli import app as _log_app

__all__ = ["app", "main"]

app = typer.Typer(
    name="aerohaptix",
    help="Vibrotactile collision feedback for UAV teleoperation: vest, MultiCBF, "
    "simulation and layout optimisation.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)
app.command("demo", help="Fly NA, FSC and VSC in three tunnels and write an HTML report.")(_demo)
app.add_typer(_vest_app, name="vest", help="Drive the vest: scan, test, set, latency, sweep, panel.")
app.add_typer(_view_app, name="view", help="See it in the browser: flight replay, scene viewer.")
app.add_typer(_sim_app, name="sim", help="Simulated flights: scenes and single trials.")
app.add_typer(_layout_app, name="layout", help="Perceptual data and actuator-layout optimisation.")
app.add_typer(_study_app, name="study", help="User study: design, simulated runs, analysis.")
app.add_typer(
    _teleop_app, name="teleop", help="Live flying: gamepad/Falcon, simulator/AirSim, vest/force."
)
app.add_typer(_log_app, name="log", help="Flight logs: export to other tools (Rerun).")
app.add_typer(_bridge_app, name="bridge", help="A real vehicle over MAVLink: vest feedback only; LSL streams.")


def _version(value: bool) -> None:
    if value:
        typer.echo(f"aerohaptix {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: bool = typer.Option(
        False, "--version", callback=_version, is_eager=True, help="Show the version and exit."
    ),
) -> None:
    """Vibrotactile collision feedback for UAV teleoperation."""


def _fail(message: str, code: int) -> int:
    if os.environ.get("AEROHAPTIX_DEBUG"):
        raise
    typer.echo(f"error: {message}", err=True)
    return code


# The extra of pyproject.toml each command needs beyond the core install.
_COMMAND_EXTRA = {"demo": "sim", "sim": "sim", "study": "study", "layout": "layout", "teleop": "teleop",
                  "view": "view", "bridge": "mavlink"}


def _missing(exc: ModuleNotFoundError, argv: list[str]) -> int:
    """An optional package is missing: one line naming it and the extra that installs it."""
    from aerohaptix._optional import extra_for

    name = (exc.name or str(exc)).split(".")[0]
    if name == "aerohaptix":
        return _fail(str(exc), 1)
    words = [a for a in argv if not a.startswith("-")]
    command = " ".join(words[:2]) if words[:1] and words[0] in ("sim", "study", "layout", "teleop", "vest") \
        else (words[0] if words else "")
    extra = _COMMAND_EXTRA.get(words[0] if words else "", extra_for(name))
    return _fail(f"`aerohaptix {command}` needs the Python package {name!r}, which is not installed; "
                 f"install it with: pip install 'aerohaptix[{extra}]'", 1)


def main(argv: list[str] | None = None) -> int:
    """Run the command line and exit with its code (0 ok, 1 failure, 2 bad input).

    typer runs in non-standalone mode so that its own errors (unknown option, bad
    value, missing argument) come here and are printed as one line like every other
    error, instead of typer's boxed several-line message.
    """
    saved = os.environ.get("AEROHAPTIX_NUMBA_COMPILE")
    set_background_compile()
    try:
        code = _run(argv)
    finally:
        if argv is not None:  # called in process (tests, scripts): leave the environment as it was
            if saved is None:
                os.environ.pop("AEROHAPTIX_NUMBA_COMPILE", None)
            else:
                os.environ["AEROHAPTIX_NUMBA_COMPILE"] = saved
    if argv is None:
        sys.exit(code)
    return code


def _run(argv: list[str] | None) -> int:
    from typer import _click as click  # typer's own (vendored) click: its exception classes

    try:
        rv = app(args=argv, prog_name="aerohaptix", standalone_mode=False)
        code = rv if isinstance(rv, int) else 0
    except SystemExit as exc:
        code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    except click.exceptions.NoArgsIsHelpError as exc:
        help_text = exc.ctx.get_help() if exc.ctx is not None else ""
        if help_text:
            typer.echo(help_text)
        code = 2
    except click.ClickException as exc:
        code = _fail(one_line(exc), 2 if exc.exit_code == 2 else exc.exit_code or 1)
    except typer.Abort:
        code = _fail("aborted", 1)
    except KeyboardInterrupt:
        code = _fail("interrupted", 130)
    except ModuleNotFoundError as exc:
        code = _missing(exc, argv if argv is not None else sys.argv[1:])
    except (ValueError, FileNotFoundError, IsADirectoryError, NotADirectoryError) as exc:
        code = _fail(str(exc) or type(exc).__name__, 2)
    except (RuntimeError, OSError) as exc:
        code = _fail(str(exc) or type(exc).__name__, 1)
    return code
