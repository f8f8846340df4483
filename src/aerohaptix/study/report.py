"""The paper's objective-results figure and a short summary of the ANOVA tables (markdown or HTML).

Figure (matplotlib, Agg): one row per metric (distance, collisions, input
disagreement).  Left: mean +- SEM of every condition x direction cell, with the
simple-effect post-hoc stars when the interaction was significant.  Right: the
marginal means of each condition (averaged over directions) and each direction
(averaged over conditions), with the main-effect post-hoc stars.  Stars:
``*`` p < .05, ``**`` p < .01, ``***`` p < .001 (Bonferroni-adjusted).
"""

from __future__ import annotations

import html
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import pandas as pd

from aerohaptix.study.stats import OBJECTIVE_METRICS, MetricAnalysis

if TYPE_CHECKING:
    from matplotlib.figure import Figure

__all__ = ["objective_figure", "summary_html", "summary_markdown", "write_report"]

_SHORT = {"forward": "FWD", "right": "R", "upward": "UP"}
_COLORS = ("#4C72B0", "#DD8452", "#55A868", "#C44E52", "#8172B3")


def _sem(x: np.ndarray) -> float:
    x = np.asarray(x, dtype=float)
    return float(x.std(ddof=1) / np.sqrt(len(x))) if len(x) > 1 else 0.0


def _bracket(ax, x1: float, x2: float, y: float, text: str, h: float) -> None:
    ax.plot([x1, x1, x2, x2], [y, y + h, y + h, y], color="k", lw=0.8)
    ax.text((x1 + x2) / 2, y + h, text, ha="center", va="bottom", fontsize=9)


def _draw_brackets(ax, pairs: list[tuple[float, float, str]], bars: list[tuple[float, float]], span: float) -> float:
    """Draw significance brackets, each just above the bars it spans and above any bracket it overlaps; return the top."""
    h = 0.03 * span
    placed: list[tuple[float, float, float]] = []
    top = max((t for _, t in bars if np.isfinite(t)), default=0.0)
    for x1, x2, s in sorted(pairs, key=lambda t: abs(t[1] - t[0])):
        lo, hi = min(x1, x2), max(x1, x2)
        y = max((t for x, t in bars if lo - 1e-9 <= x <= hi + 1e-9 and np.isfinite(t)), default=0.0) + 0.04 * span
        for a, b, py in placed:
            if a <= hi + 0.05 and lo - 0.05 <= b:
                y = max(y, py + 0.1 * span)
        _bracket(ax, x1, x2, y, s, h)
        placed.append((lo, hi, y))
        top = max(top, y + 0.1 * span)
    return top


