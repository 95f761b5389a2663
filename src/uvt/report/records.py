"""Kept records of runs: the few small files a report reads, copied out of ``outputs/`` into the repository.

``outputs/`` holds checkpoints and images and is not committed, so a machine that goes away takes every
sweep job with it. A *record* is a run directory reduced to what ``uvt.report`` reads (``KEPT``:
Hydra's config and overrides, ``metrics.json``, ``status.json``, ``eval/results_<step>.csv`` and ``.md``,
``analysis/*.json``) plus a sweep root's ``multirun.yaml``, kilobytes per job. Records mirror the paths
below ``outputs/``: ``outputs/sweeps/target_ablation/seed=0,variant=uvt`` is kept as
``docs/results/runs/sweeps/target_ablation/seed=0,variant=uvt``.

    python -m uvt.report.records keep [DIRS...]      # outputs/ -> records (default: every sweep in outputs/sweeps)
    python -m uvt.report.records restore [DIRS...]   # records -> outputs/, on a fresh machine
    python -m uvt.report.records from-report REPORT_DIR --configs DIR   # records from a generated report

``keep`` never replaces a finished record with an unfinished run (a sweep relaunched on a new machine
starts its job dirs afresh). ``restore`` writes records back into job dirs that have no ``status.json``,
so that a relaunched sweep skips the jobs that finished elsewhere (their ``status.json`` carries the
config hash the skip compares). ``python -m uvt.report.results`` keeps its sections' runs before it
reads them, so the page is rebuilt from the records when ``outputs/`` is gone (docs/report.md).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import shutil
import sys
from dataclasses import dataclass
from pathlib import Path

from omegaconf import OmegaConf

from uvt.core.config import config_hash

from uvt.eval.metrics import TABLE_COLUMNS
from uvt.report.runs import ReportError, discover, is_run_dir, load_run, sweep_grid

RECORDS_DIR = Path("docs/results/runs")
OUTPUTS_DIR = Path("outputs")
KEPT = (".hydra/config.yaml", ".hydra/overrides.yaml", "metrics.json", "status.json")
KEPT_GLOBS = ("eval/results_*.csv", "eval/results_*.md", "analysis/*.json")


@dataclass
class Kept:
    src: Path
    dst: Path
    action: str      # kept | unchanged | left (the record is finished, the run is not) | restored | exists
    why: str = ""


def _state(d: Path) -> str:
    """done / failed / running / unfinished / not started, as the report reads it (``Run.state``)."""
    return load_run(d).state


def kept_files(run_dir: Path) -> list[Path]:
    """The files of ``run_dir`` a record keeps, relative to it."""
    files = [Path(f) for f in KEPT if (run_dir / f).is_file()]
    for g in KEPT_GLOBS:
        files += sorted(p.relative_to(run_dir) for p in run_dir.glob(g) if p.is_file())
    return files


def _same(a: Path, b: Path, files: list[Path]) -> bool:
    if sorted(kept_files(b)) != sorted(files):
        return False
    return all((a / f).read_bytes() == (b / f).read_bytes() for f in files)


def _copy_tree(src: Path, dst: Path, files: list[Path]) -> None:
    """Replace ``dst`` by ``files`` of ``src``: built beside it, then swapped in by renames, so a kill
    leaves either the old record or the new one (and a ``.tmp``/``.old`` folder to sweep up)."""
    tmp = _tmp_for(dst)
    _copy_files(src, tmp, files)
    _swap(tmp, dst)


def _copy_files(src: Path, dst: Path, files: list[Path]) -> None:
    for f in files:
        (dst / f).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(src / f, dst / f)


def _tmp_for(dst: Path) -> Path:
    tmp = dst.with_name(f".{dst.name}.{os.getpid()}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    return tmp


def _swap(tmp: Path, dst: Path) -> None:
    old = dst.with_name(f".{dst.name}.{os.getpid()}.old")
    if dst.exists():
        os.replace(dst, old)
    os.replace(tmp, dst)
    shutil.rmtree(old, ignore_errors=True)


def _sweep_roots(src: Path) -> list[Path]:
    return sorted({p.parent for p in src.rglob("multirun.yaml")})


def keep(src: Path, dst: Path) -> list[Kept]:
    """Copy the records of every run in and below ``src`` to the same place below ``dst``."""
    src, dst = Path(src), Path(dst)
    runs, _ = discover([src])
    out = []
    for r in runs:
        target = dst / r.relative_to(src)
        mine = _state(r)
        if mine == "not started":       # only a config (a point a dry run composed): nothing to report yet
            out.append(Kept(r, target, "not kept", "never started (only its .hydra config)"))
            continue
        files = kept_files(r)
        if target.is_dir() and _same(r, target, files):
            out.append(Kept(r, target, "unchanged"))
            continue
        theirs = _state(target) if is_run_dir(target) else None
        if theirs == "done" and mine != "done":
            out.append(Kept(r, target, "left", f"the record is done, the run is {mine}"))
            continue
        _copy_tree(r, target, files)
        out.append(Kept(r, target, "kept", mine))
    for root in _sweep_roots(src):
        t = dst / root.relative_to(src) / "multirun.yaml"
        if _grid_size(root) >= _grid_size(t.parent):
            t.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(root / "multirun.yaml", t)
    return out


def _grid_size(root: Path) -> int:
    """Grid points of ``root/multirun.yaml`` (0: none). A launch of one point (``variant=x seed=0`` on
    the command line) writes a one-point grid: it must not replace the record of the whole sweep's."""
    if not (root / "multirun.yaml").is_file():
        return 0
    points, _note = sweep_grid(root)
    return len(points)


