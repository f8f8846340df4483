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
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from aerohaptix._durable import replace_text, replacing
from aerohaptix.study.stats import OBJECTIVE_METRICS, MetricAnalysis
from aerohaptix.study.stats import format_number as fmt

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from aerohaptix.study.questionnaires import ItemAnalysis

__all__ = ["analyze_subjective", "objective_figure", "subjective_figure", "summary_html", "summary_markdown", "write_report"]

_SHORT = {"forward": "FWD", "right": "R", "upward": "UP"}
_COLORS = ("#4C72B0", "#DD8452", "#55A868", "#C44E52", "#8172B3")


def _sem(x: np.ndarray) -> float:
    x = np.asarray(x, dtype=float)
    return float(x.std(ddof=1) / np.sqrt(len(x))) if len(x) > 1 else 0.0


def _bracket(ax, x1: float, x2: float, y: float, text: str, h: float) -> None:
    ax.plot([x1, x1, x2, x2], [y, y + h, y + h, y], color="k", lw=0.8)
    ax.text((x1 + x2) / 2, y + h, text, ha="center", va="bottom", fontsize=9)


def _bottom(lows, top: float) -> float:
    """Where a y axis starts: 0, unless every bar's low end lies far above it (e.g. distances of 50-54 m)."""
    lo = np.asarray(lows, dtype=float)
    lo = lo[np.isfinite(lo)]
    if not len(lo) or not np.isfinite(top) or lo.min() <= 0:
        return 0.0
    low = float(lo.min())
    if low < 0.75 * top:  # the data start near enough to 0: keep the true zero
        return 0.0
    return max(0.0, low - 0.3 * max(top - low, 1e-9 + 0.01 * abs(top)))