def objective_figure(
    trials: pd.DataFrame,
    analyses: dict[str, MetricAnalysis] | None = None,
    path: str | Path | None = None,
    *,
    metrics: Sequence[str] = tuple(OBJECTIVE_METRICS),
    subject: str = "participant",
    title: str | None = None,
) -> Figure:
    """Draw the objective-results figure; write it to ``path`` (PNG) when given; return the Figure."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    from aerohaptix.study.stats import _levels, analyze_trials

    if analyses is None:
        analyses = analyze_trials(trials, metrics, subject=subject)
    conds = _levels(trials, "condition")
    dirs = _levels(trials, "direction")
    fig = Figure(figsize=(12, 3.4 * len(metrics)), layout="constrained")
    axes = fig.subplots(len(metrics), 2, squeeze=False, width_ratios=[1.6, 1])
    width = 0.8 / len(dirs)
    for row, m in enumerate(metrics):
        an = analyses.get(m)
        ph = an.posthoc if an is not None else pd.DataFrame()
        label = OBJECTIVE_METRICS.get(m, m)
        # ---- cells
        ax = axes[row][0]
        cell = trials.groupby(["condition", "direction"])[m]
        pos: dict[tuple[str, str], float] = {}
        tops: list[float] = []
        bars: list[tuple[float, float]] = []
        for j, d in enumerate(dirs):
            xs, means, sems = [], [], []
            for i, c in enumerate(conds):
                vals = cell.get_group((c, d)).to_numpy(float) if (c, d) in cell.groups else np.array([np.nan])
                x = i + (j - (len(dirs) - 1) / 2) * width
                pos[(c, d)] = x
                xs.append(x)
                means.append(np.nanmean(vals))
                sems.append(_sem(vals))
            ax.bar(xs, means, width * 0.95, yerr=sems, capsize=3, color=_COLORS[j % len(_COLORS)],
                   label=_SHORT.get(d, d))
            tops += [a + b for a, b in zip(means, sems, strict=True)]
            bars += [(x, a + b) for x, a, b in zip(xs, means, sems, strict=True)]
        ax.set_xticks(range(len(conds)), conds)
        ax.set_xticks([pos[(c, d)] for c in conds for d in dirs],
                      [_SHORT.get(d, d) for c in conds for d in dirs], minor=True)
        ax.tick_params(axis="x", which="minor", labelsize=7)
        ax.xaxis.remove_overlapping_locs = False  # the middle bar sits on the condition's tick
        ax.tick_params(axis="x", which="major", pad=14, length=0)
        ax.set_ylabel(label)
        ax.set_title(f"{label}: condition x direction")
        top = np.nanmax(tops) if tops else 1.0
        span = top if top > 0 else 1.0
        pairs = []
        if len(ph):
            simple = ph[ph["family"].str.startswith("simple:") & (ph["stars"] != "")]
            for _, r in simple.iterrows():
                if r["factor"] == "condition":
                    a, b = (r["a"], r["at"]), (r["b"], r["at"])
                else:
                    a, b = (r["at"], r["a"]), (r["at"], r["b"])
                if a in pos and b in pos:
                    pairs.append((pos[a], pos[b], r["stars"]))
        ytop = _draw_brackets(ax, pairs, bars, span)
        ax.set_ylim(0, max(ytop, top * 1.1) + 0.02 * span)
        # ---- marginal means
        ax = axes[row][1]
        groups = [("condition", c) for c in conds] + [("direction", d) for d in dirs]
        xs = list(range(len(conds))) + [len(conds) + 0.6 + k for k in range(len(dirs))]
        means, sems = [], []
        for f, lv in groups:
            per = trials[trials[f] == lv].groupby(subject)[m].mean().to_numpy(float)
            means.append(float(np.mean(per)) if len(per) else np.nan)
            sems.append(_sem(per))
        colors = ["#999999"] * len(conds) + [_COLORS[k % len(_COLORS)] for k in range(len(dirs))]
        ax.bar(xs, means, 0.7, yerr=sems, capsize=3, color=colors)
        ax.set_xticks(xs, list(conds) + [_SHORT.get(d, d) for d in dirs])
        ax.set_title(f"{label}: main effects")
        mpos = {g: x for g, x in zip(groups, xs, strict=True)}
        top = np.nanmax(np.add(means, sems)) if means else 1.0
        span = top if top > 0 else 1.0
        pairs = []
        if len(ph):
            main = ph[ph["family"].str.startswith("main:") & (ph["stars"] != "")]
            for _, r in main.iterrows():
                a, b = (r["factor"], r["a"]), (r["factor"], r["b"])
                if a in mpos and b in mpos:
                    pairs.append((mpos[a], mpos[b], r["stars"]))
        ytop = _draw_brackets(ax, pairs, [(x, a + b) for x, a, b in zip(xs, means, sems, strict=True)], span)
        ax.set_ylim(0, max(ytop, top * 1.1) + 0.02 * span)
        if an is not None:
            txt = "   ".join(f"{e.source.replace('condition', 'cond.').replace('direction', 'dir.')}: {e.text()}"
                               for e in an.anova.effects[:2])
            if len(an.anova.effects) > 2:
                e = an.anova.effects[2]
                txt += f"\ninteraction: {e.text()}"
            ax.set_xlabel(txt, fontsize=7)
    n = trials[subject].nunique()
    fig.suptitle(title or f"Objective measures (mean \u00b1 SEM, n = {n}); * p<.05, ** p<.01, *** p<.001 (Bonferroni)")
    if path is not None:
        fig.savefig(Path(path), dpi=110)
    return fig


def _anova_rows(an: MetricAnalysis) -> list[list[str]]:
    rows = []
    for e in an.anova.effects:
        rows.append([e.source, f"{e.df1:g}", f"{e.df2:g}", f"{e.F:.3f}", f"{e.p_unc:.4f}", f"{e.eps:.3f}",
                     f"{e.p_gg:.4f}", f"{e.sphericity_p:.3f}", f"{e.np2:.3f}", e.text()])
    return rows


_ANOVA_HEAD = ["effect", "df1", "df2", "F", "p", "GG eps", "p (GG)", "Mauchly p", "partial eta2", "reported"]
_PH_HEAD = ["family", "a", "b", "mean diff", "t", "df", "p (unc.)", "p (Bonferroni)", ""]


def _ph_rows(an: MetricAnalysis) -> list[list[str]]:
    return [[r["family"], str(r["a"]), str(r["b"]), f"{r['mean_diff']:.3f}", f"{r['t']:.3f}", str(r["df"]),
             f"{r['p_unc']:.4f}", f"{r['p_bonf']:.4f}", r["stars"]] for _, r in an.posthoc.iterrows()]


def _dropped(an: MetricAnalysis) -> list[str]:
    """A line naming the participants left out (a missing cell), so the n is never silently smaller."""
    if not an.anova.dropped:
        return []
    return [f"Left out (a missing cell): {an.anova.subject} " + ", ".join(map(str, an.anova.dropped)) + ".", ""]


def summary_markdown(analyses: dict[str, MetricAnalysis], *, notes: Sequence[str] = ()) -> str:
    """The ANOVA and post-hoc tables of each metric as markdown."""

    def table(head: list[str], rows: list[list[str]]) -> list[str]:
        return ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)] + ["| " + " | ".join(r) + " |" for r in rows]

    out = ["# Objective measures: two-way repeated-measures ANOVA", ""]
    out += [f"- {n}" for n in notes] + ([""] if notes else [])
    for m, an in analyses.items():
        out += [f"## {OBJECTIVE_METRICS.get(m, m)} (n = {an.anova.n})", ""] + _dropped(an)
        out += table(_ANOVA_HEAD, _anova_rows(an)) + [""]
        if len(an.posthoc):
            out += ["Post-hoc (paired t, Bonferroni per family, as SPSS):", ""]
            out += table(_PH_HEAD, _ph_rows(an)) + [""]
        else:
            out += ["No significant effect: no post-hoc tests.", ""]
    return "\n".join(out)


def summary_html(analyses: dict[str, MetricAnalysis], *, figure: str | None = None, notes: Sequence[str] = ()) -> str:
    """The same tables as a self-contained HTML page (the figure linked as a local file)."""

    def table(head: list[str], rows: list[list[str]]) -> str:
        h = "".join(f"<th>{html.escape(x)}</th>" for x in head)
        b = "".join("<tr>" + "".join(f"<td>{html.escape(x)}</td>" for x in r) + "</tr>" for r in rows)
        return f"<table><thead><tr>{h}</tr></thead><tbody>{b}</tbody></table>"

    parts = ["<!doctype html><html><head><meta charset='utf-8'><title>aerohaptix study analysis</title>",
             "<style>body{font-family:sans-serif;max-width:70em;margin:2em auto}table{border-collapse:collapse;"
             "margin:.5em 0}td,th{border:1px solid #ccc;padding:2px 6px;font-size:90%}</style></head><body>",
             "<h1>Objective measures: two-way repeated-measures ANOVA</h1>"]
    if notes:
        parts.append("<ul>" + "".join(f"<li>{html.escape(n)}</li>" for n in notes) + "</ul>")
    if figure:
        parts.append(f"<img src='{html.escape(figure)}' style='max-width:100%'>")
    for m, an in analyses.items():
        parts.append(f"<h2>{html.escape(OBJECTIVE_METRICS.get(m, m))} (n = {an.anova.n})</h2>")
        parts += [f"<p>{html.escape(t)}</p>" for t in _dropped(an)[:1]]
        parts.append(table(_ANOVA_HEAD, _anova_rows(an)))
        if len(an.posthoc):
            parts.append(table(_PH_HEAD, _ph_rows(an)))
    parts.append("</body></html>")
    return "\n".join(parts)


def write_report(
    trials: pd.DataFrame,
    out: str | Path,
    analyses: dict[str, MetricAnalysis] | None = None,
    *,
    notes: Sequence[str] = (),
) -> dict[str, Path]:
    """Write ``objective.png``, ``summary.md``, ``summary.html`` and ``posthoc.csv`` into ``out``."""
    from aerohaptix.study.stats import analyze_trials

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if analyses is None:
        analyses = analyze_trials(trials)
    fig_path = out / "objective.png"
    objective_figure(trials, analyses, fig_path)
    md = out / "summary.md"
    md.write_text(summary_markdown(analyses, notes=notes) + "\n")
    page = out / "summary.html"
    page.write_text(summary_html(analyses, figure=fig_path.name, notes=notes))
    ph = out / "posthoc.csv"
    frames = [a.posthoc for a in analyses.values() if len(a.posthoc)]
    (pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()).to_csv(ph, index=False)
    return {"figure": fig_path, "markdown": md, "html": page, "posthoc": ph}

