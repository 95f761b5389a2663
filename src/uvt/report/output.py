"""``build_report``: :func:`uvt.report.build.collect`, then write its files: report.md, the CSVs, the plots."""

from __future__ import annotations

import datetime as _dt
import os
from pathlib import Path

import pandas as pd

import uvt.report.layout as L
from uvt.eval.metrics import NO_PERTURBATION, format_reasons
from uvt.report.build import Report, collect, relpath
from uvt.report.layout import HEADERS, WILSON_MARK, markdown
from uvt.report.methods import CORE, seed_key
from uvt.report.plot import plot_success
from uvt.report.table import PERTURBED_ALL


def build_report(dirs: list[str | Path], out: str | Path | None = None, ignore: tuple[str, ...] = (),
                 finished_only: bool = False, command: str | None = None, progress: bool = False,
                 root: str | Path | None = None) -> Report:
    """:func:`collect`, then write ``<out>/report.md``, the CSVs and the PNGs (``out`` defaults to
    ``<first dir>/report``; paths in the CSVs are relative to ``root``, default the working directory)."""
    rep = collect(dirs, ignore, finished_only, progress, root)
    rep.command, rep.out = command, Path(out) if out is not None else rep.dirs[0] / "report"
    rep.out.mkdir(parents=True, exist_ok=True)
    _write_csvs(rep)
    for key, pert, title in (("plot", NO_PERTURBATION, "suite success vs training step (unperturbed; mean and "
                                                       "95 % CI over seeds)"),
                             ("plot_perturbed", PERTURBED_ALL, "suite success vs training step (all perturbations "
                                                               "pooled)")):
        png = plot_success(rep.out / f"success_vs_step{'_perturbed' if pert != NO_PERTURBATION else ''}.png",
                           rep.summary, rep.labels, pert, title)
        if png:
            rep.files[key] = png
    rep.files["report"] = rep.out / "report.md"
    rep.files["report"].write_text(report_markdown(rep))
    return rep


def _csv(rep: Report, name: str, df: pd.DataFrame | list[dict], columns: list[str] | None = None) -> None:
    df = pd.DataFrame(df) if not isinstance(df, pd.DataFrame) else df
    columns = columns or list(df.columns) or ["table"]
    rep.files[name] = rep.out / f"{name}.csv"
    df.reindex(columns=columns).to_csv(rep.files[name], index=False, lineterminator="\r\n")   # as csv.writer


def _write_csvs(rep: Report) -> None:
    labels = [*CORE, *rep.extras]
    _csv(rep, "runs", [{"run_dir": rep.rel(r.path), "state": r.state, "method": r.method,
                        **{k: r.label.get(k, "") for k in labels}, "seed": r.seed,
                        "expected_steps": " ".join(map(str, r.expected_steps())) if r.config else "",
                        "evaluated_steps": " ".join(map(str, sorted(r.evals))),
                        "issues": "; ".join(i.why for i in r.issues)} for r in rep.runs],
         ["run_dir", "state", "method", *labels, "seed", "expected_steps", "evaluated_steps", "issues"])
    rows = rep.rows.assign(run_dir=[rep.rel(r.path) for r in rep.rows["run"]],
                           reasons=rep.rows["reasons"].map(format_reasons)).drop(columns="run")
    rows["seed"] = rows["seed"].astype("Int64")
    _csv(rep, "success_by_run", rows)
    summ = rep.summary.assign(seeds=[" ".join(map(str, s)) for s in rep.summary["seeds"]],
                              per_seed=[" ".join(f"{v:.6g}" for v in p) for p in rep.summary["per_seed"]])
    _csv(rep, "success_summary", summ)
    _csv(rep, "missing", [{"where": rep.rel(i.where), "kind": i.kind, "why": i.why} for i in rep.issues],
         ["where", "kind", "why"])
    _csv(rep, "outcomes", rep.outcomes)
    for kind in ("III", "I"):
        _csv(rep, f"table_{kind}", [r for t in rep.tables(kind)
                                    for r in L.table_csv(t.rows, rep.labels, rep.extras, t.columns, kind, t.suite,
                                                         t.perturbation)])


FILES = {"success_by_run": "tidy: one row per run × step × perturbation × suite × task (task `(suite)` = the "
                           "suite pooled), counts, success and the run's Wilson CI",
         "success_summary": "aggregated over seeds: mean, std, CI (and which kind), seeds, per-seed values",
         "table_III": "Table III layout, wide", "table_I": "Table I layout (and its perturbed block), wide",
         "runs": "every run dir: state, method, seed, expected and evaluated steps, issues",
         "missing": "the Missing / unfinished list", "plot": "success vs step",
         "outcomes": "how episodes end: per method × suite × step, each reason's count and share (unperturbed)",
         "plot_perturbed": "success vs step, perturbations pooled"}


