"""``aerohaptix bridge``: vest feedback for a real vehicle over MAVLink, optionally streamed to LSL.

``aerohaptix bridge mavlink --connect udpin:127.0.0.1:14550 --transport ble``

The flight runs through :func:`aerohaptix.loop.run_flight` (paced, 50 Hz by
default, condition VSC: vibration, no assistance) with a :class:`MavlinkWorld`
and the :class:`SetpointOperator`.  Imports stay light: pymavlink, pylsl, numpy
and the CBF load when the command runs.  Errors are one line on stderr (exit 2
bad input, 1 failure), by the root command.
"""

from __future__ import annotations

from contextlib import ExitStack
from pathlib import Path
from typing import Annotated, Any

import typer

from aerohaptix._cli import json_option, print_json, wire_log_option

__all__ = ["app", "mavlink"]

app = typer.Typer(no_args_is_help=True, add_completion=False, pretty_exceptions_enable=False,
                  help="A real vehicle over MAVLink: vest feedback only; LSL streams.")

TRANSPORTS = ("virtual", "ble", "serial")


@app.callback()
def _bridge() -> None:
    """A real vehicle over MAVLink: vest feedback only; LSL streams."""


@app.command("mavlink")
def mavlink(
    connect: Annotated[str, typer.Option(help="pymavlink connection: udpin:HOST:PORT, udpout:, tcp:, tcpin: or a serial device.")] = "udpin:127.0.0.1:14550",
    baud: Annotated[int, typer.Option(help="Serial baud rate (serial connections).")] = 57600,
    transport: Annotated[str, typer.Option(help="Vest transport: virtual, ble or serial.")] = "virtual",
    port: Annotated[str | None, typer.Option(help="Serial port of the vest (--transport serial).")] = None,
    ble_name: Annotated[str | None, typer.Option(help="Bluetooth name of the vest (--transport ble).")] = None,
    layout: Annotated[str, typer.Option(help="Vest layout: built-in name or layout file.")] = "aerohaptix-32",
    preset: Annotated[str, typer.Option(help="CBF preset: default (order-independent, recommended) or paper.")] = "default",
    frame_rate: Annotated[float, typer.Option(help="Frames per second.")] = 50.0,
    duration: Annotated[float | None, typer.Option(help="Stop after this many seconds (default: Ctrl-C).")] = None,
    log: Annotated[Path | None, typer.Option(help="Write the per-frame log here (Parquet, or CSV for .csv).")] = None,
    d_min: Annotated[float, typer.Option(help="Clearance kept from every sensed point (m).")] = 0.5,
    margin: Annotated[float, typer.Option(help="Extra margin added to --d-min (m).")] = 0.0,
    expiry: Annotated[float, typer.Option(help="A sensed point is forgotten this long after its reading (s).")] = 0.5,
    heartbeat_timeout: Annotated[float, typer.Option(help="No vehicle heartbeat for this long stops the vest (s).")] = 3.0,
    state_timeout: Annotated[float, typer.Option(help="No position/attitude for this long stops the vest (s).")] = 0.5,
    connect_timeout: Annotated[float, typer.Option(help="Give up if no vehicle is heard within this (s).")] = 10.0,
    system_id: Annotated[int | None, typer.Option(help="The vehicle's MAVLink system id (default: the first autopilot heard).")] = None,
    lsl: Annotated[bool, typer.Option("--lsl/--no-lsl", help="Publish LSL streams (docs/lsl.md).")] = False,
    lsl_prefix: Annotated[str, typer.Option(help="Prefix of the LSL stream names.")] = "aerohaptix",
    lsl_wait: Annotated[float, typer.Option(help="Wait up to this long for a recorder on the marker stream before starting (s).")] = 0.0,
    request_rates: Annotated[bool, typer.Option("--request-rates", help="Ask the autopilot for the message rates the bridge needs (sends MAV_CMD_SET_MESSAGE_INTERVAL).")] = False,
    heartbeat: Annotated[bool, typer.Option("--heartbeat", help="Announce the bridge as a ground station (1 Hz HEARTBEAT).")] = False,
    command_vehicle: Annotated[bool, typer.Option("--command-vehicle", help="DANGER: send the loop's velocity to the vehicle (OFFBOARD/GUIDED only). Off: feedback only.")] = False,
    as_json: Annotated[bool, json_option("the bridge's summary")] = False,
    wire_log: Annotated[str | None, wire_log_option()] = None,
) -> None:
    """Render MultiCBF on the vest from a vehicle's own obstacle sensing; the pilot flies with their transmitter."""
    if transport not in TRANSPORTS:
        raise typer.BadParameter(f"expected one of {', '.join(TRANSPORTS)}, got {transport!r}", param_hint="--transport")
    if duration is not None and not duration > 0:
        raise typer.BadParameter(f"expected > 0 seconds, got {duration!r}", param_hint="--duration")

    from aerohaptix._cli import open_vest
    from aerohaptix.bridge.mavlink import MavlinkWorld, SetpointOperator, check_connection
    from aerohaptix.loop import run_flight
    from aerohaptix.vest import load_layout

    check_connection(connect)
    if log is not None:
        from aerohaptix._durable import check_writable

        check_writable(log, what="log")  # found now, not after the flight
    lay = load_layout(layout)
    with ExitStack() as stack:
        outlets: Any = None
        if lsl:
            from aerohaptix.bridge.lsl import LslOutlets

            outlets = stack.enter_context(LslOutlets(lay, frame_rate=frame_rate, prefix=lsl_prefix))

        def on_event(text: str) -> None:
            typer.echo(f"bridge: {text}", err=True)
            if outlets is not None:
                kind = text.split(":", 1)[0]
                event = {"vest stopped": "vest_stopped", "feedback on": "feedback_on"}.get(kind)
                if event is not None:
                    outlets.markers.push(event, reason=text)

        world = MavlinkWorld(
            connect, baud=baud, system_id=system_id, d_min=d_min, margin=margin, expiry=expiry,
            heartbeat_timeout=heartbeat_timeout, state_timeout=state_timeout, connect_timeout=connect_timeout,
            command_vehicle=command_vehicle, send_heartbeat=heartbeat, request_rates=request_rates,
            on_event=on_event,
        )
        stack.callback(world.close)
        if transport == "serial" and port is None:
            raise typer.BadParameter("--transport serial needs --port", param_hint="--port")
        vest = stack.enter_context(open_vest(transport, lay, port=port, ble_name=ble_name, wire_log=wire_log))
        operator = SetpointOperator(world)
        mode = "COMMANDING THE VEHICLE" if command_vehicle else "feedback only"
        typer.echo(f"bridge: {connect}, vest over {transport}, {preset} preset, {frame_rate:g} Hz, {mode}; "
                   "Ctrl-C to stop", err=True)
        observers = [outlets] if outlets is not None else []
        if outlets is not None:
            if lsl_wait > 0 and not outlets.wait_for_recorder(lsl_wait):
                typer.echo(f"bridge: no LSL recorder within {lsl_wait:g} s; streaming anyway", err=True)
            outlets.markers.push("trial_start", condition="VSC", source="mavlink", connect=connect)
        try:
            res = run_flight(
                world, operator, "VSC", preset=preset, layout=lay, vest=vest, frame_rate=frame_rate,
                realtime=True, max_time=duration, observers=observers, log_path=log, kind="live",
                meta={"bridge": {"connect": connect, "d_min": d_min, "margin": margin, "expiry": expiry,
                                 "command_vehicle": command_vehicle}},
            )
        finally:
            if outlets is not None:
                outlets.markers.push("trial_end")
    if as_json:
        print_json({"frames": res.frames, "stop_reason": res.stop_reason, "late_frames": res.overruns,
                    "u_ref_frames": dict(operator.frames), "heard": dict(world.counts),
                    "refused": dict(world.refused), "log": None if res.log_path is None else str(res.log_path)})
        return
    typer.echo(f"{res.frames} frames, stopped: {res.stop_reason}, {res.overruns} late frames; "
               f"u_ref from the vehicle's setpoint on {operator.frames['setpoint']} frames, "
               f"hold (u_ref = 0) on {operator.frames['hold']}")
    typer.echo("heard: " + (", ".join(f"{k} x{n}" for k, n in sorted(world.counts.items())) or "nothing"))
    if world.refused:
        typer.echo("refused: " + ", ".join(f"{k} x{n}" for k, n in sorted(world.refused.items())))
    if res.log_path is not None:
        typer.echo(f"log: {res.log_path}")
