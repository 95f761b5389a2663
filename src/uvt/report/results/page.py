"""The results page: ``python -m uvt.report.results [--spec docs/results.yaml] [--out docs/results.md]``
(docs/report.md, "The results page")."""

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
from uvt.report.plot import forest_plot
from uvt.report.render import render, table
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
    wrap_page,
)
from uvt.report.results.spec import load_spec
from uvt.report.results.times import job_intervals, job_statuses, machine_time, machine_time_line, untimed_done
from uvt.report.runs import ReportError
from uvt.report.stats import LEVEL, MIN_SEEDS, N_BOOT


def _git_commit(root: Path) -> str | None:
    try:
        out = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True, text=True,
                             timeout=10)
    except (OSError, subprocess.SubprocessError):
        return None
    return out.stdout.strip() or None


def design_table(t) -> str:
    trials = list(dict.fromkeys(t["trials_per_task"]))
    return table(["seeds"] + [f"{n} trials/task" for n in trials],
                 [[str(k)] + [f"±{100 * r.half_width:.1f}, {100 * r.power:.0f} %" for r in
                              g.sort_values("trials_per_task").itertuples()]
                  for k, g in t.groupby("seeds", sort=True)], [False] + [True] * len(trials))


def power_section(pw: dict, s: ReportSection, title: str, page: Page) -> dict:
    """What templates/power.md.j2 shows of one power calculation (``comp`` None: nothing to measure)."""
    out = {"spec": pw, "ref": page.ref(pw["section"], title), "comp": None}
    if s.report is None or s.report.summary.empty:
        return out
    comp = P.measure(s.report, pw["budget"], pw["suite"], pw["task"], pw["perturbation"])
    seeds, trials, cost = pw["seeds"] or P.SEEDS, pw["trials_per_task"] or P.TRIALS, P.measure_cost(s.report)
    t = P.design(comp, pw["difference"], seeds, trials, LEVEL, cost)
    k_now = round(comp.seeds / comp.conditions)
    now = t[(t["seeds"] == k_now) & (t["trials_per_task"] == comp.trials)]
    at = P.at_baseline(comp, pw["baseline"], pw["seed_sd"]) if pw["baseline"] else None
    at_tables = [(d, dt, P.cheapest(dt, pw["power"])) for d in pw["differences"] or [pw["difference"]]
                 for dt in [P.design(at, float(d), seeds, trials, LEVEL)]] if at else []
    return {**out, "comp": comp, "cell": cell_name(pw["perturbation"], pw["task"], comp.step), "table": t,
            "cost": cost, "k_now": k_now, "now": None if now.empty else now["power"].iloc[0],
            "best": P.cheapest(t, pw["power"]), "at": at, "at_tables": at_tables}


def build_results(spec_path: str | os.PathLike = "docs/results.yaml", out: str | os.PathLike | None = None,
                  root: str | os.PathLike | None = None, progress: bool = False) -> Path:
    """Write the results page (default ``docs/results.md``, its files under ``docs/results/``)."""
    root = Path(root) if root is not None else Path.cwd()
    spec_path = Path(spec_path) if Path(spec_path).is_absolute() else root / spec_path
    spec = load_spec(spec_path)
    canonical = root / spec["out"]
    path = Path(out) if out is not None else canonical
    path = path if path.is_absolute() else root / path
    page = Page(path, root, path.parent / spec["files_dir"], margin=spec["margin"], tasks_note=spec["eval_tasks_note"],
                kept=canonical.parent / spec["files_dir"])
    reports = [s for s in spec["sections"] if s["kind"] == "report"]
    dirs = {s["id"]: kept_dirs(s, root, spec["records"]) for s in reports}    # every section's runs kept first
    statuses = job_statuses(list(dict.fromkeys(d for ds in dirs.values() for d in ds)))
    others = job_intervals(statuses)           # any job of the page: which ran side by side
    built, titles = {}, {s["id"]: s["title"] for s in spec["sections"]}
    page.ids = {t: i for i, t in titles.items()}
    for s in spec["sections"]:
        if s["kind"] == "report":
            built[s["id"]] = report_section(s, dirs[s["id"]], page, others, progress)
        elif s["kind"] == "analysis":
            built[s["id"]] = analysis_section(s, page)
    body = []       # rendered before the head: the short links are listed in the order the page first uses them
    for s in spec["sections"]:
        body += (render_report(built[s["id"]], page) if s["kind"] == "report" else
                 render_analysis(built[s["id"]], page) if s["kind"] == "analysis" else render_run(s, page))
    claims = "\n".join(claims_table(spec["claims"], built, titles, page, spec_path)) if spec["claims"] else ""
    png = forest_plot(page.files / "claims_forest.png", page.forest) if spec["claims"] else None
    powers = [power_section(pw, built[pw["section"]], titles[pw["section"]], page) for pw in spec["power"]]
    head = render("page.md.j2", spec=spec, spec_name=spec_path.name, spec_rel=page.rel(spec_path),
                  now=_dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z"), commit=_git_commit(root),
                  machine=describe(machine_info()), level=LEVEL, n_boot=N_BOOT, min_seeds=MIN_SEEDS,
                  claims=claims, forest=png and page.rel(png), powers=powers, design_table=design_table,
                  sd=lambda v: f"{100 * v ** 0.5:.1f}",
                  machine_time=machine_time_line(machine_time(others), untimed_done(statuses)))
    page.path.parent.mkdir(parents=True, exist_ok=True)
    lines = wrap_page((head.rstrip("\n") + "\n\n" + "\n".join(body)).split("\n")) + ["", *page.definitions()]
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
