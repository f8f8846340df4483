"""``aerohaptix vest``: scan for the control unit, test and set actuators, latency, sweep.

Imports quickly: bleak, pyserial and the emulator are loaded inside the
commands that need them. Errors print one line on stderr (no traceback) and exit
with 2 for bad input, 1 for a failure.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from typing import TYPE_CHECKING, Annotated, Any, NoReturn

import typer

from aerohaptix._cli import (
    ble_address_option,
    ble_name_option,
    ble_protocol_option,
    chain_option,
    json_option,
    layout_option,
    port_option,
    print_json,
    resolve_ble_protocol,
    serial_mode_option,
    transport_option,
)

if TYPE_CHECKING:
    from aerohaptix.vest.layout import Layout
    from aerohaptix.vest.transports.base import Transport

__all__ = ["app", "parse_assignments"]

app = typer.Typer(
    help="Drive the vest: scan for it, test each actuator, set levels, "
    "show latency, play a sweep on the virtual vest.",
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    add_completion=False,
)

MAX_HOLD_S = 86_400.0  # vest set --hold: one day at most (time.sleep overflows near 1e300 s)


def _fail(message: str, code: int) -> NoReturn:
    typer.echo(f"error: {message}", err=True)
    raise typer.Exit(code)


def _guard(fn: Callable[[], None]) -> None:
    """Run ``fn``; bad input exits 2, any failure exits 1, each with one line on stderr."""
    try:
        fn()
    except typer.Exit:
        raise
    except KeyboardInterrupt:
        _fail("interrupted", 130)
    except (ValueError, FileNotFoundError, IsADirectoryError) as err:
        _fail(str(err) or type(err).__name__, 2)
    except (RuntimeError, OSError, ImportError) as err:
        _fail(str(err) or type(err).__name__, 1)


def parse_assignments(tokens: list[str]) -> dict[int, int]:
    """``["3=8", "12=0"]`` -> ``{3: 8, 12: 0}``; a bad token raises ``ValueError`` naming it."""
    out: dict[int, int] = {}
    if not tokens:
        raise ValueError("give at least one ID=LEVEL, e.g. `aerohaptix vest set 3=8`")
    for tok in tokens:
        key, sep, val = tok.partition("=")
        if not sep:
            raise ValueError(f"bad assignment {tok!r}: expected ID=LEVEL, e.g. 3=8")
        try:
            aid = int(key.strip())
            level = int(val.strip())
        except ValueError:
            raise ValueError(
                f"bad assignment {tok!r}: ID and LEVEL must be integers, e.g. 3=8"
            ) from None
        if not 0 <= level <= 15:
            raise ValueError(f"bad assignment {tok!r}: level must be in 0..15, got {level}")
        out[aid] = level
    return out


def _layout(spec: str) -> Layout:
    from aerohaptix.vest.layout import load_layout

    return load_layout(spec)


class _SimClock:
    """A simulated clock the virtual commands advance by hand (nothing sleeps)."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def _open_target(
    layout: str, kind: str, **options: Any
) -> tuple[Layout, _SimClock, Transport]:
    """The layout, a simulated clock (used by the virtual vest) and the transport."""
    from aerohaptix._cli import open_transport

    lay = _layout(layout)
    clock = _SimClock()
    return lay, clock, open_transport(kind, lay, clock=clock, **options)


def _ms(s: float | None) -> str:
    return "-" if s is None else f"{s * 1e3:.3f}"


# --------------------------------------------------------------------------- scan


@app.command()
def scan(
    ble_name: str | None = typer.Option(None, "--ble-name", help="Only devices with this name."),
    service: str | None = typer.Option(
        None, "--service", help="Only devices advertising this service UUID."
    ),
    timeout: float = typer.Option(5.0, "--timeout", help="Seconds to listen."),
    as_json: Annotated[bool, json_option("the devices")] = False,
) -> None:
    """List Bluetooth LE devices in range (the control unit advertises 'QT Py ESP32-S3')."""

    def run() -> None:
        try:
            from aerohaptix.vest.transports.ble import scan_devices
        except ImportError as err:
            raise RuntimeError(f"Bluetooth scan unavailable: bleak cannot be imported ({err})") from err
        found = scan_devices(timeout=timeout, name=ble_name, service_uuid=service)
        if as_json:
            print_json([{"name": d.name, "address": d.address, "rssi": d.rssi} for d in found])
            return
        if not found:
            typer.echo("no devices found")
            return
        from rich.console import Console
        from rich.table import Table

        table = Table("name", "address", "rssi (dBm)")
        for d in found:
            table.add_row(str(d.name or "-"), str(d.address), "-" if d.rssi is None else str(d.rssi))
        Console().print(table)

    _guard(run)


