"""The page's ``report`` and ``run`` sections: one data object each (what was read), rendered to Markdown."""

from __future__ import annotations

import json
import os
import sys
import textwrap
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import pandas as pd

from uvt.eval.metrics import NO_PERTURBATION, SUITE_ROW
from uvt.report.build import Report, Table, build_report
from uvt.report.compare import compare
from uvt.report.discover import discover
from uvt.report.records import keep
from uvt.report.render import render
from uvt.report.results.times import job_times, times_line
from uvt.report.runs import ReportError
from uvt.report.stats import HIGHER, LOWER, ruled_out
from uvt.report.table import summarize


def points(x: float) -> str:
    return f"{round(100 * x, 1) + 0.0:+.1f}"      # + 0.0: no "-0.0"


def interval(lo: float, hi: float) -> str:
    return "—" if lo != lo or hi != hi else f"[{points(lo)}, {points(hi)}]"      # nan: no interval


def anchor(title: str) -> str:
    """GitHub's heading anchor: lower case, punctuation dropped, spaces to dashes."""
    return "".join(ch for ch in title.lower() if ch.isalnum() or ch in " -_").replace(" ", "-")


SHORT_COMMANDS = 240       # characters of commands shown on the page; longer ones go to a file it links


def commands(cmds: Sequence[str] | None, page: Page | None = None, sec_id: str | None = None) -> str:
    """The commands that make a section's runs: inline, or (long, with ``page``) in ``<id>/commands.sh``."""
    if not cmds:
        return ""
    if page is None or sum(map(len, cmds)) <= SHORT_COMMANDS:
        return "".join(f"{c}\n" for c in ["```bash", *cmds, "```"]) + "\n"
    f = page.files / sec_id / "commands.sh"
    f.parent.mkdir(parents=True, exist_ok=True)
    f.write_text("#!/usr/bin/env bash\n# The commands that make this section's runs (docs/results.yaml).\n"
                 + "\n".join(cmds) + "\n")
    return f"Made by the {len(cmds)} commands of [commands.sh]({page.rel(f)}) (e.g. `{cmds[0][:60]}…`).\n\n"


def lines(template: str, **context) -> list[str]:
    """A section rendered, as the page's lines (it ends in one blank line, as every section does)."""
    return (render(template, commands=commands, **context).rstrip("\n") + "\n").split("\n")


MARKDOWN_STARTS = ("- ", "+ ", "* ", "#", ">", "|", "=")


def wrap(paragraph: str, width: int = 116, indent: str = "") -> list[str]:
    """A paragraph as lines of at most ``width`` characters (the page reads raw); a line that Markdown
    would take for a list, heading, quote or table is kept on the line before it."""
    lines = textwrap.wrap(paragraph, width, break_long_words=False, break_on_hyphens=False,
                          subsequent_indent=indent)
    out: list[str] = []
    for ln in lines:
        bare = ln.strip()
        if out and (bare.startswith(MARKDOWN_STARTS) or bare[:3].rstrip(".").isdigit() and ". " in bare[:4]):
            out[-1] += " " + bare
        else:
            out.append(ln)
    return out


def wrap_page(lines: list[str]) -> list[str]:
    """Every prose line of the page wrapped (tables, code, headings, images and link targets kept)."""
    out, code = [], False
    for ln in lines:
        code ^= ln.startswith("```")
        if code or ln.startswith("```") or len(ln) <= 120 or ln.startswith(("|", "#", "![", "[") ) and \
                not ln.startswith("[^"):
            out.append(ln)
        else:
            out += wrap(ln, indent="  " if ln.startswith("* ") else "    " if ln.startswith("[^") else "")
    return out


