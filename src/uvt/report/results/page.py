"""The results page: ``python -m uvt.report.results [--spec docs/results.yaml] [--out docs/results.md]``.

The spec lists the page's sections in order (prose and the directories to read; every number comes from
run files), the claims table that opens the page and the power calculation (docs/report.md).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import os
import subprocess
import sys
from pathlib import Path

import uvt.report.power as P
from uvt.core.fileio import write_text_atomic
from uvt.core.machine import describe, machine_info
from uvt.eval.metrics import NO_PERTURBATION, SUITE_ROW
from uvt.report.layout import markdown, short_names
from uvt.report.results.analysis import analysis_section, render_analysis
from uvt.report.results.claims import claims_table
from uvt.report.results.sections import (
    Page,
    ReportSection,
    cell_name,
    kept_dirs,
    render_report,
    render_run,
    report_section,
    text,
)
from uvt.report.results.spec import load_spec, power_entries
from uvt.report.results.times import hms, job_intervals, job_statuses, machine_time, machine_time_line, untimed_done
from uvt.report.runs import ReportError
from uvt.report.stats import LEVEL, N_BOOT

MARGIN_RULE = ("A plain not resolved also says what its interval still rules out at m = {m:g} points (the spec's "
               "`margin`, the smallest difference that matters here): **no gain ≥ m** (the interval ends below +m), "
               "**no loss ≥ m** (it starts above −m), or **within ±m** (both): an underpowered comparison and one "
               "that excludes the paper's size of effect are different answers.")

RULE = (f"A method is compared with its baseline cell by cell (task or suite, perturbation, budget). The verdict "
        f"reads the {100 * LEVEL:.0f} % interval of the difference of their mean success, with seeds as the unit "
        f"and trials pooled within a seed, from a two-level bootstrap ({N_BOOT} draws, seeded by the cell's name): "
        "per task, the seeds are drawn with replacement, independently across tasks (rliable's stratified "
        "bootstrap, Agarwal et al., NeurIPS 2021), then each drawn seed's episodes with replacement. **higher** / "
        "**lower**: the interval lies above / below 0; **not resolved**: it holds 0. With one seed on a side the "
        "seed-to-seed variance is unknown: **not resolved (1 seed)**, whatever the interval (which then holds trial "
        "noise only). P(method > baseline) is rliable's probability of improvement: per task P(X > Y) + ½ P(X = Y) "
        "over all pairs of a seed of each, averaged over the tasks. The per-method intervals in the tables are "
        "Student-t over seeds (one seed: the Wilson interval of its trials, †). Code: uvt/report/stats.py.")


def _git_commit(root: Path) -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True,
                             timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def power_section(pw: dict, s: ReportSection, title: str, page: Page) -> list[str]:
    """Variance components measured on a section's runs, and the design table they give."""
    if s.report is None or s.report.summary.empty:
        return [f"Not computed: {page.link(title)} has no evaluation yet.", ""]
    task, pert = pw.get("task", SUITE_ROW), pw.get("perturbation", NO_PERTURBATION)
    comp = P.measure(s.report, pw.get("budget", "early"), pw.get("suite"), task, pert)
    cost, d, target = P.measure_cost(s.report), float(pw["difference"]), float(pw.get("power", 0.8))
    table = P.design(comp, d, pw.get("seeds", P.SEEDS), pw.get("trials_per_task", P.TRIALS), LEVEL, cost)
    sd = lambda v: f"{100 * v ** 0.5:.1f}"  # noqa: E731
    short = short_names(list(comp.per_task["task"]))
    out = [f"Measured on {page.link(title)} ({cell_name(pert, task, comp.step)}: {comp.conditions} methods, "
            f"{comp.seeds} seeds, {comp.trials} trials per task and seed), each method's own mean removed; the "
            "model and the estimators are in uvt/report/power.py:", "",
            markdown(["task", "share of episodes", "seed-to-seed variance sb_t (sd, points)",
                      "episode variance sw_t (sd, points)"],
                     [[short[r.task], f"{r.share:.2f}", f"{r.between:.4f} ({sd(r.between)})",
                       f"{r.within:.4f} ({sd(r.within)})"]
                      for r in comp.per_task.itertuples()], [False, True, True, True]),
            f"Pooled over the tasks: **σ²_seed = {comp.seed:.4f}** (sd {sd(comp.seed)} points of a seed's success from "
            f"training alone) and **σ²_episode = {comp.episode:.4f}** (sd {sd(comp.episode)} points of one episode). "
            f"With k seeds of m episodes (n a task) a side, the difference of the means varies with Vt = 2 (σ²_seed "
            f"+ σ²_episode / m) / k. The verdict's bootstrap is wider (it redraws the episodes of seeds whose rates "
            f"already hold their episode noise, so it errs on the side of *not resolved*): Vb = 2 ((k − 1) / k "
            f"(σ²_seed + σ²_episode / m) + (n − 1) / n · σ²_episode / m) / k. The table gives ± the expected "
            f"half-width h = z √Vb of its {100 * LEVEL:.0f} % interval and the power Φ((d − h) / √Vt) to call a true "
            f"difference d of {100 * d:.0f} points higher:", ""]
    trials = list(dict.fromkeys(table["trials_per_task"]))
    out.append(markdown(["seeds"] + [f"{t} trials/task ({t * len(comp.per_task)} episodes)" for t in trials],
                        [[str(k)] + [f"±{100 * r.half_width:.1f}, {100 * r.power:.0f} %" for r in
                                     g.sort_values("trials_per_task").itertuples()]
                         for k, g in table.groupby("seeds", sort=True)], [False] + [True] * len(trials)))
    best = P.cheapest(table, target)
    now = table[(table["seeds"] == round(comp.seeds / comp.conditions)) & (table["trials_per_task"] == comp.trials)]
    line = (f"Measured design ({round(comp.seeds / comp.conditions)} seeds × {comp.trials} trials per task): power "
            f"{100 * now['power'].iloc[0]:.0f} %. " if not now.empty else "")
    if best is None:
        line += f"No design of the table reaches {100 * target:.0f} % power."
    else:
        line += (f"**Cheapest design reaching {100 * target:.0f} % power: {int(best.seeds)} seeds × "
                 f"{int(best.trials_per_task)} trials per task ({int(best.episodes)} episodes per seed and budget)** "
                 f"per method: ±{100 * best.half_width:.1f} points, power {100 * best.power:.0f} %")
        line += (f", about {hms(best.cost_s)} of machine time per method (measured on {cost.jobs} timed jobs: "
                 f"{cost.train_s:.0f} s of training per seed, {cost.episode_s:.1f} s per episode, {cost.budgets} "
                 "evaluated budgets per run)." if cost else " (no timed job to cost it: fewest seeds, then episodes).")
    return out + [line, ""]


