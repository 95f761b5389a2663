"""The forest plot that opens the page: each claim's difference with its whole-seed interval, the paper's
difference beside it, the baseline's regime by colour."""

from __future__ import annotations

import math
from pathlib import Path

COLOURS = {"floor": "tab:red", "band": "tab:blue", "ceiling": "tab:green"}


def forest_plot(path: Path, rows: list[tuple]) -> Path | None:
    """``rows``: (label, Difference, regime, paper's difference in points or None), top to bottom."""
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