@dataclass
class Page:
    """Where the page goes, and what it has shown so far (a table row is not repeated)."""

    path: Path
    root: Path
    files: Path                                   # docs/results/: each section's own files
    kept: Path | None = None                      # where the spec's own page keeps them (--out elsewhere)
    shown: list[tuple] = field(default_factory=list)     # (kind, suite, perturbation, row items, section title)
    margin: float | None = None                   # the spec's `margin`: what an unresolved interval rules out
    tasks_note: str = ""                          # the spec's `eval_tasks_note`: why a suite evaluates some tasks
    refs: dict[str, str] = field(default_factory=dict)   # short link -> anchor, listed once at the end
    ids: dict[str, str] = field(default_factory=dict)    # section title -> id (the short links' names)
    forest: list[tuple] = field(default_factory=list)     # the claims the forest plot draws

    def __post_init__(self):
        self.kept = self.kept or self.files

    def rel(self, p: Path) -> str:
        return os.path.relpath(Path(p).resolve(), self.path.parent.resolve()).replace(os.sep, "/")

    def ref(self, key: str, title: str) -> str:
        """A short reference-style link ``[key]`` to a section (``definitions`` lists its target)."""
        self.refs[key] = anchor(title)
        return f"[{key}]"

    def ref_list(self, titles) -> str:
        """Short links to the sections of these titles, each once."""
        return ", ".join(self.ref(self.ids.get(t, t), t) for t in dict.fromkeys(titles))

    def definitions(self) -> list[str]:
        return [f"[{k}]: #{a}" for k, a in self.refs.items()] + [""] if self.refs else []

    def unrepeated(self, t: Table, title: str) -> tuple[list[list[str]], list[tuple[str, str]]]:
        """The rows of ``t`` not shown yet, and (row, earlier section) for those left out; registers them."""
        body, dropped = [], []
        for (method, _seeds, _cells), row in zip(t.rows, t.body):
            items = set(zip(t.header, row))
            seen = next((s for k, su, p, it, s in self.shown if (k, su, p) == (t.kind, t.suite, t.perturbation)
                         and it <= items and s != title), None)
            if seen:
                dropped.append((method, seen))
            else:
                body.append(row)
                self.shown.append((t.kind, t.suite, t.perturbation, items, title))
        return body, dropped


# -- report sections -----------------------------------------------------------------------------------
@dataclass
class ReportSection:
    spec: dict
    report: Report | None            # None: nothing run yet
    comparisons: pd.DataFrame | None  # on the design's runs (confirmatory)
    times: dict | None
    rows: pd.DataFrame | None = None     # the design's rows (all rows where no design is declared)
    summary: pd.DataFrame | None = None  # and their summary over seeds
    beyond: list[str] = field(default_factory=list)   # the runs outside the design, e.g. "uvt / ... seed 2"

    def cells(self, exploratory: bool = False) -> tuple[pd.DataFrame, pd.DataFrame]:
        """(rows, summary) a verdict reads: the design's runs, or every run (exploratory)."""
        return (self.report.rows, self.report.summary) if exploratory or self.rows is None else \
            (self.rows, self.summary)


def design_rows(rep: Report, design: Mapping | None) -> tuple[pd.DataFrame, list[str]]:
    """The rows of the runs the declared ``design`` names (all without one), and the runs left beyond it."""
    rows = rep.rows
    if not design:
        return rows, []
    seeds, budgets, ept = design["seeds"], design["budgets"], design["episodes_per_task"]
    unperturbed = rows[(rows["perturbation"] == NO_PERTURBATION) & (rows["task"] != SUITE_ROW)]
    other_trials = {r.path for r, n in zip(unperturbed["run"], unperturbed["n_trials"]) if ept and n != ept}
    keep = rows["seed"].isin(seeds) & rows["run"].map(lambda r: r.path not in other_trials)
    if budgets:
        keep &= rows["step"].isin(budgets)
    out = {(m, s): None for m, s, k in zip(rows["method"], rows["seed"], keep) if not k}
    return rows[keep], [f"`{m}` seed {s}" for m, s in out]


def has_runs(d: Path) -> bool:
    """A directory that holds at least one run directory (a sweep not launched yet: no)."""
    try:
        return d.is_dir() and bool(discover([d])[0])
    except ReportError:
        return False


def kept_dirs(sec: dict, root: Path, records: Mapping | None) -> list[Path]:
    """The dirs a report section reads: its runs kept as records first (``records.dir``), so that the page
    can be made again when outputs/ is gone."""
    if not records:
        return [root / d for d in sec["dirs"]]
    outputs, rec_root, out = root / records["outputs"], root / records["dir"], []
    for d in sec["dirs"]:
        live = root / d
        try:
            rec = rec_root / live.relative_to(outputs)
        except ValueError:
            raise ReportError(f"{live}: a section dir must be below {outputs} (records.outputs in the spec) "
                              "to be kept under records.dir") from None
        for k in keep(live, rec, root=root) if has_runs(live) else []:
            if k.action == "left":
                print(f"note: kept the finished record {k.dst}, not {k.src} ({k.why})", file=sys.stderr)
        out.append(rec)
    return out


