"""``collect``: read the runs below some directories into a :class:`Report` (what every table, plot and
comparison is made from; ``uvt.report.output`` writes it)."""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import pandas as pd

import uvt.report.layout as L
from uvt.eval.metrics import NO_PERTURBATION, SUITE_ROW
from uvt.report.discover import discover, missing_grid_points
from uvt.report.methods import CORE, assign_methods, method_sort_key
from uvt.report.outcomes import outcome_table, outcomes
from uvt.report.render import table
from uvt.report.runs import DEFAULT_IGNORE, Issue, ReportError, Run, load_run
from uvt.report.table import PERTURBED_ALL, run_rows, summarize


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
                rows = L.wide(self.summary, p, s, cols)
                if rows:
                    out.append(Table(kind, s, p or "", cols, rows,
                                     *L.table_markdown(rows, self.labels, self.extras, cols, label_cols)))
        return out

    @cached_property
    def outcomes(self) -> pd.DataFrame:
        """How the episodes end, per method x suite x step (``uvt.report.outcomes``)."""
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