def _draw_brackets(ax, pairs: list[tuple[float, float, str]], bars: list[tuple[float, float]], span: float,
                   base: float = 0.0) -> float:
    """Draw significance brackets, each just above the bars it spans and above any bracket it overlaps; return the top."""
    h = 0.03 * span
    placed: list[tuple[float, float, float]] = []
    top = max((t for _, t in bars if np.isfinite(t)), default=base)
    for x1, x2, s in sorted(pairs, key=lambda t: abs(t[1] - t[0])):
        lo, hi = min(x1, x2), max(x1, x2)
        y = max((t for x, t in bars if lo - 1e-9 <= x <= hi + 1e-9 and np.isfinite(t)), default=base) + 0.04 * span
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
        # the participants of the ANOVA only (listwise: a participant missing a cell is left out everywhere)
        tm = trials[~trials[subject].isin(an.anova.dropped)] if an is not None else trials
        tm = tm[pd.to_numeric(tm[m], errors="coerce").notna()]
        # ---- cells
        ax = axes[row][0]
        cell = tm.groupby(["condition", "direction"])[m]
        pos: dict[tuple[str, str], float] = {}
        tops: list[float] = []
        lows: list[float] = []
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
            lows += [a - b for a, b in zip(means, sems, strict=True)]
            bars += [(x, a + b) for x, a, b in zip(xs, means, sems, strict=True)]
        ax.set_xticks(range(len(conds)), conds)
        ax.set_xticks([pos[(c, d)] for c in conds for d in dirs],
                      [_SHORT.get(d, d) for c in conds for d in dirs], minor=True)
        ax.tick_params(axis="x", which="minor", labelsize=7)
        ax.xaxis.remove_overlapping_locs = False  # the middle bar sits on the condition's tick
        ax.tick_params(axis="x", which="major", pad=14, length=0)
        ax.set_ylabel(label)
        ax.set_title(f"{label}: condition x direction")
        ax.legend(title="direction", fontsize=8, title_fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
        top = np.nanmax(tops) if tops else 1.0
        bottom = _bottom(lows, top)
        span = (top - bottom) if top > bottom else 1.0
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
        ytop = _draw_brackets(ax, pairs, bars, span, base=bottom)
        ax.set_ylim(bottom, max(ytop, top + 0.25 * span) + 0.02 * span)
        # ---- marginal means
        ax = axes[row][1]
        groups = [("condition", c) for c in conds] + [("direction", d) for d in dirs]
        xs = list(range(len(conds))) + [len(conds) + 0.6 + k for k in range(len(dirs))]
        means, sems = [], []
        for f, lv in groups:
            per = tm[tm[f] == lv].groupby(subject)[m].mean().to_numpy(float)
            means.append(float(np.mean(per)) if len(per) else np.nan)
            sems.append(_sem(per))
        colors = ["#999999"] * len(conds) + [_COLORS[k % len(_COLORS)] for k in range(len(dirs))]
        ax.bar(xs, means, 0.7, yerr=sems, capsize=3, color=colors)
        ax.set_xticks(xs, list(conds) + [_SHORT.get(d, d) for d in dirs])
        ax.set_title(f"{label}: main effects")
        mpos = {g: x for g, x in zip(groups, xs, strict=True)}
        top = np.nanmax(np.add(means, sems)) if means else 1.0
        bottom = _bottom(np.subtract(means, sems), top)
        span = (top - bottom) if top > bottom else 1.0
        pairs = []
        if len(ph):
            main = ph[ph["family"].str.startswith("main:") & (ph["stars"] != "")]
            for _, r in main.iterrows():
                a, b = (r["factor"], r["a"]), (r["factor"], r["b"])
                if a in mpos and b in mpos:
                    pairs.append((mpos[a], mpos[b], r["stars"]))
        ytop = _draw_brackets(ax, pairs, [(x, a + b) for x, a, b in zip(xs, means, sems, strict=True)], span,
                              base=bottom)
        ax.set_ylim(bottom, max(ytop, top + 0.1 * span) + 0.02 * span)
        if an is not None:
            names = {"condition": "condition", "direction": "direction", "condition * direction": "interaction"}
            ax.set_xlabel("\n".join(f"{names.get(e.source, e.source)}: {e.text()}" for e in an.anova.effects),
                          fontsize=7)
    n = len(set(trials[subject]) - set().union(*(set(a.anova.dropped) for a in analyses.values() if a is not None)))
    fig.suptitle(title or f"Objective measures (mean \u00b1 SEM, n = {n}); * p<.05, ** p<.01, *** p<.001 (Bonferroni)")
    if path is not None:
        _save_figure(fig, path)
    return fig


def _anova_rows(an: MetricAnalysis) -> list[list[str]]:
    rows = []
    for e in an.anova.effects:
        rows.append([e.source, f"{e.df1:g}", f"{e.df2:g}", fmt(e.F), fmt(e.p_unc, ".4f"), fmt(e.eps),
                     fmt(e.p_gg, ".4f"), fmt(e.sphericity_p), fmt(e.np2), e.text()])
    return rows


_ANOVA_HEAD = ["effect", "df1", "df2", "F", "p", "GG eps", "p (GG)", "Mauchly p", "partial eta2", "reported"]
_PH_HEAD = ["family", "a", "b", "mean diff", "t", "df", "p (unc.)", "p (Bonferroni)", ""]


def _ph_rows(an: MetricAnalysis) -> list[list[str]]:
    return [[r["family"], str(r["a"]), str(r["b"]), f"{r['mean_diff']:.3f}", fmt(r["t"]), str(r["df"]),
             fmt(r["p_unc"], ".4f"), fmt(r["p_bonf"], ".4f"), r["stars"]] for _, r in an.posthoc.iterrows()]


def _dropped(an: MetricAnalysis) -> list[str]:
    """A line naming the participants left out (a missing cell), so the n is never silently smaller."""
    if not an.anova.dropped:
        return []
    return [f"Left out (a missing cell): {an.anova.subject} " + ", ".join(map(str, an.anova.dropped)) + ".", ""]


def _blocks(analyses: dict[str, MetricAnalysis], notes: Sequence[str], questionnaires: dict[str, ItemAnalysis] | None,
            sa: dict[str, MetricAnalysis | str] | None, figures: Sequence[str] = ()) -> list[tuple]:
    """The summary as blocks (heading, paragraph, list, table, image) that markdown and HTML both render."""
    b: list[tuple] = [("h1", "Objective measures: two-way repeated-measures ANOVA")]
    if notes:
        b.append(("ul", list(notes)))
    if figures:
        b.append(("img", figures[0]))
    for m, an in analyses.items():
        b += _anova_blocks(OBJECTIVE_METRICS.get(m, m), an,
                           caption="Post-hoc (paired t, Bonferroni per family, as SPSS):",
                           none="No significant effect: no post-hoc tests.")
    if questionnaires is not None or sa is not None:
        b.append(("h1", "Subjective measures: questionnaires and situational awareness"))
        if len(figures) > 1:
            b.append(("img", figures[1]))
    if questionnaires is not None:
        b.append(("h2", "NASA-TLX and sense of control (Friedman; Wilcoxon signed-rank post-hoc)"))
        rows = [[name, str(it.friedman.n), it.friedman.text(), f"{it.friedman.kendall_w:.3f}"]
                for name, it in questionnaires.items()]
        b.append(("table", ["item", "n", "Friedman", "Kendall's W"], rows))
        ph = [[name, r["a"], r["b"], f"{r['median_a']:g}", f"{r['median_b']:g}", f"{r['z']:.3f}", f"{r['p_unc']:.4f}",
               f"{r['p_adj']:.4f}", r["stars"]] for name, it in questionnaires.items() for _, r in it.posthoc.iterrows()]
        if ph:
            b.append(("table", ["item", "a", "b", "median a", "median b", "z", "p (unc.)", "p (adj.)", ""], ph))
        else:
            b.append(("p", "No significant Friedman test: no post-hoc tests."))
    if sa is not None:
        for item, an in sa.items():
            title = f"Situational awareness: {item} (RM-ANOVA, haptic condition x direction)"
            if isinstance(an, str):
                b += [("h2", title), ("p", an)]
                continue
            b += _anova_blocks(title, an)
    return b


def _anova_blocks(title: str, an: Any, *, caption: str | None = None, none: str | None = None) -> list[tuple]:
    """One RM-ANOVA's blocks: heading with n, dropped participants, notes, the table, the post-hoc table.

    ``caption``: a paragraph before the post-hoc table; ``none``: what to say when there is none.
    """
    b: list[tuple] = [("h2", f"{title} (n = {an.anova.n})")]
    b += [("p", t) for t in _dropped(an) if t]
    if an.anova.notes:
        b.append(("ul", [f"note: {n}" for n in an.anova.notes]))
    b.append(("table", _ANOVA_HEAD, _anova_rows(an)))
    if len(an.posthoc):
        if caption:
            b.append(("p", caption))
        b.append(("table", _PH_HEAD, _ph_rows(an)))
    elif none:
        b.append(("p", none))
    return b


def _save_figure(fig: Any, path: str | Path) -> None:
    with replacing(Path(path)) as tmp:
        fig.savefig(tmp, dpi=110)


def summary_markdown(analyses: dict[str, MetricAnalysis], *, notes: Sequence[str] = (),
                     questionnaires: dict[str, ItemAnalysis] | None = None,
                     sa: dict[str, MetricAnalysis | str] | None = None, figures: Sequence[str] = ()) -> str:
    """Every result as markdown: the ANOVA and post-hoc tables of each metric, the questionnaires and SA."""
    out: list[str] = []
    for blk in _blocks(analyses, notes, questionnaires, sa, figures):
        kind = blk[0]
        if kind in ("h1", "h2"):
            out += [("# " if kind == "h1" else "## ") + blk[1], ""]
        elif kind == "p":
            out += [blk[1], ""]
        elif kind == "ul":
            out += [f"- {x}" for x in blk[1]] + [""]
        elif kind == "img":
            out += [f"![figure]({blk[1]})", ""]
        else:
            head, rows = blk[1], blk[2]
            out += ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
            out += ["| " + " | ".join(r) + " |" for r in rows] + [""]
    return "\n".join(out)


def summary_html(analyses: dict[str, MetricAnalysis], *, figure: str | None = None, notes: Sequence[str] = (),
                 questionnaires: dict[str, ItemAnalysis] | None = None,
                 sa: dict[str, MetricAnalysis | str] | None = None, figures: Sequence[str] = ()) -> str:
    """The same results as a self-contained HTML page (the figures linked as local files)."""
    e = html.escape
    parts = ["<!doctype html><html><head><meta charset='utf-8'><title>aerohaptix study analysis</title>",
             "<style>body{font-family:sans-serif;max-width:70em;margin:2em auto}table{border-collapse:collapse;"
             "margin:.5em 0}td,th{border:1px solid #ccc;padding:2px 6px;font-size:90%}</style></head><body>"]
    figs = list(figures) or ([figure] if figure else [])
    for blk in _blocks(analyses, notes, questionnaires, sa, figs):
        kind = blk[0]
        if kind in ("h1", "h2"):
            parts.append(f"<{kind}>{e(blk[1])}</{kind}>")
        elif kind == "p":
            parts.append(f"<p>{e(blk[1])}</p>")
        elif kind == "ul":
            parts.append("<ul>" + "".join(f"<li>{e(x)}</li>" for x in blk[1]) + "</ul>")
        elif kind == "img":
            parts.append(f"<img src='{e(blk[1])}' style='max-width:100%'>")
        else:
            h = "".join(f"<th>{e(x)}</th>" for x in blk[1])
            body = "".join("<tr>" + "".join(f"<td>{e(x)}</td>" for x in r) + "</tr>" for r in blk[2])
            parts.append(f"<table><thead><tr>{h}</tr></thead><tbody>{body}</tbody></table>")
    parts.append("</body></html>")
    return "\n".join(parts)


def _bars(ax, groups: list[str], series: list[tuple[str, list[np.ndarray]]], *, ylabel: str, title: str,
          ylim: tuple[float, float] | None = None) -> None:
    """Grouped bars (mean +- SEM): one group per entry of ``groups``, one bar per series (legend)."""
    width = 0.8 / max(len(series), 1)
    for j, (name, vals) in enumerate(series):
        xs = [i + (j - (len(series) - 1) / 2) * width for i in range(len(groups))]
        means = [float(np.mean(v)) if len(v) else np.nan for v in vals]
        ax.bar(xs, means, width * 0.95, yerr=[_sem(v) for v in vals], capsize=2, color=_COLORS[j % len(_COLORS)],
               label=name)
    ax.set_xticks(range(len(groups)), groups, fontsize=8)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    if ylim is not None:
        ax.set_ylim(*ylim)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.0, 1.0))


