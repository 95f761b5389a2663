"""Suite success vs training step: one panel per suite with every method on its axis (the comparison a
claim makes is read off one panel), one line per method (the mean over seeds) with its 95 % interval as a
band; single-seed points (Wilson interval) hollow."""

from __future__ import annotations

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
