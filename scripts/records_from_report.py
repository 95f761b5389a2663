"""Records of runs whose directories are gone but whose generated report is committed (a one-off recovery;
docs/report.md, "Records"): each finished run's rows of ``success_by_run.csv`` written back as
``eval/results_<step>.csv``, Hydra's config from the job composed again with ``dry_run=true``, and a
status.json that says it was restored (no wall time or metrics.json: they were not in the report).

    python scripts/records_from_report.py REPORT_DIR --configs DIR --to DIR [--note WHY]
"""

from __future__ import annotations

import argparse
import csv
import json
import shutil
import sys
from pathlib import Path

from omegaconf import OmegaConf

from uvt.core.config import config_hash
from uvt.core.fileio import swap_dir, temp_dir_for
from uvt.eval.metrics import TABLE_COLUMNS
from uvt.report.build import relpath
from uvt.report.records import Kept, print_kept
from uvt.report.runs import ReportError

COMPOSE_ONLY = ("dry_run=", "paths.")   # overrides of the dry run that composed a record's config again
# success_by_run.csv's columns that make a results_<step>.csv (TABLE_COLUMNS up to ci_high)
RESULTS_FROM_REPORT = {c: ("n_trials" if c == "trials" else c)
                       for c in TABLE_COLUMNS[:TABLE_COLUMNS.index("ci_high") + 1]}


def from_report(report_dir: Path, configs: Path, dst: Path, note: str = "", root: Path | None = None) -> list[Kept]:
    """Records of the finished runs a generated report (``runs.csv``, ``success_by_run.csv``) was made from;
    ``configs``: the sweep dir of a dry run of the same sweep (its job dirs' ``.hydra/``)."""
    report_dir, configs, dst, root = Path(report_dir), Path(configs), Path(dst), Path(root or Path.cwd())
    runs_csv, rows_csv = report_dir / "runs.csv", report_dir / "success_by_run.csv"
    for f in (runs_csv, rows_csv):
        if not f.is_file():
            raise ReportError(f"{f}: missing (give the --out directory of a `python -m uvt.report` run)")
    with runs_csv.open(newline="") as fh, rows_csv.open(newline="") as fr:
        runs, rows = list(csv.DictReader(fh)), list(csv.DictReader(fr))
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
        tmp = temp_dir_for(dst / name)
        (tmp / ".hydra").mkdir()
        shutil.copy2(cfg_dir / "config.yaml", tmp / ".hydra" / "config.yaml")
        if (cfg_dir / "overrides.yaml").is_file():   # without the dry run's own overrides
            ov = [o for o in (OmegaConf.load(cfg_dir / "overrides.yaml") or []) if not str(o).startswith(COMPOSE_ONLY)]
            OmegaConf.save(OmegaConf.create(ov), tmp / ".hydra" / "overrides.yaml")
        (tmp / "eval").mkdir()
        for s in steps:
            with (tmp / "eval" / f"results_{s}.csv").open("w", newline="") as fh:
                w = csv.writer(fh)
                w.writerow(RESULTS_FROM_REPORT)
                w.writerows([r[k] for k in RESULTS_FROM_REPORT.values()] for r in mine if int(r["step"]) == s)
        status = {"state": "done", "restored_from": relpath(rows_csv, root), "run_dir": relpath(run["run_dir"], root),
                  "steps": steps, "note": note or "run dir lost; wall time and metrics.json not kept"}
        if h := _config_hash(cfg_dir / "config.yaml"):     # what a relaunched sweep compares to skip the job
            status["config_hash"] = h
        (tmp / "status.json").write_text(json.dumps(status, indent=2))
        swap_dir(tmp, dst / name)
        out.append(Kept(Path(run["run_dir"]), dst / name, "restored", f"steps {steps}"))
    if (configs / "multirun.yaml").is_file():     # the sweep's grid: the report lists the points never run
        shutil.copy2(configs / "multirun.yaml", dst / "multirun.yaml")
    return out


def _config_hash(path: Path) -> str | None:
    """``config_hash`` of a saved job config (``paths`` and ``hydra`` are left out of it anyway, so the rest
    resolves outside Hydra); None if it does not."""
    cfg = OmegaConf.create(OmegaConf.to_container(OmegaConf.load(path), resolve=False))
    for k in ("paths", "hydra"):
        cfg.pop(k, None)
    try:
        return config_hash(cfg)
    except Exception:
        return None


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python scripts/records_from_report.py",
                                description="Records of the finished runs of a generated report.")
    p.add_argument("report_dir", help="a `python -m uvt.report --out` directory (runs.csv, success_by_run.csv)")
    p.add_argument("--configs", required=True, help="the job dirs, composed again with dry_run=true, whose "
                                                    ".hydra/ the records take")
    p.add_argument("--to", required=True, help="where the records go (e.g. docs/results/runs/sweeps/NAME)")
    p.add_argument("--note", default="", help="why the run dirs are gone (kept in each status.json)")
    a = p.parse_args(sys.argv[1:] if argv is None else argv)
    try:
        print_kept(from_report(Path(a.report_dir), Path(a.configs), Path(a.to), a.note))
    except ReportError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
