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
from uvt.report.layout import markdown
from uvt.report.results.analysis import analysis_section, render_analysis
from uvt.report.results.claims import claims_table
from uvt.report.results.forest import forest_plot
from uvt.report.results.sections import (
    Page,
    ReportSection,
    cell_name,
    kept_dirs,
    render_report,
    render_run,
    report_section,
    text,
    wrap_page,
)
from uvt.report.results.spec import load_spec, power_entries
from uvt.report.results.times import hms, job_intervals, job_statuses, machine_time, machine_time_line, untimed_done
from uvt.report.runs import ReportError
from uvt.report.stats import LEVEL, MIN_SEEDS, N_BOOT

MARGIN_RULE = ("A plain not resolved says what its interval rules out at m = {m:g} points (the spec's `margin`): "
               "**no gain ≥ m** (it ends below +m), **no loss ≥ m** (it starts above −m), or **within ±m**.")

RULE = ("Each comparison uses the runs of its section's declared design (`design:` in the spec); runs beyond it "
        "are exploratory. This page's designs were written after their runs, from their launch commands; a new "
        "section declares its design before its first run. A seed (one policy on every task) is the unit: each of "
        f"{N_BOOT} bootstrap draws, seeded by the cell's name, takes one set of seed indices for all tasks of a "
        "side, then redraws each drawn seed's episodes per task; the spread is widened to the t quantile (Welch's "
        "df) and by √(n / (n − 1)) a side (Hesterberg's expanded percentile interval). Welch's t-interval over the "
        f"seeds' suite means is shown beside it. **higher** / **lower**: the whole-seed {100 * LEVEL:.0f} % "
        f"interval excludes 0 with at least {MIN_SEEDS} seeds a side; else **not resolved (n vs m seeds)**. The "
        "paired difference by (task, init state) does not decide (no seed variance). Run-level measures (jerk): "
        "an exact permutation test over runs. Per-method intervals: Student-t over seeds (†: one seed, Wilson). "
        "Details and the coverage test: docs/report.md.")


def _git_commit(root: Path) -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True,
                             timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def _design_table(table) -> str:
    trials = list(dict.fromkeys(table["trials_per_task"]))
    return markdown(["seeds"] + [f"{t} trials/task" for t in trials],
                    [[str(k)] + [f"±{100 * r.half_width:.1f}, {100 * r.power:.0f} %" for r in
                                 g.sort_values("trials_per_task").itertuples()]
                     for k, g in table.groupby("seeds", sort=True)], [False] + [True] * len(trials))


def power_section(pw: dict, s: ReportSection, title: str, page: Page) -> list[str]:
    """Variance components measured on a section's runs, the design table they give, and (with
    ``baseline``) the table for a design at a baseline in that range."""
    if s.report is None or s.report.summary.empty:
        return [f"Not computed: {page.ref(pw['section'], title)} has no evaluation yet.", ""]
    task, pert = pw.get("task", SUITE_ROW), pw.get("perturbation", NO_PERTURBATION)
    comp = P.measure(s.report, pw.get("budget", "early"), pw.get("suite"), task, pert)
    cost, d, target = P.measure_cost(s.report), float(pw["difference"]), float(pw.get("power", 0.8))
    seeds, trials = pw.get("seeds", P.SEEDS), pw.get("trials_per_task", P.TRIALS)
    table = P.design(comp, d, seeds, trials, LEVEL, cost)
    sd = lambda v: f"{100 * v ** 0.5:.1f}"  # noqa: E731
    out = [f"Measured on {page.ref(pw['section'], title)} ({cell_name(pert, task, comp.step)}: "
           f"{comp.conditions} methods, {comp.seeds} seeds, {comp.trials} trials per task), each method's mean "
           f"removed: **σ_seed = {sd(comp.seed)} points** (of a seed's suite rate, less episode noise) and "
           f"**σ_episode = {sd(comp.episode)} points**. Per design, k seeds a side: the expected half-width of the "
           f"verdict's interval (t quantile) and the power to call a true difference of {100 * d:.0f} points higher ("
           "uvt/report/power.py)" + (": the table for a baseline in the band follows." if pw.get("baseline") else ":"),
           "", *([] if pw.get("baseline") else [_design_table(table)])]
    best = P.cheapest(table, target)
    k_now = round(comp.seeds / comp.conditions)
    now = table[(table["seeds"] == k_now) & (table["trials_per_task"] == comp.trials)]
    line = (f"Measured design ({k_now} seeds × {comp.trials} trials per task): power "
            f"{100 * now['power'].iloc[0]:.0f} %. " if not now.empty else "")
    if best is None:
        line += f"No design of the table reaches {100 * target:.0f} % power."
    else:
        line += (f"**Cheapest design reaching {100 * target:.0f} % power: {int(best.seeds)} seeds × "
                 f"{int(best.trials_per_task)} trials per task** per method (±{100 * best.half_width:.1f} points)")
        line += (f", about {hms(best.cost_s)} of machine time per method (measured on {cost.jobs} timed jobs)."
                 if cost else ".")
    out += [line, ""]
    if pw.get("baseline"):
        rates, assumed = pw["baseline"], pw.get("seed_sd")
        at = P.at_baseline(comp, rates, assumed)
        which = (f"σ_seed = {sd(at.seed)} points assumed (the spec's `seed_sd`)" if assumed is not None else
                 f"σ_seed = {sd(at.seed)} points as measured above")
        out += [f"**The design for a baseline of {100 * min(rates):.0f}–{100 * max(rates):.0f} %**: σ_episode = "
                f"{sd(at.episode)} points (p (1 − p) at its worst there), {which}, {len(comp.per_task)} tasks:", ""]
        for diff in pw.get("differences", [d]):
            t = P.design(at, float(diff), seeds, trials, LEVEL)
            b2 = P.cheapest(t, target)
            out += [f"To resolve {100 * float(diff):.0f} points:", "", _design_table(t),
                    (f"Fewest seeds, then trials, reaching {100 * target:.0f} % power: {int(b2.seeds)} seeds × "
                     f"{int(b2.trials_per_task)} trials per task." if b2 is not None else
                     f"No design of the table reaches {100 * target:.0f} % power."), ""]
    return out