def subjective_figure(responses: pd.DataFrame, path: str | Path | None = None, *,
                      questionnaires: dict[str, ItemAnalysis] | None = None) -> Figure:
    """NASA-TLX (subscales and raw / weighted TLX), the Likert items and the SA probe scores, by condition.

    Mean +- SEM over participants; Wilcoxon post-hoc stars (adjusted p) in the bar labels' titles.
    """
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    from aerohaptix.study.questionnaires import LIKERT_QUESTIONS, TLX_SUBSCALES, tlx_scores
    from aerohaptix.study.stats import _levels

    conds = _levels(responses, "condition")
    fig = Figure(figsize=(12, 10), layout="constrained")
    axes = fig.subplots(3, 1)

    def sig(item: str) -> str:
        it = (questionnaires or {}).get(item)
        if it is None or not len(it.posthoc):
            return ""
        s = [f"{r['a']}-{r['b']} {r['stars']}" for _, r in it.posthoc.iterrows() if r["stars"]]
        return (" [" + ", ".join(s) + "]") if s else ""

    tlx = responses[responses["item"].str.startswith("tlx_")]
    if len(tlx):
        sc = tlx_scores(responses)
        cols = [f"tlx_{s}" for s in TLX_SUBSCALES] + ["raw_tlx"] + (["weighted_tlx"] if "weighted_tlx" in sc else [])
        groups = [c.replace("tlx_", "") + sig(c) for c in cols]
        series = [(c, [sc.loc[sc["condition"] == c, col].dropna().to_numpy(float) for col in cols]) for c in conds]
        _bars(axes[0], groups, series, ylabel="rating (0-100)", title="NASA-TLX (lower is less workload)",
              ylim=(0, 100))
    else:
        axes[0].set_axis_off()
    lk = [q for q in LIKERT_QUESTIONS if (responses["item"] == q).any()]
    if lk:
        series = [(c, [responses.loc[(responses["item"] == q) & (responses["condition"] == c), "value"].to_numpy(float)
                       for q in lk]) for c in conds]
        _bars(axes[1], [f"{q}{sig(q)}" for q in lk], series, ylabel="answer (1-7)",
              title="Sense of control (7-point Likert)", ylim=(0, 7.5))
    else:
        axes[1].set_axis_off()
    sa = responses[responses["item"].isin(["sa_visual", "sa_haptic"])]
    if len(sa):
        dirs = _levels(sa, "direction")
        groups = [f"{item} {_SHORT.get(d, d)}" for item in ("sa_visual", "sa_haptic") for d in dirs]
        series = [(c, [sa.loc[(sa["item"] == item) & (sa["direction"] == d) & (sa["condition"] == c)]
                       .groupby("participant")["value"].mean().to_numpy(float)
                       for item in ("sa_visual", "sa_haptic") for d in dirs]) for c in conds]
        _bars(axes[2], groups, series, ylabel="sectors reported", title="Situational awareness probe (sectors scored)")
    else:
        axes[2].set_axis_off()
    n = responses["participant"].nunique()
    fig.suptitle(f"Subjective measures (mean \u00b1 SEM, n = {n}); Wilcoxon * p<.05, ** p<.01, *** p<.001")
    if path is not None:
        _save_figure(fig, path)
    return fig