def restore(src: Path, dst: Path) -> list[Kept]:
    """Copy the finished records from ``src`` back to ``dst`` (an ``outputs/`` tree) where no job dir
    has a ``status.json`` yet; never touches a job dir that already has one. An unfinished record
    (running, failed) is not restored: it holds no checkpoint to resume from, so its job simply runs
    again."""
    src, dst = Path(src), Path(dst)
    runs, _ = discover([src])
    out = []
    for r in runs:
        target = dst / r.relative_to(src)
        if (target / "status.json").is_file() or (target / "metrics.json").is_file():
            out.append(Kept(r, target, "exists", f"{target} has its own status.json / metrics.json"))
            continue
        state = _state(r)
        if state != "done":
            out.append(Kept(r, target, "not restored", f"state {state}: no checkpoint kept, the job runs again"))
            continue
        _copy_files(r, target, kept_files(r))
        out.append(Kept(r, target, "restored", state))
    for root in _sweep_roots(src):
        t = dst / root.relative_to(src) / "multirun.yaml"
        if not t.exists():
            t.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(root / "multirun.yaml", t)
    return out


# -- records from a generated report ---------------------------------------------------------------
COMPOSE_ONLY = ("dry_run=", "paths.")   # overrides of the dry run that composed a record's config again
# success_by_run.csv's columns that make a results_<step>.csv (uvt.eval.metrics.TABLE_COLUMNS, up to ci_high;
# the report keeps no mean_steps / reasons)
RESULTS_FROM_REPORT = {c: ("n_trials" if c == "trials" else c) for c in TABLE_COLUMNS[:TABLE_COLUMNS.index("ci_high") + 1]}


def from_report(report_dir: Path, configs: Path, dst: Path, note: str = "") -> list[Kept]:
    """Records of the finished runs a generated report (``uvt.report``'s ``runs.csv`` and
    ``success_by_run.csv``) was made from, for when their run dirs are gone. Each record gets the
    report's evaluation rows as ``eval/results_<step>.csv`` and Hydra's config from the job dir of the
    same name below ``configs`` (compose it again with ``dry_run=true``); its ``status.json`` says it was
    restored and from what (its wall time and metrics.json were not in the report and are not made up)."""
    report_dir, configs, dst = Path(report_dir), Path(configs), Path(dst)
    runs_csv, rows_csv = report_dir / "runs.csv", report_dir / "success_by_run.csv"
    for f in (runs_csv, rows_csv):
        if not f.is_file():
            raise ReportError(f"{f}: missing (give the --out directory of a `python -m uvt.report` run)")
    with runs_csv.open(newline="") as fh:
        runs = list(csv.DictReader(fh))
    with rows_csv.open(newline="") as fh:
        rows = list(csv.DictReader(fh))
    out = []
    for run in runs:
        name = Path(run["run_dir"]).name
        if run["state"] != "done":
            out.append(Kept(Path(run["run_dir"]), dst / name, "left", f"state {run['state']} in {runs_csv}"))
            continue
        cfg_dir = configs / name / ".hydra"
        if not (cfg_dir / "config.yaml").is_file():
            raise ReportError(f"{cfg_dir / 'config.yaml'}: missing; compose the job again with dry_run=true "
                              f"(its run_dir in {runs_csv} was {run['run_dir']})")
        mine = [r for r in rows if r["run_dir"] == run["run_dir"]]
        steps = sorted({int(r["step"]) for r in mine})
        if not steps:
            raise ReportError(f"{rows_csv}: no rows for {run['run_dir']}")
        target = dst / name
        tmp = _tmp_for(target)
        (tmp / ".hydra").mkdir()
        shutil.copy2(cfg_dir / "config.yaml", tmp / ".hydra" / "config.yaml")
        if (cfg_dir / "overrides.yaml").is_file():   # without the dry run's own overrides
            ov = [o for o in (OmegaConf.load(cfg_dir / "overrides.yaml") or [])
                  if not str(o).startswith(COMPOSE_ONLY)]
            OmegaConf.save(OmegaConf.create(ov), tmp / ".hydra" / "overrides.yaml")
        (tmp / "eval").mkdir()
        for s in steps:
            with (tmp / "eval" / f"results_{s}.csv").open("w", newline="") as fh:
                w = csv.writer(fh)
                w.writerow(RESULTS_FROM_REPORT)
                for r in mine:
                    if int(r["step"]) == s:
                        w.writerow([r[k] for k in RESULTS_FROM_REPORT.values()])
        status = {"state": "done", "restored_from": str(rows_csv), "run_dir": run["run_dir"],
                  "steps": steps, "note": note or "run dir lost; wall time and metrics.json not kept"}
        h = _config_hash(cfg_dir / "config.yaml")
        if h:     # what a relaunched sweep compares to skip the job (uvt.sweep.job_state)
            status["config_hash"] = h
        (tmp / "status.json").write_text(json.dumps(status, indent=2))
        _swap(tmp, target)
        out.append(Kept(Path(run["run_dir"]), target, "restored", f"steps {steps}"))
    if (configs / "multirun.yaml").is_file():     # the sweep's grid: the report lists the points never run
        shutil.copy2(configs / "multirun.yaml", dst / "multirun.yaml")
    return out