def build_results(spec_path: str | os.PathLike = "docs/results.yaml", out: str | os.PathLike | None = None,
                  root: str | os.PathLike | None = None, progress: bool = False) -> Path:
    """Write the results page (default ``docs/results.md``, its files under ``docs/results/``)."""
    root = Path(root) if root is not None else Path.cwd()
    spec_path = Path(spec_path) if Path(spec_path).is_absolute() else root / spec_path
    spec = load_spec(spec_path)
    path = Path(out) if out is not None else Path(spec.get("out", "docs/results.md"))
    path = path if path.is_absolute() else root / path
    page = Page(path, root, path.parent / spec.get("files_dir", "results"), margin=spec.get("margin"))
    reports = [s for s in spec["sections"] if s["kind"] == "report"]
    dirs = {s["id"]: kept_dirs(s, root, spec.get("records")) for s in reports}    # every section's runs kept first
    statuses = job_statuses(list(dict.fromkeys(d for ds in dirs.values() for d in ds)))
    others = job_intervals(statuses)           # any job of the page: which ran side by side
    built, titles = {}, {s["id"]: s["title"] for s in spec["sections"]}
    for s in spec["sections"]:
        if s["kind"] == "report":
            built[s["id"]] = report_section(s, dirs[s["id"]], page, others, progress)
        elif s["kind"] == "analysis":
            built[s["id"]] = analysis_section(s, page)
    body = []
    for s in spec["sections"]:
        body += (render_report(built[s["id"]], page) if s["kind"] == "report" else
                 render_analysis(built[s["id"]], page) if s["kind"] == "analysis" else render_run(s, page))
    now = _dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
    commit = _git_commit(root)
    head = [f"# {spec.get('title', 'Results')}", "",
            f"Generated by `python -m uvt.report.results` from [{spec_path.name}]({page.rel(spec_path)}) on {now}"
            + (f" (code at commit `{commit}`)" if commit else "") + "; do not edit by hand: every number below is "
            "read from the runs' files, except the paper's, which the spec quotes with their source. Page made on: "
            + describe(machine_info()) + ".", "", *text(spec)]
    if spec.get("claims"):
        head += ["## Claims", "", "One row per claim of the paper: the paper's number, ours (method − baseline, its "
                 f"{100 * LEVEL:.0f} % interval), the verdict by the rule in [Statistics](#statistics), seeds × "
                 "episodes per seed of each side, and the section it comes from.", "",
                 claims_table(spec["claims"], built, titles, page, spec_path)]
    head += [machine_time_line(machine_time(others), untimed_done(statuses)), "", "## Statistics", "",
             RULE + ("" if page.margin is None else " " + MARGIN_RULE.format(m=100 * page.margin)), ""]
    if powers := power_entries(spec):
        head += ["### How many seeds and episodes (power before compute)", ""]
        for pw in powers:
            head += power_section(pw, built[pw["section"]], titles[pw["section"]], page)
        head += ["`uvt.report.power.design(uvt.report.power.measure([dirs]), difference=0.15)` sizes a sweep from "
                 "other runs.", ""]
    page.path.parent.mkdir(parents=True, exist_ok=True)
    write_text_atomic(page.path, "\n".join(head + body).rstrip() + "\n")
    return page.path


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m uvt.report.results",
                                description="Write the results page (docs/results.md) from its spec "
                                            "(docs/results.yaml): the claims table, the statistics and power "
                                            "calculation, the sweeps' reports, the default run and the analyses.")
    p.add_argument("--spec", default="docs/results.yaml", help="the page's sections (default: docs/results.yaml)")
    p.add_argument("--out", default=None, help="the page (default: the spec's 'out', else docs/results.md)")
    p.add_argument("--root", default=None, help="the directory the spec's paths are relative to (default: cwd)")
    args = p.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        page = build_results(args.spec, args.out, args.root, progress=sys.stderr.isatty())
    except ReportError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"wrote {page}")
    return 0
