"""The sweep report: ``collect`` reads the runs below some directories into a :class:`Report` (what every
table, plot and comparison is made from), the paper's table layouts (Table III: suite success per budget;
Table I: per task and suite; success by perturbation) as Markdown cells and wide CSV rows, and
``build_report`` writes report.md, the CSVs and the plots."""

from __future__ import annotations

import datetime as _dt
import os
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import pandas as pd

from uvt.eval.metrics import NO_PERTURBATION, SUITE_ROW, format_reasons
from uvt.report.discover import discover, missing_grid_points
from uvt.report.methods import CORE, assign_methods, method_sort_key, seed_key
from uvt.report.plot import plot_success
from uvt.report.render import render, table
from uvt.report.runs import DEFAULT_IGNORE, NO_LAM, Issue, ReportError, Run, load_run
from uvt.report.table import CI_WILSON, PERTURBED_ALL, outcome_table, outcomes, run_rows, summarize

HEADERS = {"target": "target", "lam": "LAM", "head": "head"}
WILSON_MARK = "†"


def pct(x: float) -> str:
    return f"{100 * x:.1f}"


def cell_text(c, n_row: int) -> str:
    """``mean [low, high]`` in %, ``†``: one seed (Wilson), ``(n=k)``: k of the row's seeds, ``—``: none."""
    if c is None:
        return "—"
    return (f"{pct(c.mean)} [{pct(c.ci_low)}, {pct(c.ci_high)}]" + (WILSON_MARK if c.ci == CI_WILSON else "")
            + (f" (n={c.n_seeds})" if c.n_seeds < n_row else ""))


def wide(summary: pd.DataFrame, perturbation: str, suite: str, columns: Sequence[tuple]) -> list[tuple]:
    """(method, seeds, {column: summary row}) for every method with a value in the table. A column is
    (perturbation, task, step); ``perturbation`` None: the table's own."""
    cells: dict[str, dict] = {}
    want = {(p or perturbation, t, s): (p, t, s) for p, t, s in columns}
    for r in summary[summary["suite"] == suite].itertuples():
        col = want.get((r.perturbation, r.task, r.step))
        if col is not None:
            cells.setdefault(r.method, {})[col] = r
    return [(m, sorted({sd for c in cs.values() for sd in c.seeds}, key=seed_key), cs) for m, cs in cells.items()]


def short_names(tasks: Sequence[str]) -> dict[str, str]:
    """Task names without the words they all share at the start and at the end, when what is left
    still tells them apart (LIBERO's ``pick_up_the_black_bowl_<where>_and_place_it_on_the_plate`` ->
    ``…<where>…``); names with nothing in common are kept as they are."""
    words = {t: t.split("_") for t in dict.fromkeys(tasks)}
    if len(words) < 2:
        return {t: t for t in words}
    ws = list(words.values())
    pre = 0
    while all(len(w) > pre + 1 for w in ws) and len({w[pre] for w in ws}) == 1:
        pre += 1
    suf = 0
    while all(len(w) > pre + suf + 1 for w in ws) and len({w[-1 - suf] for w in ws}) == 1:
        suf += 1
    if pre == suf == 0:
        return {t: t for t in words}
    short = {t: ("…" if pre else "") + " ".join(w[pre:len(w) - suf]) + ("…" if suf else "") for t, w in words.items()}
    return short if len(set(short.values())) == len(short) else {t: t for t in words}


def column_name(p, t, s, n_tasks: int, names: dict[str, str] | None = None) -> str:
    if p is not None:
        return f"{p} @ {s}"
    t = "suite" if t == SUITE_ROW else (names or {}).get(t, t)
    return f"{t} @ {s}" if n_tasks > 1 else f"@ {s} steps"


def table_markdown(rows: list[tuple], labels: dict, extras: list[str], columns: Sequence[tuple],
                   label_cols: Sequence[str] = CORE) -> tuple[list[str], list[list[str]], list[bool]]:
    """(header, body, right-aligned) of a paper-layout table, for :func:`uvt.report.render.table`."""
    n_tasks = len({t for _p, t, _s in columns})
    names = short_names([t for _p, t, _s in columns if t != SUITE_ROW])   # the CSV keeps the full names
    header = [HEADERS.get(k, k) for k in label_cols] + list(extras) + ["seeds"] + \
        [column_name(p, t, s, n_tasks, names) for p, t, s in columns]
    body = [[labels[m][k] for k in label_cols] + [labels[m].get(e, NO_LAM) for e in extras]
            + [" ".join(map(str, seeds))] + [cell_text(cs.get(c), len(seeds)) for c in columns]
            for m, seeds, cs in rows]
    return header, body, [False] * (len(label_cols) + len(extras) + 1) + [True] * len(columns)


def table_csv(rows: list[tuple], labels: dict, extras: list[str], columns: Sequence[tuple], table: str,
              suite: str, perturbation: str) -> list[dict]:
    """The wide CSV layout: per cell ``<task>@<step> mean / ci_low / ci_high / n_seeds / ci``."""
    out = []
    for m, seeds, cs in rows:
        d = {"table": table, "suite": suite, "perturbation": perturbation, "method": m,
             **{k: labels[m].get(k, NO_LAM) for k in (*CORE, *extras)}, "seeds": " ".join(map(str, seeds))}
        for (_p, t, s), c in ((col, cs[col]) for col in columns if col in cs):
            d.update({f"{t}@{s} {k}": getattr(c, k) for k in ("mean", "ci_low", "ci_high", "n_seeds", "ci")})
        out.append(d)
    return out