# --------------------------------------------------------------------------- test


@app.command()
def test(
    transport: Annotated[str, transport_option()] = "virtual",
    layout: Annotated[str, layout_option()] = "aerohaptix-32",
    port: Annotated[str | None, port_option()] = None,
    ble_name: Annotated[str | None, ble_name_option()] = None,
    ble_address: Annotated[str | None, ble_address_option()] = None,
    serial_mode: Annotated[str, serial_mode_option()] = "chain",
    chain: Annotated[int, chain_option()] = 0,
    ble_protocol: Annotated[str | None, ble_protocol_option()] = None,
    level: int = typer.Option(8, "--level", min=1, max=15, help="Level 1..15 to play."),
    duration: float = typer.Option(0.5, "--duration", min=0.0, help="Seconds per actuator."),
    freq: int = typer.Option(2, "--freq", min=0, max=7, help="Frequency index 0..7."),
    as_json: Annotated[bool, json_option("each actuator's check")] = False,
) -> None:
    """Vibrate each actuator in turn; on the virtual vest, check each unit ran and stopped."""

    def run() -> None:
        from rich.console import Console
        from rich.table import Table

        from aerohaptix._cli import progress as progress_bar
        from aerohaptix.vest.vest import Vest

        lay, clock, tr = _open_target(
            layout, transport, port=port, ble_name=ble_name, serial_mode=serial_mode, chain=chain,
            ble_address=ble_address, ble_protocol=ble_protocol,
        )
        virtual = transport == "virtual"
        console = Console()
        rows = []
        failed = 0
        with Vest(lay, tr, frequency=freq, keepalive_hz=0 if virtual else 2.0) as vest:
            with progress_bar() as progress:
                task = progress.add_task("actuators", total=len(lay))
                for a in lay.actuators:
                    progress.update(task, description=f"actuator {a.id}")
                    vest.set({a.id: level})
                    ran = None
                    if virtual:
                        ran = tr.vest.unit(a.chain, a.address)  # type: ignore[attr-defined]
                        clock.t += duration
                    elif duration:
                        time.sleep(duration)
                    vest.set({a.id: 0})
                    if virtual:
                        after = tr.vest.unit(a.chain, a.address)  # type: ignore[attr-defined]
                        ok = ran.running and ran.duty == level and ran.freq == freq and not after.running
                        failed += not ok
                        rows.append((a, ran, after, ok))
                        clock.t += 0.05
                    progress.advance(task)
        if as_json:
            print_json({
                "transport": transport, "level": level, "actuators": len(lay), "failed": failed,
                "checks": [{"id": a.id, "chain": a.chain, "address": a.address, "ran": ran.running,
                            "duty": ran.duty, "freq": ran.freq, "stopped": not after.running, "ok": ok}
                           for a, ran, after, ok in rows],
            })
            if failed:
                raise RuntimeError(f"{failed} of {len(lay)} actuators did not run and stop")
            return
        if virtual:
            table = Table("id", "chain", "address", "ran", "duty", "freq", "stopped", "ok")
            for a, ran, after, ok in rows:
                table.add_row(
                    str(a.id), str(a.chain), str(a.address), "yes" if ran.running else "NO",
                    str(ran.duty), str(ran.freq), "yes" if not after.running else "NO",
                    "ok" if ok else "FAIL",
                )
            console.print(table)
            if failed:
                raise RuntimeError(f"{failed} of {len(lay)} actuators did not run and stop")
            console.print(f"all {len(lay)} actuators ran at level {level} and stopped")
        else:
            console.print(f"played {len(lay)} actuators at level {level}")

    _guard(run)


# --------------------------------------------------------------------------- set


