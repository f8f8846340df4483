"""``aerohaptix demo``: one simulated participant flies NA, FSC and VSC in three tunnels.

Runs the nine flights on seeded scenes with a progress bar, prints the metrics
and writes a report folder (``index.html`` with the flight paths, the vest's
actuator levels and the metrics; ``metrics.csv``, ``metrics.json``, per-frame
logs as Parquet).  Offline: matplotlib's Agg backend, PNG files, no CDN.
"""

from __future__ import annotations

import time
import webbrowser
from dataclasses import replace
from pathlib import Path
from typing import Annotated

import typer

from aerohaptix._cli import force_option, json_option, out_option, preset_option, seed_option

__all__ = ["DEMO_CONDITIONS", "demo", "run_demo"]

DEMO_CONDITIONS: tuple[str, ...] = ("NA", "FSC", "VSC")


def run_demo(
    out: str | Path = "aerohaptix-report",
    seed: int = 0,
    quick: bool = False,
    preset: str = "default",  # aerohaptix.study.simulate.STUDY_PRESET
    conditions: tuple[str, ...] = DEMO_CONDITIONS,
    directions: tuple[str, ...] = ("forward", "right", "upward"),
    progress: bool = True,
    console=None,  # noqa: ANN001 - rich Console or None
    csv_logs: bool = False,
    replays: bool | None = None,
    force: bool = True,
    as_json: bool = False,
) -> dict[str, Path]:
    """Fly every (direction, condition) once and write the report; return the paths written.

    ``quick`` shortens the tunnels to 15 m with 5 obstacles (for tests and a
    first look); the full run uses the paper's 50 m tunnels with 15 obstacles.
    ``replays``: write each flight's static 3-D replay page (default: when viser
    is installed).
    Every argument is checked before the first flight; without ``force`` an
    existing, non-empty ``out`` folder is refused.  ``as_json`` prints the metrics
    as JSON on stdout instead of the table.
    """
    from rich.console import Console
    from rich.table import Table

    from aerohaptix._cli import print_json, refuse_overwrite
    from aerohaptix._cli import progress as progress_bar
    from aerohaptix.cbf.presets import get_preset
    from aerohaptix.sim.pilot import sample_operator
    from aerohaptix.sim.report import write_report
    from aerohaptix.sim.scene import GeneratorConfig, Tunnel, generate_scene
    from aerohaptix.sim.trial import run_trial

    console = console or Console()
    out = Path(out)
    get_preset(preset)  # a bad preset is reported before anything is drawn
    refuse_overwrite(out, force)
    if not out.parent.is_dir():
        # only the folder --out names is created, never the folders above it
        raise FileNotFoundError(f"{out.parent}: no such folder for --out {out} (create it first)")
    participant = sample_operator(seed)
    if quick:
        cfg = GeneratorConfig(n_obstacles=5, along_range=(4.0, 12.0))
        tunnel_len = 15.0
        max_time = 30.0
    else:
        cfg = GeneratorConfig()
        tunnel_len = 50.0
        max_time = 90.0
    scenes = {
        d: generate_scene(d, seed, config=cfg, tunnel=replace(Tunnel(direction=d), length=tunnel_len))
        for d in directions
    }
    jobs = [(d, c) for d in directions for c in conditions]
    results = []
    t0 = time.perf_counter()
    with progress_bar(console=console if console.stderr else None, disable=not progress) as bar:
        task = bar.add_task("flying", total=len(jobs) + 1)
        for k, (d, c) in enumerate(jobs):
            bar.update(task, description=f"flying {d:7s} {c}")
            # the same participant, a per-flight noise seed
            results.append(run_trial(scenes[d], c, participant, seed=seed * 1000 + k, preset=preset,
                                     max_time=max_time))
            bar.advance(task)
        bar.update(task, description="writing the report")
        notes = [
            f"One simulated participant (seed {seed}), seeded scenes, CBF preset '{preset}': "
            + _PRESET_WHY.get(preset, "a preset given on the command line."),
            "NA: no feedback; FSC: force from the global CBF on a simulated Falcon; "
            "VSC: vibration from MultiCBF on a virtual vest (wire timing in the loop). "
            "Assistance is off in all three: the CBF only gives feedback, as in the paper.",
            "Simulated operators are a documented model (docs/sim.md), not people: "
            "the numbers show what the pipeline does, not what a study would find.",
        ]
        if quick:
            notes.append("Quick mode: 15 m tunnels with 5 obstacles.")
        written = write_report(results, out, title="aerohaptix demo: simulated flights", notes=notes,
                               csv_logs=csv_logs, replays=replays)
        bar.advance(task)
    if as_json:
        print_json({"seed": seed, "preset": preset, "quick": quick, "seconds": time.perf_counter() - t0,
                    "report": str(written["html"].resolve()),
                    "flights": [{"direction": r.scene.direction, "condition": r.condition, **r.metrics}
                                for r in results]})
        return written
    table = Table(title=f"aerohaptix demo (seed {seed}, {time.perf_counter() - t0:.1f} s)")
    for col in ("tunnel", "cond.", "dist. m", "time s", "coll.", "episodes", "contact s", "disagr.",
                "bounded", "m/s", "end"):
        table.add_column(col, justify="right")
    for r in results:
        m = r.metrics
        table.add_row(r.scene.direction, r.condition, f"{m['distance_m']:.1f}", f"{m['duration_s']:.1f}",
                      str(m["collision_events"]), str(m["contact_episodes"]), f"{m['collided_s']:.2f}",
                      f"{m['input_disagreement']:.2f}", f"{m['input_disagreement_bounded']:.2f}",
                      f"{m['mean_speed_mps']:.2f}", "yes" if m["completed"] else "no")
    console.print(table)
    console.print(f"preset '{preset}': {_PRESET_WHY.get(preset, 'given on the command line')}")
    console.print("coll. = collision events (the authors' rule); episodes = contacts less than 1 s apart merged; "
                  "disagr. = mean |u_safe - u_ref| of the global CBF; bounded = the same with each frame capped "
                  "at the vehicle's authority (20 m/s^2); end = reached the end of the tunnel")
    console.print(f"report: {written['html'].resolve()}")
    from aerohaptix.cbf import _kernels

    if _kernels._STATE.get("compiler") is not None and "frame" not in _kernels._STATE:
        console.print("note: first run on this machine: the CBF ran on its numpy path (the same results) "
                      "while the compiled kernel is built in the background for the next runs")
    return written