def relpath(p: Path | str, base: Path) -> str:
    """``p`` relative to ``base`` when it is below it, else as it is: what the CSVs and records store."""
    rel = os.path.relpath(Path(p).resolve(), base.resolve())
    return str(p) if rel.startswith("..") else Path(rel).as_posix()


@dataclass
class Table:
    kind: str            # III | I | perturbation
    suite: str
    perturbation: str
    columns: list[tuple]  # (perturbation, task, step)
    rows: list[tuple]    # layout.wide
    header: list[str]
    body: list[list[str]]
    right: list[bool]

    @property
    def markdown(self) -> str:
        return table(self.header, self.body, self.right)


@dataclass
class Report:
    """Everything a report shows, read from the run files; ``files`` once written."""

    dirs: list[Path]
    runs: list[Run]
    used: list[Run]                  # the runs with a method
    issues: list[Issue]
    extras: list[str]                # varying keys that split methods
    methods: list[str]
    labels: dict[str, dict]
    rows: pd.DataFrame               # success_by_run
    summary: pd.DataFrame            # success_summary (per_seed: a tuple of numbers)
    grid_sizes: dict[Path, int | None]
    root: Path                       # paths in the CSVs are relative to it
    command: str | None = None
    out: Path | None = None
    files: dict[str, Path] = field(default_factory=dict)

    @cached_property
    def layout(self) -> dict[str, tuple[list[str], list[int], list[str]]]:
        """suite -> (task columns: eval.tasks order, then the pooled suite; steps; perturbations: none first,
        pooled last)."""
        out, cfg_tasks = {}, {}
        for run in self.used:
            for r in (r for rs in run.evals.values() for r in rs):
                cfg_tasks.setdefault(r["suite"], run.eval_tasks())
        for s in dict.fromkeys(self.rows["suite"]):
            rs = self.rows[self.rows["suite"] == s]
            seen = [t for t in dict.fromkeys(rs["task"]) if t != SUITE_ROW]
            order = [t for t in (cfg_tasks.get(s) or []) if t in seen]
            ps = list(dict.fromkeys(rs["perturbation"]))
            mid = [p for p in ps if p not in (NO_PERTURBATION, PERTURBED_ALL)]
            out[s] = (order + [t for t in seen if t not in order] + [SUITE_ROW], sorted(set(rs["step"])),
                      [p for p in (NO_PERTURBATION,) if p in ps] + mid + [p for p in (PERTURBED_ALL,) if p in ps])
        return out

    def tables(self, kind: str) -> list[Table]:
        out = []
        for s, (tasks, steps, perts) in self.layout.items():
            if kind == "III":
                blocks = [(NO_PERTURBATION, [(None, SUITE_ROW, st) for st in steps], CORE)]
            elif kind == "I":
                blocks = [(p, [(None, t, st) for t in tasks for st in steps], ("head", "target", "lam"))
                          for p in (NO_PERTURBATION, PERTURBED_ALL) if p in perts]
            else:
                blocks = [(None, [(p, SUITE_ROW, st) for p in perts for st in steps], CORE)] \
                    if perts != [NO_PERTURBATION] else []
            for p, cols, label_cols in blocks:
                rows = wide(self.summary, p, s, cols)
                if rows:
                    out.append(Table(kind, s, p or "", cols, rows,
                                     *table_markdown(rows, self.labels, self.extras, cols, label_cols)))
        return out

    @cached_property
    def outcomes(self) -> pd.DataFrame:
        """How the episodes end, per method x suite x step (``uvt.report.table.outcomes``)."""
        return outcomes(self.rows, self.methods)

    def outcome_tables(self) -> list[tuple[str, tuple]]:
        """(suite, (header, body, right)) per suite with reasons recorded."""
        return [(s, outcome_table(self.outcomes, s)) for s in dict.fromkeys(self.outcomes["suite"])]

    def rel(self, p) -> str:
        return relpath(p, self.root)


def collect(dirs: list[str | Path], ignore: tuple[str, ...] = (), finished_only: bool = False,
            progress: bool = False, root: str | Path | None = None) -> Report:
    """Read every run in and below ``dirs``. Raises ReportError when a directory holds no run."""
    if not dirs:
        raise ReportError("no directories given: pass run directories or sweep roots (outputs/sweeps/<name>)")
    dirs = [Path(d) for d in dirs]
    run_dirs, sweep_roots = discover(dirs)
    if progress:
        from rich.progress import track

        run_dirs = track(run_dirs, description=f"reading {len(run_dirs)} run(s)", transient=True)
    runs = [load_run(p) for p in run_dirs]
    extras = assign_methods(runs, DEFAULT_IGNORE + tuple(ignore))
    issues = [i for r in runs for i in r.issues]
    used = [r for r in runs if r.method]
    if finished_only:
        left = [r for r in used if r.state != "done" or r.metrics is None]
        issues += [Issue(str(r.path), "left out: not finished (--finished-only)", "state") for r in left]
        used = [r for r in used if r not in left]
    rows, dups = run_rows(used, extras)
    issues += dups
    grid_sizes = {}
    for g in sweep_roots:
        grid_issues, grid_sizes[g] = missing_grid_points(g, runs)
        issues += grid_issues
    labels = {r.method: r.label for r in used}
    methods = sorted(labels, key=lambda m: method_sort_key(labels[m], extras))
    return Report(dirs, runs, used, issues, extras, methods, labels, rows, summarize(rows, extras, methods),
                  grid_sizes, Path(root) if root is not None else Path.cwd())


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
                                    for r in table_csv(t.rows, rep.labels, rep.extras, t.columns, kind, t.suite,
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