@app.command("set")
def set_levels(
    assignments: list[str] = typer.Argument(None, help="ID=LEVEL pairs, e.g. 3=8 12=15."),
    transport: Annotated[str, transport_option()] = "virtual",
    layout: Annotated[str, layout_option()] = "aerohaptix-32",
    port: Annotated[str | None, port_option()] = None,
    ble_name: Annotated[str | None, ble_name_option()] = None,
    ble_address: Annotated[str | None, ble_address_option()] = None,
    serial_mode: Annotated[str, serial_mode_option()] = "chain",
    chain: Annotated[int, chain_option()] = 0,
    ble_protocol: Annotated[str | None, ble_protocol_option()] = None,
    freq: int = typer.Option(2, "--freq", min=0, max=7, help="Frequency index 0..7."),
    hold: float = typer.Option(
        1.0, "--hold", min=0.0, help="Seconds to keep them on before everything stops."
    ),
    as_json: Annotated[bool, json_option("the commands sent and when each unit acted")] = False,
) -> None:
    """Set actuators by id for --hold seconds, then stop everything."""

    def run() -> None:
        from rich.console import Console
        from rich.table import Table

        from aerohaptix.vest.vest import Vest

        if not (math.isfinite(hold) and 0.0 <= hold <= MAX_HOLD_S):
            raise ValueError(f"--hold: expected 0..{MAX_HOLD_S:g} seconds, got {hold:g}")
        values = parse_assignments(list(assignments or []))
        lay, clock, tr = _open_target(
            layout, transport, port=port, ble_name=ble_name, serial_mode=serial_mode, chain=chain,
            ble_address=ble_address, ble_protocol=ble_protocol,
        )
        virtual = transport == "virtual"
        console = Console()
        with Vest(lay, tr, frequency=freq, keepalive_hz=0 if virtual else 2.0) as vest:
            clock.t = 1.0
            sent = vest.set(values)
            if virtual and as_json:
                report = tr.last_report  # type: ignore[attr-defined]
                cmds = report.commands if report is not None else ()
                print_json({
                    "transport": transport,
                    "commands": [{"chain": c.chain, "address": c.command.address, "start": c.command.start,
                                  "duty": c.command.duty, "freq": c.command.freq, "acted_at_s": c.applied_at,
                                  "latency_s": None if c.applied_at is None else c.applied_at - report.t}
                                 for c in cmds],
                    "running": [{"chain": c, "address": a, "duty": st.duty}
                                for (c, a), st in tr.vest.running().items()],  # type: ignore[attr-defined]
                    "hold_s": hold,
                })
                clock.t += hold
            elif virtual:
                report = tr.last_report  # type: ignore[attr-defined]
                table = Table("chain", "address", "command", "acted at (s)", "latency (ms)")
                for c in report.commands if report is not None else ():
                    cmd = c.command
                    what = f"start duty {cmd.duty} freq {cmd.freq}" if cmd.start else "stop"
                    applied = c.applied_at
                    table.add_row(
                        str(c.chain), str(cmd.address), what,
                        "-" if applied is None else f"{applied:.6f}",
                        _ms(None if applied is None else applied - report.t),
                    )
                console.print(table)
                on = tr.vest.running()  # type: ignore[attr-defined]
                console.print(
                    "running units: "
                    + (", ".join(f"chain {c} address {a} duty {s.duty}" for (c, a), s in on.items())
                       or "none")
                )
                clock.t += hold
            else:
                if as_json:
                    print_json({"transport": transport, "commands_sent": len(sent), "hold_s": hold})
                else:
                    console.print(f"sent {len(sent)} command(s); holding {hold:g} s")
                if hold:
                    time.sleep(hold)
        if not as_json:
            console.print("stopped all actuators")

    _guard(run)


# --------------------------------------------------------------------------- latency


