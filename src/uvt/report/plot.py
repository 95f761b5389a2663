"""The figures: suite success vs training step (one panel per suite, a line per method with its 95 % band,
single-seed points hollow) and the page's forest plot of the claims (docs/report.md)."""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd

from uvt.eval.metrics import SUITE_ROW
from uvt.report.table import CI_WILSON


def plot_success(path: Path, summary: pd.DataFrame, labels: dict, perturbation: str, title: str) -> Path | None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    s = summary[(summary["task"] == SUITE_ROW) & (summary["perturbation"] == perturbation)]
    if s.empty:
        return None
    suites, methods = list(dict.fromkeys(s["suite"])), list(dict.fromkeys(summary["method"]))
    fig = Figure(figsize=(7.0, 4.2 * len(suites)), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(suites), 1, squeeze=False)
    for i, suite in enumerate(suites):
        steps = sorted(set(summary.loc[summary["suite"] == suite, "step"]))
        ax, drawn = axes[i][0], False
        for m in methods:
            pts = s[(s["suite"] == suite) & (s["method"] == m)].sort_values("step")
            if pts.empty:
                continue
            x, y, lo, hi = pts["step"], 100 * pts["mean"], 100 * pts["ci_low"], 100 * pts["ci_high"]
            (line,) = ax.plot(x, y, marker="o", label=m)
            ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.15, linewidth=0)
            one = pts["ci"] == CI_WILSON
            if one.any():
                ax.plot(x[one], y[one], linestyle="none", marker="o", markerfacecolor="white",
                        markeredgecolor=line.get_color())
            drawn = True
        if 0 < len(steps) <= 8:
            ax.set_xticks(steps)
        ax.set(title=suite, xlabel="training step", ylabel="success (%)", ylim=(-3, 103))
        ax.grid(alpha=0.3)
        if drawn:
            ax.legend(fontsize="small")
        else:
            ax.text(0.5, 0.5, "no evaluations", ha="center", va="center", transform=ax.transAxes)
    fig.suptitle(title)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path

COLOURS = {"floor": "tab:red", "band": "tab:blue", "ceiling": "tab:green"}


def forest_plot(path: Path, rows: list[tuple]) -> Path | None:
    """Each claim's difference with its whole-seed interval, the paper's beside it, the baseline's regime by
    colour; ``rows``: (label, Difference, regime, paper's difference in points or None), top to bottom."""
    if not rows:
        return None
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    fig = Figure(figsize=(8.5, 0.36 * len(rows) + 1.8), layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.subplots()
    for y, (_label, d, regime, paper) in enumerate(rows):
        c = COLOURS.get(regime, "tab:gray")
        lo, hi = (d.low, d.high) if not math.isnan(d.low) else (d.delta, d.delta)   # one seed: no interval
        ax.plot([100 * lo, 100 * hi], [y, y], color=c, linewidth=2)
        ax.plot(100 * d.delta, y, "o", color=c, markerfacecolor="white" if min(d.seeds) < 3 else c)
        if paper is not None:
            ax.plot(paper, y, "x", color="black")
    ax.axvline(0, color="gray", linewidth=0.8)
    ax.set_yticks(range(len(rows)), [r[0] for r in rows], fontsize="small")
    ax.invert_yaxis()
    ax.set_xlabel("method − baseline, success points (95 % whole-seed interval)")
    ax.grid(axis="x", alpha=0.3)
    ax.legend([Line2D([], [], color=c, marker="o") for c in COLOURS.values()] +
              [Line2D([], [], color="white", marker="o", markeredgecolor="gray"),
               Line2D([], [], color="black", marker="x", linestyle="none")],
              [f"baseline at the {r}" if r != "band" else "baseline in the band" for r in COLOURS] +
              ["< 3 seeds a side", "the paper's difference"], fontsize="small", loc="upper center",
              bbox_to_anchor=(0.5, -0.6 / (0.36 * len(rows) + 1.4)), ncol=3)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    return path
