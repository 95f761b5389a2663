"""``build_report``: :func:`uvt.report.build.collect`, then write report.md, the CSVs and the plots."""

from __future__ import annotations

from pathlib import Path

import pandas as pd

import uvt.report.layout as L
from uvt.eval.metrics import NO_PERTURBATION
from uvt.report.build import Report, collect
from uvt.report.document import report_markdown
from uvt.report.methods import CORE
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
    rows = rep.rows.assign(run_dir=[rep.rel(r.path) for r in rep.rows["run"]]).drop(columns="run")
    rows["seed"] = rows["seed"].astype("Int64")
    _csv(rep, "success_by_run", rows)
    summ = rep.summary.assign(seeds=[" ".join(map(str, s)) for s in rep.summary["seeds"]],
                              per_seed=[" ".join(f"{v:.6g}" for v in p) for p in rep.summary["per_seed"]])
    _csv(rep, "success_summary", summ)
    _csv(rep, "missing", [{"where": rep.rel(i.where), "kind": i.kind, "why": i.why} for i in rep.issues],
         ["where", "kind", "why"])
    for kind in ("III", "I"):
        _csv(rep, f"table_{kind}", [r for t in rep.tables(kind)
                                    for r in L.table_csv(t.rows, rep.labels, rep.extras, t.columns, kind, t.suite,
                                                         t.perturbation)])
