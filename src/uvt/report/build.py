"""``build_report``: read the runs, aggregate, and write report.md, the CSVs and the plots."""

from __future__ import annotations

import datetime as _dt
import os
from dataclasses import dataclass, field
from pathlib import Path

from uvt.eval.metrics import NO_PERTURBATION, SUITE_ROW
from uvt.report import render as R
from uvt.report.runs import DEFAULT_IGNORE, Issue, ReportError, Run, discover, load_run, missing_grid_points
from uvt.report.stats import (CORE, PERTURBED_ALL, assign_methods, method_sort_key, order_summary, run_rows,
                              summarize)

RUN_COLUMNS = ("run_dir", "state", "method", *CORE)
LONG_COLUMNS_HEAD = ("method", *CORE)
LONG_COLUMNS_TAIL = ("seed", "step", "perturbation", "suite", "task", "n_trials", "full", "half", "success", "ci_low",
                     "ci_high", "run_dir")
SUMMARY_TAIL = ("perturbation", "suite", "task", "step", "n_seeds", "seeds", "mean", "std", "ci_low", "ci_high", "ci",
                "n_trials", "per_seed")


@dataclass
class Report:
    out: Path
    files: dict[str, Path]
    runs: list[Run]
    issues: list[Issue]
    summary: list[dict]
    rows: list[dict]
    extras: list[str]
    methods: list[str]
    labels: dict[str, dict] = field(default_factory=dict)
    # the Markdown tables of report.md, for pages that embed them (uvt.report.results):
    # "III": [(suite, md)], "I": [(suite, perturbation, md)], "perturbation": [(suite, md)]
    tables: dict[str, list[tuple]] = field(default_factory=dict)
    steps: dict[str, list[int]] = field(default_factory=dict)          # suite -> evaluated steps


def _rel(p: Path | str, base: Path) -> str:
    p = Path(p)
    try:
        rel = os.path.relpath(p, base)
    except ValueError:
        return str(p)
    return str(p) if rel.startswith("..") else ("." if rel == "." else rel)


def build_report(dirs: list[str | Path], out: str | Path | None = None, ignore: tuple[str, ...] = (),
                 finished_only: bool = False, command: str | None = None, progress: bool = False) -> Report:
    """Read every run in and below ``dirs`` and write ``<out>/report.md``, the CSVs and the PNGs
    (``out`` defaults to ``<first dir>/report``). Raises ReportError when a directory holds no run."""
    if not dirs:
        raise ReportError("no directories given: pass run directories or sweep roots (outputs/sweeps/<name>)")
    dirs = [Path(d) for d in dirs]
    out = Path(out) if out is not None else dirs[0] / "report"
    run_dirs, sweep_roots = discover(dirs)
    runs = _load_all(run_dirs, progress)
    extras = assign_methods(runs, DEFAULT_IGNORE + tuple(ignore))

    issues: list[Issue] = [i for r in runs for i in r.issues]
    used = [r for r in runs if r.method]
    if finished_only:
        left = [r for r in used if r.state != "done" or r.metrics is None]
        issues += [Issue(str(r.path), "left out: not finished (--finished-only)", "state") for r in left]
        used = [r for r in used if r not in left]
    rows, dups = run_rows(used)
    issues += dups
    grid_sizes = {}
    for root in sweep_roots:
        grid_issues, n = missing_grid_points(root, runs)
        issues += grid_issues
        grid_sizes[root] = n

    labels = {r.method: r.label for r in used}
    methods = sorted(labels, key=lambda m: method_sort_key(labels[m], extras))
    summary = order_summary(summarize(rows, extras), labels, extras)
    tables: dict[str, list[tuple]] = {}
    files = _write(out, dirs, runs, used, rows, summary, issues, extras, methods, labels, grid_sizes, command, tables)
    steps = _suite_layout(rows, used)[2]
    return Report(out, files, runs, issues, summary, rows, extras, methods, labels, tables, steps)