_PRESET_WHY = {
    "default": "the study's default: barriers from the obstacles' true shapes (the upward tunnel's bars stay "
               "horizontal bars) and a QP bounded by the vehicle's authority (docs/study.md, Which preset).",
    "paper": "the authors' code as it rendered: every cylinder an infinite vertical column, so each of the "
             "upward tunnel's horizontal bars cues as a column through the whole shaft (docs/study.md).",
}


def demo(
    out: Annotated[Path, out_option("Folder to write the report into.")] = Path("aerohaptix-report"),
    seed: Annotated[int, seed_option("Seed of the scenes and the simulated participant.")] = 0,
    quick: Annotated[bool, typer.Option("--quick", help="Short tunnels (15 m, 5 obstacles): a fast first look.")] = False,
    open_browser: Annotated[
        bool, typer.Option("--open", help="Open the report's index.html in a web browser when done.")
    ] = False,
    preset: Annotated[str, preset_option()] = "default",  # the study's STUDY_PRESET
    csv: Annotated[bool, typer.Option("--csv", help="Also write each flight's per-frame log as CSV.")] = False,
    replays: Annotated[bool | None, typer.Option("--replays/--no-replays", help="Write each flight's static 3-D replay page (default: when viser is installed).")] = None,
    force: Annotated[bool, force_option()] = False,
    as_json: Annotated[bool, json_option("the metrics of every flight")] = False,
) -> None:
    """Fly NA, FSC and VSC in the forward, right and upward tunnels and write an HTML report."""
    written = run_demo(out=out, seed=seed, quick=quick, preset=preset, csv_logs=csv, replays=replays, force=force,
                       as_json=as_json)
    if open_browser:
        webbrowser.open(written["html"].resolve().as_uri())