@app.command()
def latency(
    layout: Annotated[str, layout_option()] = "aerohaptix-32",
    firmware: str | None = typer.Option(
        None, "--firmware", help="Firmware profile v1 or v2 (default: the layout's)."
    ),
    per_write: int = typer.Option(10, "--per-write", min=1, max=20,
                                  help="Commands per BLE write (the slots protocol)."),
    ble_protocol: Annotated[str | None, ble_protocol_option()] = None,
    as_json: Annotated[bool, json_option("the budget, the full-update orders and every unit")] = False,
) -> None:
    """Emulated latency: single changes, a full update (naive vs farthest-first), the budget."""

    def run() -> None:
        from rich.console import Console
        from rich.table import Table

        from aerohaptix.protocol import firmware_profile
        from aerohaptix.vest import latency as lat

        lay = _layout(layout)
        fw = firmware or lay.firmware
        profile = firmware_profile(fw)  # validates the name
        # the firmware's own protocol unless --ble-protocol says otherwise
        proto = profile.ble_protocol if ble_protocol is None else resolve_ble_protocol(lay, ble_protocol)
        console = Console()
        budget = lat.latency_budget(lay, firmware=fw, per_write=per_write, protocol=proto)
        cmp = lat.compare_orders(lay, per_write=per_write, protocol=proto)
        if as_json:
            from dataclasses import asdict

            print_json({"layout": lay.name, "firmware": fw, "protocol": proto,
                        "per_write": per_write if proto == "slots" else 1,
                        "budget": asdict(budget), "full_update": asdict(cmp),
                        "units": [asdict(u) for u in lat.unit_latencies(lay)]})
            return
        t = Table("stage", "this project (ms)", "paper (ms)", "source",
                  title=f"End-to-end budget (layout {lay.name}, firmware {fw}, {proto} protocol)")
        for r in budget.rows:
            t.add_row(r.stage, _ms(r.value_s), _ms(r.paper_s), r.source)
        t.add_row("total: input + processing + BLE + 20-unit chain", _ms(budget.total_s),
                  _ms(budget.paper_total_s), f"limit {_ms(budget.limit_s)}")
        if budget.full_update_total_s is not None:
            t.add_row("total with a full update of the layout", _ms(budget.full_update_total_s),
                      "-", f"limit {_ms(budget.limit_s)}")
        console.print(t)
        limit = budget.limit_s * 1e3
        verdict = [f"single change end to end under {limit:.0f} ms: "
                   f"{'yes' if budget.total_s < budget.limit_s else 'NO'}"]
        if budget.full_update_total_s is not None:
            ok = budget.full_update_total_s < budget.limit_s
            verdict.append(f"full update of the layout: {'yes' if ok else 'NO'} "
                           f"({budget.full_update_total_s * 1e3:.1f} ms)")
        verdict.append(f"chain under {budget.chain_limit_s * 1e3:.0f} ms: "
                       f"{'yes' if budget.chain_within_limit else 'NO'}")
        console.print("; ".join(verdict))
        per = f"{per_write} per BLE write" if proto == "slots" else "one JSON object per BLE write"
        t2 = Table("order", "writes", "worst (ms)", "mean (ms)", "spread (ms)", "worst chain part (ms)",
                   title=f"Full update of all {len(lay)} actuators ({per})")
        for u in (cmp.naive, cmp.optimised):
            t2.add_row(u.order, str(u.writes), _ms(u.worst_s), _ms(u.mean_s), _ms(u.spread_s),
                       _ms(u.worst_wire_s))
        console.print(t2)
        t3 = Table("chain", "naive worst (ms)", "farthest-first worst (ms)",
                   "naive chain part (ms)", "farthest-first chain part (ms)", title="Per chain")
        for c in sorted(cmp.naive.per_chain_s):
            t3.add_row(str(c), _ms(cmp.naive.per_chain_s[c]), _ms(cmp.optimised.per_chain_s[c]),
                       _ms(cmp.naive.per_chain_wire_s[c]), _ms(cmp.optimised.per_chain_wire_s[c]))
        console.print(t3)
        t4 = Table("id", "chain", "address", "start (ms)", "stop (ms)",
                   title="Single change, control unit -> unit")
        for u in lat.unit_latencies(lay):
            t4.add_row(str(u.actuator_id), str(u.chain), str(u.address), _ms(u.start_s), _ms(u.stop_s))
        console.print(t4)

    _guard(run)


# --------------------------------------------------------------------------- sweep