def write_report(
    trials: pd.DataFrame,
    out: str | Path,
    analyses: dict[str, MetricAnalysis] | None = None,
    *,
    notes: Sequence[str] = (),
    responses: pd.DataFrame | None = None,
) -> dict[str, Path]:
    """Write ``objective.png``, ``summary.md``, ``summary.html`` and ``posthoc.csv`` into ``out``.

    With ``responses`` (validated long-format answers) also ``subjective.png`` and
    the questionnaire and situational-awareness results in both summaries.  The
    figure shows the metrics of ``analyses`` (``--metrics``), each from the
    participants its ANOVA kept.
    """
    from aerohaptix.study.stats import analyze_trials

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    if analyses is None:
        analyses = analyze_trials(trials)
    fig_path = out / "objective.png"
    objective_figure(trials, analyses, fig_path, metrics=tuple(analyses))
    figures = [fig_path.name]
    written: dict[str, Path] = {"figure": fig_path}
    q = sa = None
    if responses is not None:
        q, sa = analyze_subjective(responses)
        sub = out / "subjective.png"
        subjective_figure(responses, sub, questionnaires=q)
        figures.append(sub.name)
        written["subjective"] = sub
    md = out / "summary.md"
    replace_text(md, summary_markdown(analyses, notes=notes, questionnaires=q, sa=sa, figures=figures) + "\n")
    page = out / "summary.html"
    replace_text(page, summary_html(analyses, notes=notes, questionnaires=q, sa=sa, figures=figures))
    ph = out / "posthoc.csv"
    frames = [a.posthoc for a in analyses.values() if len(a.posthoc)]
    with replacing(ph) as tmp:
        (pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()).to_csv(tmp, index=False)
    written.update({"markdown": md, "html": page, "posthoc": ph})
    return written


def analyze_subjective(responses: pd.DataFrame) -> tuple[dict[str, ItemAnalysis], dict[str, MetricAnalysis | str]]:
    """Friedman / Wilcoxon of every questionnaire item, and the SA ANOVA of each probe score (a note when it cannot run)."""
    from aerohaptix.study.questionnaires import analyze_questionnaires, analyze_sa

    q = analyze_questionnaires(responses)
    sa: dict[str, MetricAnalysis | str] = {}
    for item in ("sa_haptic", "sa_visual"):
        if (responses["item"] == item).any():
            try:
                sa[item] = analyze_sa(responses, item)
            except ValueError as exc:
                sa[item] = f"not analysed: {exc}"
    return q, sa
