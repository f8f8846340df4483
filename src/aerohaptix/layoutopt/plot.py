"""Figures (matplotlib, Agg): the layout figure, a coverage map, per-actuator percepts.

* :func:`plot_layout`: the paper's figure: the body with the initial layout (red), the
  optimised one (blue) and lines from each optimised actuator on the left side of the
  body to the point its direction names on a sphere around the body.
* :func:`plot_coverage`: per layout, the mean angular error over held-out participants
  for each sampled direction, on an azimuth-elevation map.
* :func:`plot_perceived`: the perceived directions of every trial, coloured by
  actuator, with the per-actuator mean direction.
"""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from aerohaptix._durable import replacing
from aerohaptix.layoutopt.body import Body, ParametricBody
from aerohaptix.layoutopt.synthetic import angles_of

__all__ = ["plot_coverage", "plot_layout", "plot_perceived"]


def _plt() -> Any:
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _save(fig: Any, path: str | os.PathLike[str] | None) -> Any:
    if path is not None:
        p = Path(path)
        with replacing(p) as tmp:
            fig.savefig(tmp, dpi=130, bbox_inches="tight")
        _plt().close(fig)
    return fig


def plot_layout(
    body: Body,
    initial: Any,
    layout: Any,
    path: str | os.PathLike[str] | None = None,
    *,
    sphere_radius: float = 0.42,
    lines: str = "left",
) -> Any:
    """The body with the initial layout (red), the optimised one (blue) and mapping lines.

    ``initial`` is an (N, 3) array (or an :class:`~.body.InitialGrid`), ``layout`` a
    Layout with positions. ``lines``: ``"left"`` (as the paper), ``"all"`` or ``"none"``.
    Two views, front-left and back-left, each showing the actuators on the side that
    faces the camera. Returns the figure (closed if saved).
    """
    plt = _plt()
    init = np.asarray(getattr(initial, "positions", initial), dtype=float)
    pos = layout.positions
    if pos is None:
        raise ValueError(f"layout {layout.name!r} has no positions to draw")
    pos = np.asarray(pos, dtype=float)
    dirs = np.asarray(layout.directions, dtype=float)
    ref = body.reference
    verts, faces = body.mesh(30, 60) if isinstance(body, ParametricBody) else body.mesh()
    fig = plt.figure(figsize=(11, 6))
    for k, (azim, title) in enumerate(((35, "front-left"), (145, "back-left"))):
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        ax.plot_trisurf(verts[:, 0], verts[:, 1], verts[:, 2], triangles=faces,
                        color=(0.85, 0.82, 0.78), alpha=0.35, linewidth=0, shade=True)
        cam = np.array([math.cos(math.radians(azim)), math.sin(math.radians(azim)), 0.0])
        vis_i = (init - ref) @ cam > -0.02  # draw only the side facing the camera
        vis_o = (pos - ref) @ cam > -0.02
        ax.scatter(*init[vis_i].T, color="#d62728", s=22, depthshade=False,
                   label="initial (uniform)")
        ax.scatter(*pos[vis_o].T, color="#1f77b4", s=30, depthshade=False, label="optimised")
        if lines != "none":
            sel = np.ones(len(pos), bool) if lines == "all" else pos[:, 1] >= ref[1] - 1e-9
            sel &= vis_o
            ends = ref + sphere_radius * dirs
            for p, e in zip(pos[sel], ends[sel], strict=True):
                ax.plot(*np.stack([p, e]).T, color="#1f77b4", alpha=0.55, lw=0.9)
            ax.scatter(*ends[sel].T, color="#1f77b4", marker="x", s=14, depthshade=False)
        r = sphere_radius
        ax.set_xlim(ref[0] - r, ref[0] + r)
        ax.set_ylim(ref[1] - r, ref[1] + r)
        ax.set_zlim(ref[2] - r, ref[2] + r)
        ax.set_box_aspect((1, 1, 1))
        ticks = np.round(np.linspace(-0.4, 0.4, 5), 2)
        ax.set_xticks(ref[0] + ticks)
        ax.set_yticks(ref[1] + ticks)
        ax.set_zticks(ref[2] + ticks)
        ax.view_init(elev=15, azim=azim)
        ax.set_xlabel("x forward (m)")
        ax.set_ylabel("y left (m)")
        ax.set_zlabel("z up (m)")
        ax.set_title(f"{title} view")
        if k == 0:
            ax.legend(loc="upper left", fontsize=8)
    fig.suptitle(f"Initial (red, {len(init)}) and optimised (blue, {len(pos)}) layout "
                 f"{layout.name!r}; lines: actuator -> its direction")
    return _save(fig, path)