def report_section(sec: dict, dirs: list[Path], page: Page, others: list, progress: bool = False) -> ReportSection:
    present = [d for d in dirs if has_runs(d)]
    if not present:
        return ReportSection(sec, None, None, None)
    out = page.files / sec["id"]
    command = "python -m uvt.report " + " ".join(os.path.relpath(d, page.root) for d in present) + \
        f" --out {os.path.relpath(out, page.root)}"
    rep = build_report(present, out, ignore=tuple(sec["ignore"]), command=command, progress=progress,
                       root=page.root)
    rows, beyond = design_rows(rep, sec["design"])
    summary, comps = summarize(rows, rep.extras, rep.methods), None
    if sec["compare"] and not summary.empty:
        comps = compare(summary, rows, rep.labels, **sec["compare"])
        comparisons_csv(comps.copy(), out / "comparisons.csv")
    return ReportSection(sec, rep, comps, job_times(rep.runs, others), rows, summary, beyond)


def cell_name(perturbation: str, task: str, step: int) -> str:
    where = "suite" if task == SUITE_ROW else task
    return f"{where}{'' if perturbation == NO_PERTURBATION else ', ' + perturbation} @ {step}"


def render_report(s: ReportSection, page: Page) -> list[str]:
    comps, invalid = s.comparisons, s.spec["invalid_perturbed"]
    if comps is not None and invalid:
        comps = comps[comps["perturbation"] == NO_PERTURBATION]
    ctx = {}
    if comps is not None and not comps.empty:
        v = comps["verdict"]
        ctx = {"verdicts": {"higher": (v == HIGHER).sum(), "lower": (v == LOWER).sum(),
                            "unresolved": (~v.isin([HIGHER, LOWER])).sum()},
               "csv": page.rel(s.report.out / "comparisons.csv"),
               "comparison_rows": comparison_rows(comps, page.margin)}
    return lines("report_section.md.j2", sec=s.spec, s=s, page=page, comps=comps, times_line=times_line, **ctx)


def comparisons_csv(comps: pd.DataFrame, path: Path) -> None:
    """Every cell's comparison, the paired difference in its own columns."""
    p = comps.pop("paired") if "paired" in comps else pd.Series([None] * len(comps))
    for k in ("delta", "low", "high", "units"):
        comps[f"paired_{k}"] = [getattr(x, k) if x is not None else None for x in p]
    path.parent.mkdir(parents=True, exist_ok=True)
    comps.to_csv(path, index=False, lineterminator="\r\n")


def comparison_rows(comps: pd.DataFrame, margin: float | None) -> list[list[str]]:
    """The suite cells' comparisons (every cell: the CSV)."""
    return [[short_pair(r.method, r.baseline), cell_name(r.perturbation, r.task, r.step), points(r.delta),
             interval(r.low, r.high), interval(r.t_low, r.t_high), paired_text(r.paired),
             f"**{r.verdict}**" if r.verdict in (HIGHER, LOWER) else ruled_out(r.verdict, r.low, r.high, margin)]
            for r in comps[comps["task"] == SUITE_ROW].itertuples()]


def short_pair(method: str, base: str) -> str:
    """``method − baseline`` without the label parts they share (the head both use, ...)."""
    m, b = method.split(" / "), base.split(" / ")
    keep = [i for i in range(max(len(m), len(b))) if i >= min(len(m), len(b)) or m[i] != b[i]] or [0]
    return " / ".join(m[i] for i in keep if i < len(m)) + " − " + " / ".join(b[i] for i in keep if i < len(b))


def paired_text(p) -> str:
    return "—" if p is None else f"{points(p.delta)} {interval(p.low, p.high)} ({p.units})"


# -- run sections --------------------------------------------------------------------------------------
def render_run(sec: dict, page: Page) -> list[str]:
    d = page.root / sec["dir"]
    mpath, stages = d / "metrics.json", None
    if mpath.is_file():
        try:
            st = json.loads(mpath.read_text())["stages"]
        except (json.JSONDecodeError, KeyError) as e:
            raise ReportError(f"{mpath}: not a pipeline metrics.json ({e})") from None
        secs = {name: float(x.get("seconds") or 0.0) for name, x in st.items()}
        stages = [[name, "cache hit" if x.get("hit") else "computed", f"{secs[name]:.0f}"] for name, x in st.items()]
        stages.append(["**sum**", "", f"**{sum(secs.values()):.0f}**"])
    evals = sorted((int(p.stem.split("_")[1]), page.rel(p)) for p in d.glob("results_*.md")
                   if p.stem.split("_")[1].isdigit())
    return lines("run_section.md.j2", sec=sec, page=page, metrics=page.rel(mpath), stages=stages, evaluations=evals)
