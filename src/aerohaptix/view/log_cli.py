"""``aerohaptix log``: flight logs to other tools (``log export LOG --to rerun --out FILE``)."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from aerohaptix._cli import force_option, json_option, out_option, print_json

__all__ = ["app"]

app = typer.Typer(help="Flight logs: export to other tools.", no_args_is_help=True,
                  pretty_exceptions_enable=False, add_completion=False)

FORMATS = ("rerun",)


@app.command()
def export(
    log: Annotated[Path, typer.Argument(help="Flight log (Parquet, or CSV with its .meta.json).")],
    to: Annotated[str, typer.Option("--to", help="Format: rerun (a Rerun .rrd recording).")] = "rerun",
    out: Annotated[Path | None, out_option("Output file (default: LOG with .rrd).")] = None,
    scene: Annotated[Path | None, typer.Option("--scene", help="Scene file, for logs without one in their metadata.")] = None,
    layout: Annotated[str | None, typer.Option("--layout", help="Layout (built-in name or file), for logs without one.")] = None,
    force: Annotated[bool, force_option()] = False,
    as_json: Annotated[bool, json_option("the file written and its streams")] = False,
) -> None:
    """Write a flight log as a Rerun recording: scene, drone pose and path, commands, force, levels, events."""
    if to not in FORMATS:
        raise typer.BadParameter(f"expected one of {', '.join(FORMATS)}, got {to!r}", param_hint="--to")
    from aerohaptix.view.replay import load_flight
    from aerohaptix.view.rerun_export import export_rerun, rerun_streams

    flight = load_flight(log, scene=scene, layout=layout)
    path = export_rerun(flight, out if out is not None else log.with_suffix(".rrd"), force=force)
    streams = rerun_streams(flight)
    if as_json:
        print_json({"path": str(path), "bytes": path.stat().st_size, "streams": list(streams)})
        return
    typer.echo(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB, {len(streams)} streams); "
               f"open it with: rerun {path}")
