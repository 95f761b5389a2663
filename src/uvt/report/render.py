"""Rendering: the paper-layout tables (Markdown and wide CSV), tidy CSVs and the success-vs-step plots."""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable
from dataclasses import dataclass, field
from pathlib import Path

from uvt.eval.metrics import NO_PERTURBATION, SUITE_ROW
from uvt.report.runs import NO_LAM
from uvt.report.stats import CI_WILSON, CORE

LABEL_HEADERS = {"target": "target", "lam": "LAM", "head": "head"}
WILSON_MARK = "†"


def pct(x: float) -> str:
    return f"{100 * x:.1f}"


def write_csv(path: Path, columns: Iterable[str], rows: Iterable[dict]) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(columns), extrasaction="ignore")
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if isinstance(v, float) and math.isnan(v) else v) for k, v in r.items()})
    return path


def md_escape(text: str) -> str:
    return str(text).replace("|", "\\|")


def markdown_table(header: list[str], rows: list[list[str]], align: list[str] | None = None) -> str:
    align = align or ["---"] * len(header)
    lines = ["| " + " | ".join(md_escape(h) for h in header) + " |", "| " + " | ".join(align) + " |"]
    lines += ["| " + " | ".join(md_escape(c) for c in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


@dataclass
class WideRow:
    method: str
    label: dict[str, str]
    seeds: list
    cells: dict[tuple[str, int], dict] = field(default_factory=dict)   # (task, step) -> summary row


def wide_rows(index: dict[tuple, dict], methods: list[str], labels: dict[str, dict], perturbation: str,
              suite: str, tasks: list[str], steps: list[int]) -> list[WideRow]:
    """Rows of a paper-layout table: one per method that has any value in it."""
    out = []
    for m in methods:
        cells = {(t, s): index[(m, perturbation, suite, t, s)] for t in tasks for s in steps
                 if (m, perturbation, suite, t, s) in index}
        if not cells:
            continue
        seeds = sorted({sd for c in cells.values() for sd in c["seeds"].split()}, key=_seed_key)
        out.append(WideRow(m, labels[m], seeds, cells))
    return out


def _seed_key(s: str):
    try:
        return (0, int(s))
    except ValueError:
        return (1, s)


def cell_text(c: dict | None, n_row: int) -> str:
    if c is None:
        return "—"
    text = f"{pct(c['mean'])} [{pct(c['ci_low'])}, {pct(c['ci_high'])}]"
    if c["ci"] == CI_WILSON:
        text += WILSON_MARK
    if c["n_seeds"] < n_row:
        text += f" (n={c['n_seeds']})"
    return text


def table_markdown(rows: list[WideRow], extras: list[str], tasks: list[str], steps: list[int],
                   label_cols: tuple[str, ...]) -> str:
    col_name = {SUITE_ROW: "suite"}
    header = [LABEL_HEADERS.get(k, k) for k in label_cols] + extras + ["seeds"]
    header += [(f"{col_name.get(t, t)} @ {s}" if len(tasks) > 1 else f"@ {s} steps") for t in tasks for s in steps]
    body = []
    for r in rows:
        cells = [cell_text(r.cells.get((t, s)), len(r.seeds)) for t in tasks for s in steps]
        body.append([r.label[k] for k in label_cols] + [r.label.get(e, NO_LAM) for e in extras]
                    + [" ".join(r.seeds)] + cells)
    align = ["---"] * (len(label_cols) + len(extras) + 1) + ["---:"] * (len(tasks) * len(steps))
    return markdown_table(header, body, align)


def table_csv_rows(rows: list[WideRow], extras: list[str], tasks: list[str], steps: list[int], table: str,
                   suite: str, perturbation: str) -> tuple[list[str], list[dict]]:
    cols = ["table", "suite", "perturbation", "method", *CORE, *extras, "seeds"]
    for t in tasks:
        for s in steps:
            base = f"{t}@{s}"
            cols += [f"{base} mean", f"{base} ci_low", f"{base} ci_high", f"{base} n_seeds", f"{base} ci"]
    out = []
    for r in rows:
        d = {"table": table, "suite": suite, "perturbation": perturbation, "method": r.method,
             **{k: r.label.get(k, NO_LAM) for k in (*CORE, *extras)}, "seeds": " ".join(r.seeds)}
        for (t, s), c in r.cells.items():
            base = f"{t}@{s}"
            d.update({f"{base} mean": c["mean"], f"{base} ci_low": c["ci_low"], f"{base} ci_high": c["ci_high"],
                      f"{base} n_seeds": c["n_seeds"], f"{base} ci": c["ci"]})
        out.append(d)
    return cols, out


def perturbation_markdown(index: dict[tuple, dict], methods: list[str], labels: dict[str, dict], extras: list[str],
                          suite: str, perturbations: list[str], steps: list[int]) -> str:
    """Suite success by perturbation (columns perturbation x step), one row per method."""
    header = [LABEL_HEADERS[k] for k in CORE] + extras + ["seeds"]
    header += [f"{p} @ {s}" for p in perturbations for s in steps]
    body = []
    for m in methods:
        cells = {(p, s): index.get((m, p, suite, SUITE_ROW, s)) for p in perturbations for s in steps}
        if not any(cells.values()):
            continue
        seeds = sorted({sd for c in cells.values() if c for sd in c["seeds"].split()}, key=_seed_key)
        body.append([labels[m][k] for k in CORE] + [labels[m].get(e, NO_LAM) for e in extras] + [" ".join(seeds)]
                    + [cell_text(cells[(p, s)], len(seeds)) for p in perturbations for s in steps])
    align = ["---"] * (len(CORE) + len(extras) + 1) + ["---:"] * (len(perturbations) * len(steps))
    return markdown_table(header, body, align)


# -- plots ------------------------------------------------------------------------------------------
def plot_success(path: Path, index: dict[tuple, dict], methods: list[str], labels: dict[str, dict],
                 suites: list[str], steps_of: dict[str, list[int]], perturbation: str = NO_PERTURBATION,
                 title: str = "") -> Path | None:
    """Suite success vs training step: one panel per (suite, target), one line per method of that
    target (the mean over seeds) with its 95 % CI band; single-seed points (Wilson CI) hollow."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    targets = list(dict.fromkeys(labels[m]["target"] for m in methods))
    series = {}
    for suite in suites:
        for m in methods:
            pts = [index[(m, perturbation, suite, SUITE_ROW, s)] for s in steps_of[suite]
                   if (m, perturbation, suite, SUITE_ROW, s) in index]
            if pts:
                series[(suite, m)] = pts
    if not series:
        return None
    fig = Figure(figsize=(4.6 * len(targets), 3.6 * len(suites)), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(suites), len(targets), squeeze=False, sharey=True)
    for i, suite in enumerate(suites):
        for j, target in enumerate(targets):
            ax = axes[i][j]
            drawn = False
            for m in methods:
                if labels[m]["target"] != target or (suite, m) not in series:
                    continue
                pts = series[(suite, m)]
                x = [p["step"] for p in pts]
                y = [100 * p["mean"] for p in pts]
                lo = [100 * p["ci_low"] for p in pts]
                hi = [100 * p["ci_high"] for p in pts]
                name = " / ".join(m.split(" / ")[1:]) or m
                if labels[m]["lam"] != NO_LAM:
                    name = f"{labels[m]['lam']} / {name}"
                (line,) = ax.plot(x, y, marker="o", label=name)
                ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.2, linewidth=0)
                ax.errorbar(x, y, yerr=[[a - b for a, b in zip(y, lo)], [b - a for a, b in zip(y, hi)]],
                            fmt="none", ecolor=line.get_color(), capsize=3, linewidth=1)
                single = [(p["step"], 100 * p["mean"]) for p in pts if p["ci"] == CI_WILSON]
                if single:
                    ax.plot(*zip(*single), linestyle="none", marker="o", markerfacecolor="white",
                            markeredgecolor=line.get_color())
                drawn = True
            if 0 < len(steps_of[suite]) <= 8:
                ax.set_xticks(steps_of[suite])
            ax.set_title(f"{target} · {suite}")
            ax.set_xlabel("training step")
            if j == 0:
                ax.set_ylabel("success (%)")
            ax.set_ylim(-3, 103)
            ax.grid(alpha=0.3)
            if drawn:
                ax.legend(fontsize="small")
            else:
                ax.text(0.5, 0.5, "no evaluations", ha="center", va="center", transform=ax.transAxes)
    if title:
        fig.suptitle(title)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    return path