def report_markdown(rep: Report) -> str:
    base = Path(os.path.commonpath([str(d.resolve()) for d in rep.dirs]))
    now = _dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
    states: dict[str, int] = {}
    for r in rep.runs:
        states[r.state] = states.get(r.state, 0) + 1
    n = len(rep.runs)
    out = ["# uvt report", "", f"Made by `{rep.command}` on {now}." if rep.command else f"Made on {now}.",
           f"Read {n} run director{'y' if n == 1 else 'ies'} "
           f"({', '.join(f'{k} {s}' for s, k in sorted(states.items()))}) "
           f"under `{relpath(base, Path.cwd())}` (paths below are relative to it); {len(rep.used)} with a policy "
           f"evaluation config, {len(rep.methods)} method(s)."]
    for g, k in rep.grid_sizes.items():
        out.append(f"Sweep `{relpath(g, base)}`: " + (f"{k} grid point(s) in its multirun.yaml." if k is not None
                   else "its multirun.yaml grid was not expanded (see Missing / unfinished)."))
    out += ["", "Cells: success in % = (#full + 0.5 · #half) / #trials per run, then **mean [95 % CI] over seeds**: "
            f"Student-t over the seeds' success rates (clipped to [0, 100]); `{WILSON_MARK}` = a single seed, whose CI "
            "is the run's Wilson interval over its trials; `(n=k)` = only k of the row's seeds have this cell. `—` = "
            "not evaluated. Columns `@ N` are the training steps at which the runs were evaluated. See docs/report.md.",
            "", "## Methods", ""]
    if rep.methods:
        body = []
        for m in rep.methods:
            rs = [r for r in rep.used if r.method == m]
            body.append([m, *(rep.labels[m][k] for k in CORE), *(rep.labels[m].get(e, "-") for e in rep.extras),
                         " ".join(sorted({str(r.seed) for r in rs}, key=seed_key)), str(len(rs))])
        out.append(markdown(["method", *(HEADERS[k] for k in CORE), *rep.extras, "seeds", "runs"], body))
        if rep.extras:
            out.append(f"Keys that vary across these runs and so split methods: "
                       f"{', '.join(f'`{e}`' for e in rep.extras)}.\n")
    else:
        out.append("No run with a policy evaluation config.\n")
    if rep.summary.empty:
        out += ["## Results", "", "No evaluation results yet (no `eval/results_<step>.csv` in any run); see "
                "Missing / unfinished below.", ""]
    out += _tables(rep)
    for suite, (header, body, right) in rep.outcome_tables():
        out += [f"## How episodes end — suite `{suite}`", "", "Share of the unperturbed episodes of each method "
                "and step (seeds pooled) by how they ended (the `reasons` of eval/results_<step>.csv):", "",
                markdown(header, body, right)]
    if rep.files.get("plot") or rep.files.get("plot_perturbed"):
        out += ["## Success vs training step", ""]
        if "plot" in rep.files:
            out += ["Suite success (unperturbed), one panel per suite with every method on it, mean over seeds with "
                    "the 95 % CI band (hollow points: one seed, Wilson CI).", "",
                    f"![success vs step]({rep.files['plot'].name})", ""]
        if "plot_perturbed" in rep.files:
            out += ["All perturbations pooled:", "",
                    f"![success vs step, perturbed]({rep.files['plot_perturbed'].name})", ""]
    out += ["## Runs", "", markdown(["run dir", "method", "seed", "state", "evaluated steps"],
                                    [[relpath(r.path, base), r.method or "—", "—" if r.seed is None else str(r.seed),
                                      r.state, " ".join(map(str, sorted(r.evals))) or "—"] for r in rep.runs]),
            "## Missing / unfinished", ""]
    if rep.issues:
        out.append(markdown(["where", "why"], [[relpath(i.where, base), i.why] for i in rep.issues]))
    else:
        out.append("Nothing: every run finished and was evaluated at every budget its config asks for"
                   + (", and every grid point has a job directory." if rep.grid_sizes else ".") + "\n")
    out += ["## Files", "", *(f"* [`{p.name}`]({p.name}): {FILES.get(k, '')}" for k, p in rep.files.items()
                              if k != "report"), ""]
    return "\n".join(out)


def _tables(rep: Report) -> list[str]:
    out = []
    for t in rep.tables("III"):
        out += [f"## Table III layout: suite success by target variant — suite `{t.suite}`", "",
                "Rows: target variant (action baseline, two-head with each LAM, UVT) and head; columns: the suite's "
                "success at each evaluated budget (training step).", "", t.markdown]
    for t in rep.tables("I"):
        if t.perturbation == NO_PERTURBATION:
            out += [f"## Table I layout: per task and suite average — suite `{t.suite}`", "",
                    "Rows: head × target (× LAM and varying keys); columns: each task's success and the suite average "
                    "(all its episodes pooled) at each evaluated budget.", "", t.markdown]
        else:
            names = [p for p in rep.layout[t.suite][2] if p not in (NO_PERTURBATION, PERTURBED_ALL)]
            out += [f"### Perturbed evaluation (LIBERO-Plus-like block) — suite `{t.suite}`", "",
                    f"The same layout over every perturbed episode, the perturbations {', '.join(names)} pooled per "
                    "run (equal trials: the mean over perturbations).", "", t.markdown]
    for t in rep.tables("perturbation"):
        out += [f"### Suite success by perturbation — suite `{t.suite}`", "", t.markdown]
    return out