def _load_all(run_dirs: list[Path], progress: bool) -> list[Run]:
    if not progress:
        return [load_run(p) for p in run_dirs]
    from rich.progress import track

    return [load_run(p) for p in track(run_dirs, description=f"reading {len(run_dirs)} run(s)", transient=True)]


def _suite_layout(rows: list[dict], used: list[Run]) -> tuple[list[str], dict[str, list[str]], dict[str, list[int]],
                                                            dict[str, list[str]]]:
    """Suites, and per suite its task columns (eval.tasks order, else the results' order, then the
    pooled suite row), evaluated steps and perturbations (none first, pooled last)."""
    suites = list(dict.fromkeys(r["suite"] for r in rows))
    tasks, steps, perts = {}, {}, {}
    cfg_tasks = {}
    for run in used:
        for rs in run.evals.values():
            for r in rs:
                cfg_tasks.setdefault(r["suite"], run.eval_tasks())
    for s in suites:
        seen = list(dict.fromkeys(r["task"] for r in rows if r["suite"] == s and r["task"] != SUITE_ROW))
        order = [t for t in (cfg_tasks.get(s) or []) if t in seen]
        tasks[s] = order + [t for t in seen if t not in order] + [SUITE_ROW]
        steps[s] = sorted({r["step"] for r in rows if r["suite"] == s})
        ps = list(dict.fromkeys(r["perturbation"] for r in rows if r["suite"] == s))
        middle = [p for p in ps if p not in (NO_PERTURBATION, PERTURBED_ALL)]
        perts[s] = ([NO_PERTURBATION] if NO_PERTURBATION in ps else []) + middle + \
            ([PERTURBED_ALL] if PERTURBED_ALL in ps else [])
    return suites, tasks, steps, perts


def _write(out: Path, dirs: list[Path], runs: list[Run], used: list[Run], rows: list[dict], summary: list[dict],
           issues: list[Issue], extras: list[str], methods: list[str], labels: dict[str, dict],
           grid_sizes: dict[Path, int], command: str | None, tables: dict[str, list[tuple]]) -> dict[str, Path]:
    out.mkdir(parents=True, exist_ok=True)
    base = Path(os.path.commonpath([str(d.resolve()) for d in dirs]))
    index = {(r["method"], r["perturbation"], r["suite"], r["task"], r["step"]): r for r in summary}
    suites, tasks, steps, perts = _suite_layout(rows, used)
    files: dict[str, Path] = {}

    # -- CSVs ----------------------------------------------------------------------------------------
    run_rows_csv = []
    for r in runs:
        run_rows_csv.append({"run_dir": str(r.path), "state": r.state, "method": r.method,
                             **{k: r.label.get(k, "") for k in (*CORE, *extras)}, "seed": r.seed,
                             "expected_steps": " ".join(map(str, r.expected_steps())) if r.config else "",
                             "evaluated_steps": " ".join(map(str, sorted(r.evals))),
                             "issues": "; ".join(i.why for i in r.issues)})
    files["runs"] = R.write_csv(out / "runs.csv", [*RUN_COLUMNS, *extras, "seed", "expected_steps",
                                                   "evaluated_steps", "issues"], run_rows_csv)
    files["success_by_run"] = R.write_csv(out / "success_by_run.csv",
                                          [*LONG_COLUMNS_HEAD, *extras, *LONG_COLUMNS_TAIL], rows)
    files["success_summary"] = R.write_csv(out / "success_summary.csv",
                                           ["method", *CORE, *extras, *SUMMARY_TAIL], summary)
    files["missing"] = R.write_csv(out / "missing.csv", ["where", "kind", "why"],
                                   [{"where": i.where, "kind": i.kind, "why": i.why} for i in issues])

    t3_cols, t3_rows, t1_cols, t1_rows = [], [], [], []
    md_t3, md_t1 = [], []
    for s in suites:
        t3 = R.wide_rows(index, methods, labels, NO_PERTURBATION, s, [SUITE_ROW], steps[s])
        if t3:
            md_t3.append((s, R.table_markdown(t3, extras, [SUITE_ROW], steps[s], ("target", "lam", "head"))))
            cols, rs = R.table_csv_rows(t3, extras, [SUITE_ROW], steps[s], "III", s, NO_PERTURBATION)
            t3_cols += [c for c in cols if c not in t3_cols]
            t3_rows += rs
        for p in (NO_PERTURBATION, PERTURBED_ALL):
            if p not in perts[s]:
                continue
            t1 = R.wide_rows(index, methods, labels, p, s, tasks[s], steps[s])
            if t1:
                md_t1.append((s, p, R.table_markdown(t1, extras, tasks[s], steps[s], ("head", "target", "lam"))))
                cols, rs = R.table_csv_rows(t1, extras, tasks[s], steps[s], "I", s, p)
                t1_cols += [c for c in cols if c not in t1_cols]
                t1_rows += rs
    tables["III"], tables["I"] = md_t3, md_t1
    tables["perturbation"] = [(s, R.perturbation_markdown(index, methods, labels, extras, s, perts[s], steps[s]))
                              for s in suites if any(p != NO_PERTURBATION for p in perts[s])]
    files["table_III"] = R.write_csv(out / "table_III.csv", t3_cols or ["table"], t3_rows)
    files["table_I"] = R.write_csv(out / "table_I.csv", t1_cols or ["table"], t1_rows)

    # -- plots ---------------------------------------------------------------------------------------
    png = R.plot_success(out / "success_vs_step.png", index, methods, labels, suites, steps, NO_PERTURBATION,
                         "suite success vs training step (unperturbed; mean and 95 % CI over seeds)")
    if png:
        files["plot"] = png
    if any(PERTURBED_ALL in perts[s] for s in suites):
        png_p = R.plot_success(out / "success_vs_step_perturbed.png", index, methods, labels, suites, steps,
                               PERTURBED_ALL, "suite success vs training step (all perturbations pooled)")
        if png_p:
            files["plot_perturbed"] = png_p

    # -- report.md -----------------------------------------------------------------------------------
    md = _markdown(out, base, dirs, runs, used, issues, extras, methods, labels, suites, tasks, steps, perts, index,
                   md_t3, md_t1, files, grid_sizes, command)
    files["report"] = out / "report.md"
    files["report"].write_text(md)
    return files