def _config_hash(path: Path) -> str | None:
    """``uvt.core.config.config_hash`` of a saved job config: ``paths`` (Hydra-only interpolations) and
    ``hydra`` are left out of the hash anyway, so the rest resolves outside Hydra; None if it does not."""
    cfg = OmegaConf.create(OmegaConf.to_container(OmegaConf.load(path), resolve=False))
    for k in ("paths", "hydra"):
        cfg.pop(k, None)
    try:
        return config_hash(cfg)
    except Exception:
        return None


# -- CLI -------------------------------------------------------------------------------------------
def _default_dirs(base: Path) -> list[Path]:
    sweeps = base / "sweeps"
    return sorted(p for p in sweeps.iterdir() if p.is_dir()) if sweeps.is_dir() else []


def _print(results: list[Kept]) -> None:
    counts: dict[str, int] = {}
    for k in results:
        counts[k.action] = counts.get(k.action, 0) + 1
        if k.action != "unchanged":
            print(f"{k.action:<9} {k.dst}" + (f"  ({k.why})" if k.why else ""))
    print(", ".join(f"{n} {a}" for a, n in counts.items()) or "nothing to do")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m uvt.report.records",
                                description="Keep the report's files of runs (configs, status, metrics, evaluation "
                                            "tables, analysis JSON) under docs/results/runs, and restore them.")
    p.add_argument("--records", default=str(RECORDS_DIR), help=f"the records' root (default {RECORDS_DIR})")
    p.add_argument("--outputs", default=str(OUTPUTS_DIR), help=f"the runs' root (default {OUTPUTS_DIR})")
    sub = p.add_subparsers(dest="cmd", required=True)
    k = sub.add_parser("keep", help="copy runs below --outputs into --records")
    k.add_argument("dirs", nargs="*", help="run or sweep dirs below --outputs (default: every outputs/sweeps/*)")
    r = sub.add_parser("restore", help="copy records back below --outputs (job dirs without status.json only)")
    r.add_argument("dirs", nargs="*", help="record dirs below --records (default: every sweep kept)")
    f = sub.add_parser("from-report", help="records of the finished runs of a generated report")
    f.add_argument("report_dir", help="a `python -m uvt.report --out` directory (runs.csv, success_by_run.csv)")
    f.add_argument("--configs", required=True, help="the job dirs, composed again with dry_run=true, whose "
                                                    ".hydra/ the records take")
    f.add_argument("--to", required=True, help="where the records go (e.g. docs/results/runs/sweeps/NAME)")
    f.add_argument("--note", default="", help="why the run dirs are gone (kept in each status.json)")
    a = p.parse_args(sys.argv[1:] if argv is None else argv)
    records, outputs = Path(a.records), Path(a.outputs)
    try:
        if a.cmd == "from-report":
            _print(from_report(Path(a.report_dir), Path(a.configs), Path(a.to), a.note))
            return 0
        base, other = (outputs, records) if a.cmd == "keep" else (records, outputs)
        dirs = [Path(d) for d in a.dirs] or _default_dirs(base)
        if not dirs:
            raise ReportError(f"{base / 'sweeps'}: no sweep dirs (name the dirs to {a.cmd})")
        results = []
        for d in dirs:
            try:
                rel = d.resolve().relative_to(base.resolve())
            except ValueError:
                raise ReportError(f"{d}: not below {base} (--{'outputs' if a.cmd == 'keep' else 'records'})") from None
            results += (keep if a.cmd == "keep" else restore)(d, other / rel)
        _print(results)
    except ReportError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