@app.command()
def sweep(
    layout: Annotated[str, layout_option()] = "aerohaptix-32",
    level: int = typer.Option(8, "--level", min=1, max=15, help="Level 1..15."),
    freq: int = typer.Option(2, "--freq", min=0, max=7, help="Frequency index 0..7."),
    step: float = typer.Option(0.2, "--step", min=0.001, help="Simulated seconds per actuator."),
    order: str = typer.Option("farthest-first", "--order", help="farthest-first or naive."),
    as_json: Annotated[bool, json_option("the timeline")] = False,
    ble_protocol: Annotated[str | None, ble_protocol_option()] = None,
) -> None:
    """Play a sweep over every actuator of the virtual vest and print its timeline."""

    def run() -> None:
        from rich.console import Console
        from rich.table import Table

        from aerohaptix.vest.transports.virtual import VirtualTransport, VirtualVest
        from aerohaptix.vest.vest import Vest

        lay = _layout(layout)
        clock = _SimClock()
        tr = VirtualTransport(VirtualVest.from_layout(lay), clock=clock,
                              protocol=resolve_ble_protocol(lay, ble_protocol))
        console = Console()
        rows: list[tuple[Any, ...]] = []
        with Vest(lay, tr, frequency=freq, keepalive_hz=0, order=order,
                  install_signal_handlers=False) as vest:
            prev = None
            for k, a in enumerate(lay.actuators):
                clock.t = 1.0 + k * step
                change = {a.id: level}
                if prev is not None:
                    change[prev.id] = 0
                vest.set(change)
                rep = tr.last_report
                assert rep is not None
                on_at = stop_prev = None
                for c in rep.commands:
                    if c.command.address == a.address and c.chain == a.chain:
                        on_at = c.applied_at
                    elif prev is not None and c.chain == prev.chain and c.command.address == prev.address:
                        stop_prev = c.applied_at
                if rows and stop_prev is not None:
                    rows[-1] = (*rows[-1][:5], stop_prev)
                rows.append((a, clock.t, on_at, None if on_at is None else on_at - clock.t,
                             tr.vest.unit(a.chain, a.address).running, None))
                prev = a
            clock.t = 1.0 + len(lay) * step
            vest.set({prev.id: 0})
            rep = tr.last_report
            if rep is not None and rep.commands:
                rows[-1] = (*rows[-1][:5], rep.commands[-1].applied_at)
        still = tr.vest.running()
        if as_json:
            print_json({"layout": lay.name, "level": level, "order": order, "still_running": len(still),
                        "actuators": [{"id": a.id, "chain": a.chain, "address": a.address, "sent_s": sent,
                                       "started_s": on_at, "latency_s": lat_s, "ran": ran, "stopped_s": off}
                                      for a, sent, on_at, lat_s, ran, off in rows]})
            return
        table = Table("id", "chain", "address", "sent (s)", "started (s)", "latency (ms)",
                      "ran", "stopped (s)",
                      title=f"Sweep on the virtual vest ({lay.name}, level {level}, {order})")
        for a, sent, on_at, lat_s, ran, off in rows:
            table.add_row(str(a.id), str(a.chain), str(a.address), f"{sent:.3f}",
                          "-" if on_at is None else f"{on_at:.6f}", _ms(lat_s),
                          "yes" if ran else "NO", "-" if off is None else f"{off:.6f}")
        console.print(table)
        console.print(
            f"{len(rows)} actuators swept; units still running after close: {len(still)}"
        )

    _guard(run)


# --------------------------------------------------------------------------- panel


@app.command()
def panel(
    transport: Annotated[str, transport_option()] = "virtual",
    layout: Annotated[str, layout_option()] = "aerohaptix-32",
    port: Annotated[str | None, port_option()] = None,
    ble_name: Annotated[str | None, ble_name_option()] = None,
    ble_address: Annotated[str | None, ble_address_option()] = None,
    serial_mode: Annotated[str, serial_mode_option()] = "chain",
    chain: Annotated[int, chain_option()] = 0,
    ble_protocol: Annotated[str | None, ble_protocol_option()] = None,
    host: str = typer.Option("127.0.0.1", "--host", help="Address the page listens on."),
    http_port: int = typer.Option(8080, "--http-port", min=0, max=65535, help="Port of the page (0: any free one)."),
    allow_remote: bool = typer.Option(False, "--allow-remote", help="Allow a --host that is not loopback (anyone who reaches it drives the vest)."),
) -> None:
    """Open the vest panel in the browser: click an actuator to pulse it, play patterns, see the state."""

    def run() -> None:
        from aerohaptix._cli import open_transport
        from aerohaptix.vest.vest import Vest
        from aerohaptix.view.panel import VestPanel

        lay = _layout(layout)
        virtual = None
        if transport == "virtual":
            from aerohaptix.vest.transports.virtual import VirtualTransport, VirtualVest

            virtual = VirtualVest.from_layout(lay)
            # the wall clock: the panel is live
            tr: Transport = VirtualTransport(virtual, protocol=resolve_ble_protocol(lay, ble_protocol))
        else:
            tr = open_transport(transport, lay, port=port, ble_name=ble_name, ble_address=ble_address,
                                serial_mode=serial_mode, chain=chain, ble_protocol=ble_protocol)
        with Vest(lay, tr, keepalive_hz=0 if virtual is not None else 2.0) as vest:
            with VestPanel(vest, virtual=virtual, host=host, port=http_port,
                           allow_remote=allow_remote) as page:
                typer.echo(f"vest panel: {page.url} (Ctrl-C to stop; every actuator stops on exit)")
                page.wait()

    _guard(run)