def _azel(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    th, ph = angles_of(v)
    return np.degrees(ph), 90.0 - np.degrees(th)


def plot_coverage(result: Any, layouts: dict[str, Any] | None = None,
                  path: str | os.PathLike[str] | None = None, *, label: str | None = None) -> Any:
    """Mean angular error (deg) per sampled direction, one azimuth-elevation map per layout.

    ``label`` says who the participants are (default: "N held-out participant(s)").
    """
    plt = _plt()
    names = list(result.errors)
    fig, axes = plt.subplots(1, len(names), figsize=(6.2 * len(names), 3.8), squeeze=False)
    az, el = _azel(result.directions)
    vmax = max(float(np.degrees(e.mean(axis=0)).max()) for e in result.errors.values())
    sc = None
    for ax, name in zip(axes[0], names, strict=True):
        err = np.degrees(result.errors[name].mean(axis=0))
        sc = ax.scatter(az, el, c=err, s=9, cmap="viridis", vmin=0, vmax=vmax)
        if layouts and name in layouts:
            la, le = _azel(np.asarray(layouts[name].directions))
            ax.scatter(la, le, marker="+", color="white", s=40, linewidths=1.2)
        ax.set_xlim(-180, 180)
        ax.set_ylim(-90, 90)
        ax.set_xticks(range(-180, 181, 45))
        ax.set_xlabel("azimuth phi (deg, + = left)")
        ax.set_ylabel("elevation (deg)")
        n_units = f", {len(layouts[name].directions)} units" if layouts and name in layouts else ""
        ax.set_title(f"{name}{n_units}\nmean {err.mean():.1f} deg, median {np.median(err):.1f} deg",
                     fontsize=10)
        ax.set_facecolor("0.9")
    fig.colorbar(sc, ax=axes[0].tolist(), label="angular error (deg)")
    who = label or f"{len(result.participants)} held-out participant(s)"
    fig.suptitle(f"Coverage: error between a direction and what is felt from the unit that "
                 f"renders it\non {who}; + = actuator directions", y=1.07, fontsize=10)
    return _save(fig, path)


def plot_perceived(df: pd.DataFrame, path: str | os.PathLike[str] | None = None, *,
                   label: str | None = None) -> Any:
    """Every trial's perceived direction (dots) and each actuator's mean (labelled).

    ``label`` (e.g. the file name) goes into the title.
    """
    from aerohaptix.layoutopt.dataset import summarize, validate

    plt = _plt()
    clean = validate(df)
    s = summarize(clean)
    fig, ax = plt.subplots(figsize=(10, 5))
    acts = clean["actuator"].to_numpy()
    cmap = plt.get_cmap("tab20")
    colors = cmap(np.mod(acts, 20))
    ax.scatter(np.degrees(clean["phi"]), 90 - np.degrees(clean["theta"]), c=colors, s=5,
               alpha=0.5)
    mphi = np.degrees(s["mean_phi"].to_numpy())
    mel = 90 - np.degrees(s["mean_theta"].to_numpy())
    ax.scatter(mphi, mel, c=cmap(np.mod(s["actuator"].to_numpy(), 20)), s=40,
               edgecolors="black", linewidths=0.6)
    for a, x, y in zip(s["actuator"], mphi, mel, strict=True):
        ax.annotate(str(a), (x, y), fontsize=6, xytext=(2, 2), textcoords="offset points")
    ax.set_xlim(-180, 180)
    ax.set_ylim(-90, 90)
    ax.set_xticks(range(-180, 181, 45))
    ax.set_xlabel("perceived azimuth phi (deg, + = left)")
    ax.set_ylabel("perceived elevation (deg)")
    sd_t, sd_p = float(s["theta_sd"].mean()), float(s["phi_sd"].mean())
    src = f"{label}: " if label else ""
    ax.set_title(f"Perceived directions per actuator ({src}{len(clean)} trials, "
                 f"{clean['participant'].nunique()} participants)\nlarge dots: each actuator's "
                 f"mean; mean SD theta {sd_t:.2f} rad, phi {sd_p:.2f} rad", fontsize=10)
    ax.grid(alpha=0.3)
    return _save(fig, path)
