"""``build_report``: :func:`uvt.report.build.collect`, then write its files: report.md, the CSVs, the plots."""

from __future__ import annotations

import datetime as _dt
import os
from collections import Counter
from pathlib import Path

import pandas as pd

import uvt.report.layout as L
from uvt.eval.metrics import NO_PERTURBATION, format_reasons
from uvt.report.build import Report, collect, relpath
from uvt.report.layout import HEADERS, WILSON_MARK
from uvt.report.methods import CORE, seed_key
from uvt.report.plot import plot_success
from uvt.report.render import render, table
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


def report_markdown(rep: Report) -> str:
    base = Path(os.path.commonpath([str(d.resolve()) for d in rep.dirs]))
    states = Counter(r.state for r in rep.runs)
    return render("report.md.j2", rep=rep, now=_dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z"),
                  states=", ".join(f"{k} {s}" for s, k in sorted(states.items())), base=relpath(base, Path.cwd()),
                  grids=[(relpath(g, base), k) for g, k in rep.grid_sizes.items()], wilson=WILSON_MARK,
                  methods=_methods_table(rep), unperturbed=NO_PERTURBATION,
                  perturbations={s: [p for p in ps if p not in (NO_PERTURBATION, PERTURBED_ALL)]
                                 for s, (_t, _s, ps) in rep.layout.items()},
                  runs=[[relpath(r.path, base), r.method or "—", "—" if r.seed is None else str(r.seed), r.state,
                         " ".join(map(str, sorted(r.evals))) or "—"] for r in rep.runs],
                  issues=[[relpath(i.where, base), i.why] for i in rep.issues])


def _methods_table(rep: Report) -> str:
    body = []
    for m in rep.methods:
        rs = [r for r in rep.used if r.method == m]
        body.append([m, *(rep.labels[m][k] for k in CORE), *(rep.labels[m].get(e, "-") for e in rep.extras),
                     " ".join(sorted({str(r.seed) for r in rs}, key=seed_key)), str(len(rs))])
    return table(["method", *(HEADERS[k] for k in CORE), *rep.extras, "seeds", "runs"], body)