def _markdown(out, base, dirs, runs, used, issues, extras, methods, labels, suites, tasks, steps, perts, index,
              md_t3, md_t1, files, grid_sizes, command) -> str:
    now = _dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
    states = {}
    for r in runs:
        states[r.state] = states.get(r.state, 0) + 1
    L = ["# uvt report", ""]
    L.append(f"Made by `{command}` on {now}." if command else f"Made on {now}.")
    L.append(f"Read {len(runs)} run director{'y' if len(runs) == 1 else 'ies'} "
             f"({', '.join(f'{n} {s}' for s, n in sorted(states.items()))}) under `{_rel(base, Path.cwd())}` "
             f"(paths below are relative to it); {len(used)} with a policy evaluation config, "
             f"{len(methods)} method(s).")
    for root, n in grid_sizes.items():
        grid = (f"{n} grid point(s) in its multirun.yaml." if n is not None
                else "its multirun.yaml grid was not expanded (see Missing / unfinished).")
        L.append(f"Sweep `{_rel(root, base)}`: {grid}")
    L += ["", "Cells: success in % = (#full + 0.5 · #half) / #trials per run, then **mean [95 % CI] over seeds**: "
          f"Student-t over the seeds' success rates (clipped to [0, 100]); `{R.WILSON_MARK}` = a single seed, "
          "whose CI is the run's Wilson interval over its trials; `(n=k)` = only k of the row's seeds have this "
          "cell. `—` = not evaluated. Columns `@ N` are the training steps at which the runs were evaluated. "
          "See docs/report.md.", ""]

    L += ["## Methods", ""]
    if methods:
        header = ["method", *[R.LABEL_HEADERS[k] for k in ("target", "lam", "head")], *extras, "seeds", "runs"]
        body = []
        for m in methods:
            rs = [r for r in used if r.method == m]
            seeds = sorted({str(r.seed) for r in rs}, key=R._seed_key)
            body.append([m, *[labels[m][k] for k in ("target", "lam", "head")],
                         *[labels[m].get(e, "-") for e in extras], " ".join(seeds), str(len(rs))])
        L.append(R.markdown_table(header, body))
        if extras:
            L.append(f"Keys that vary across these runs and so split methods: {', '.join(f'`{e}`' for e in extras)}.\n")
    else:
        L.append("No run with a policy evaluation config.\n")

    if not index:
        L += ["## Results", "", "No evaluation results yet (no `eval/results_<step>.csv` in any run); see "
              "Missing / unfinished below.", ""]
    for s, table in md_t3:
        L += [f"## Table III layout: suite success by target variant — suite `{s}`", "",
              "Rows: target variant (action baseline, two-head with each LAM, UVT) and head; columns: the suite's "
              "success at each evaluated budget (training step).", "", table]
    for s, p, table in md_t1:
        if p == NO_PERTURBATION:
            L += [f"## Table I layout: per task and suite average — suite `{s}`", "",
                  "Rows: head × target (× LAM and varying keys); columns: each task's success and the suite "
                  "average (all its episodes pooled) at each evaluated budget.", "", table]
        else:
            names = [x for x in perts[s] if x not in (NO_PERTURBATION, PERTURBED_ALL)]
            L += [f"### Perturbed evaluation (LIBERO-Plus-like block) — suite `{s}`", "",
                  f"The same layout over every perturbed episode, the perturbations {', '.join(names)} pooled per "
                  "run (equal trials: the mean over perturbations).", "", table]
    for s in suites:
        ps = [p for p in perts[s] if p != NO_PERTURBATION]
        if ps:
            L += [f"### Suite success by perturbation — suite `{s}`", "",
                  R.perturbation_markdown(index, methods, labels, extras, s, perts[s], steps[s])]

    if "plot" in files or "plot_perturbed" in files:
        L += ["## Success vs training step", ""]
        if "plot" in files:
            L += ["Suite success (unperturbed), one panel per target, mean over seeds with the 95 % CI band "
                  "(hollow points: one seed, Wilson CI).", "", f"![success vs step]({files['plot'].name})", ""]
        if "plot_perturbed" in files:
            L += ["All perturbations pooled:", "", f"![success vs step, perturbed]({files['plot_perturbed'].name})", ""]

    L += ["## Runs", ""]
    body = []
    for r in runs:
        body.append([_rel(r.path, base), r.method or "—", "—" if r.seed is None else str(r.seed), r.state,
                     " ".join(map(str, sorted(r.evals))) or "—"])
    L.append(R.markdown_table(["run dir", "method", "seed", "state", "evaluated steps"], body))

    L += ["## Missing / unfinished", ""]
    if issues:
        L.append(R.markdown_table(["where", "why"], [[_rel(i.where, base), i.why] for i in issues]))
    else:
        L.append("Nothing: every run finished and was evaluated at every budget its config asks for"
                 + (", and every grid point has a job directory." if grid_sizes else ".") + "\n")

    L += ["## Files", ""]
    desc = {"success_by_run": "tidy: one row per run × step × perturbation × suite × task (task `(suite)` = the "
                              "suite pooled), counts, success and the run's Wilson CI",
            "success_summary": "aggregated over seeds: mean, std, CI (and which kind), seeds, per-seed values",
            "table_III": "Table III layout, wide", "table_I": "Table I layout (and its perturbed block), wide",
            "runs": "every run dir: state, method, seed, expected and evaluated steps, issues",
            "missing": "the Missing / unfinished list", "plot": "success vs step",
            "plot_perturbed": "success vs step, perturbations pooled"}
    for k, p in files.items():
        L.append(f"* [`{p.name}`]({p.name}): {desc.get(k, '')}")
    L.append("")
    return "\n".join(L)