def build_results(spec_path: str | os.PathLike = "docs/results.yaml", out: str | os.PathLike | None = None,
                  root: str | os.PathLike | None = None, progress: bool = False) -> Path:
    """Write the results page (default ``docs/results.md``, its files under ``docs/results/``)."""
    root = Path(root) if root is not None else Path.cwd()
    spec_path = Path(spec_path) if Path(spec_path).is_absolute() else root / spec_path
    spec = load_spec(spec_path)
    canonical = root / spec.get("out", "docs/results.md")
    path = Path(out) if out is not None else canonical
    path = path if path.is_absolute() else root / path
    files = spec.get("files_dir", "results")
    page = Page(path, root, path.parent / files, margin=spec.get("margin"),
                tasks_note=str(spec.get("eval_tasks_note") or ""), kept=canonical.parent / files)
    reports = [s for s in spec["sections"] if s["kind"] == "report"]
    dirs = {s["id"]: kept_dirs(s, root, spec.get("records")) for s in reports}    # every section's runs kept first
    statuses = job_statuses(list(dict.fromkeys(d for ds in dirs.values() for d in ds)))
    others = job_intervals(statuses)           # any job of the page: which ran side by side
    built, titles = {}, {s["id"]: s["title"] for s in spec["sections"]}
    page.ids = {t: i for i, t in titles.items()}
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
            + (f" (code at commit `{commit}`)" if commit else "") + "; do not edit: every number is read from the "
            "runs' files but the paper's, which the spec quotes. Made on: " + describe(machine_info()) + ".", "",
            *text(spec)]
    if spec.get("claims"):
        head += ["## Claims", "", "Per claim of the paper: its number; ours (method − baseline in points, the "
                 f"{100 * LEVEL:.0f} % whole-seed interval, both means; Welch's t-interval beside it) on the runs "
                 "of the section's declared design; the verdict ([Statistics](#statistics)); the baseline's success "
                 "and regime; the cell; seeds × episodes per seed a side; the section (`libero_*`: LIBERO's scenes, "
                 "the others robosuite tasks).", "",
                 *claims_table(spec["claims"], built, titles, page, spec_path)]
        png = forest_plot(page.files / "claims_forest.png", page.forest)
        if png:       # the page opens with it: each claim's difference, its interval, the paper's, the regime
            head[head.index("## Claims") + 2:head.index("## Claims") + 2] = [f"![claims]({page.rel(png)})", ""]
    head += [machine_time_line(machine_time(others), untimed_done(statuses)), "", "## Statistics", "",
             RULE + ("" if page.margin is None else " " + MARGIN_RULE.format(m=100 * page.margin)), ""]
    if powers := power_entries(spec):
        head += ["### How many seeds and episodes (power before compute)", ""]
        for pw in powers:
            head += power_section(pw, built[pw["section"]], titles[pw["section"]], page)
        head += ["`uvt.report.power.design(uvt.report.power.measure([dirs]), difference=0.15)` sizes a sweep from "
                 "other runs.", ""]
    page.path.parent.mkdir(parents=True, exist_ok=True)
    lines = wrap_page("\n".join(head + body).split("\n")) + ["", *page.definitions()]   # the short links' targets
    write_text_atomic(page.path, "\n".join(lines).rstrip() + "\n")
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
