"""The end of a multirun: every job's outcome in one table, ``<sweep dir>/summary.json``, and exit
status 1 when a job failed (after all of them ran). ``SweepCallback`` is Hydra's callback for it."""

from __future__ import annotations

import json
import logging
import os
import shutil
import socket
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from uvt.core.fileio import write_text_atomic
from uvt.core.runfiles import STATUS_FILE
from uvt.sweep.job import JOBS_DIR, RECORDS_ENV
from uvt.sweep.status import BUSY, CHANGED, DONE, FAILED, INVALID, PARTIAL, RUNNING, SKIPPED, TODO, now

log = logging.getLogger(__name__)

SUMMARY_FILE = "summary.json"      # in the sweep dir, written at the end of a (non-dry) multirun

def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:      # someone else's process: alive
        return True
    return True


def clear_stale_records(root: Path) -> None:
    """Remove the job records in ``root`` (``<sweep dir>/.jobs``) of launches that ended: the
    ``<host>-<pid>`` dirs of this host whose process is gone, and the flat ``*.json`` of older
    versions. Records of a live launch, or of another host's, stay."""
    if not root.is_dir():
        return
    host = socket.gethostname()
    for p in root.iterdir():
        if p.is_file() and p.suffix == ".json":
            p.unlink(missing_ok=True)
            continue
        h, _, pid = p.name.rpartition("-")
        if p.is_dir() and h == host and pid.isdigit() and not _pid_alive(int(pid)):
            shutil.rmtree(p, ignore_errors=True)


def read_records(records_dir: str | os.PathLike) -> list[dict]:
    d = Path(records_dir)
    recs = []
    for p in d.glob("*.json"):
        try:
            recs.append(json.loads(p.read_text()))
        except json.JSONDecodeError:
            continue
    return sorted(recs, key=lambda r: r.get("num", 0))


def _result(rec: Mapping) -> str:
    hist = rec.get("eval_history")
    if hist:
        return " ".join(f"{k}:{float(v):.2f}" for k, v in sorted(hist.items(), key=lambda kv: int(kv[0])))
    if rec.get("steps") is not None:
        return f"{rec['steps']} steps"
    return ""


OUTCOME_STYLE = {DONE: "green", SKIPPED: "cyan", FAILED: "bold red", BUSY: "yellow", PARTIAL: "yellow",
                 TODO: "", RUNNING: "yellow", INVALID: "bold red", CHANGED: "magenta"}


def _where(run_dir: str, sweep_dir: Path) -> str:
    """A job's dir relative to the sweep dir when it is inside (the usual case), else in full."""
    try:
        return str(Path(run_dir).relative_to(sweep_dir))
    except ValueError:
        return str(run_dir)


def count_outcomes(records: list[dict]) -> dict[str, int]:
    counts: dict[str, int] = {}
    for r in records:
        counts[r["outcome"]] = counts.get(r["outcome"], 0) + 1
    return counts


def print_summary(records: list[dict], sweep_dir: Path, dry_run: bool) -> dict[str, int]:
    """A rich table of the jobs (number, state, dir, seconds, result or note), then one plain line
    of counts (``N jobs: a done, b skipped, c failed``) and one line per failed job."""
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    counts = count_outcomes(records)
    n = f"{len(records)} job{'' if len(records) == 1 else 's'}"
    table = Table(title=f"{'dry run: ' if dry_run else ''}{n} in {sweep_dir}", title_justify="left")
    for col in ("#", "state", "dir (under the sweep dir)", "seconds", "note" if dry_run else "result"):
        table.add_column(col, overflow="fold")
    for r in records:
        outcome = r["outcome"]
        style = OUTCOME_STYLE.get(outcome, "")
        note = r.get("error") or (r.get("reason") if dry_run or outcome in (BUSY, CHANGED) else "") or ""
        secs = r.get("seconds")
        result = note if dry_run else " ".join(x for x in (_result(r), note) if x)
        table.add_row(str(r["num"]), f"[{style}]{outcome}[/]" if style else outcome,
                      escape(_where(r["run_dir"], sweep_dir)), f"{secs:.0f}" if isinstance(secs, (int, float)) else "",
                      escape(result))
    Console(width=max(Console().width, 140)).print(table)
    order = (DONE, SKIPPED, FAILED, CHANGED, BUSY, RUNNING, PARTIAL, TODO, INVALID)
    line = ", ".join(f"{counts[k]} {k}" for k in sorted(counts, key=lambda k: order.index(k) if k in order else 99))
    print(f"{'dry run: ' if dry_run else ''}{n}: {line}", flush=True)
    for r in records if not dry_run else ():
        if r["outcome"] == FAILED:
            print(f"failed: {Path(r['run_dir']) / STATUS_FILE}: {r.get('error', '')}", flush=True)
    return counts


try:
    from hydra.experimental.callback import Callback as _HydraCallback
except ImportError:  # pragma: no cover - hydra-core is a dependency
    _HydraCallback = object


class SweepCallback(_HydraCallback):
    """``hydra.callbacks``: at the start of a multirun clear the job records of the previous launch;
    at the end print every job's outcome, write ``<sweep dir>/summary.json`` and exit with status 1
    if a job failed (after all of them ran)."""

    def __init__(self, exit_on_failure: bool = True) -> None:
        self.exit_on_failure = exit_on_failure
        self.started = None
        self.records_dir: Path | None = None
        self.saved_grid: str | None = None

    @staticmethod
    def _sweep_dir(config: DictConfig) -> Path:
        return Path(str(config.hydra.sweep.dir))

    def on_multirun_start(self, config: DictConfig, **kwargs: Any) -> None:
        # One records dir per launch (<sweep dir>/.jobs/<host>-<pid>), so that a second launch into the
        # same sweep dir (a dry run, the other seeds in another shell) does not wipe this one's table.
        root = self._sweep_dir(config) / JOBS_DIR
        clear_stale_records(root)
        d = root / f"{socket.gethostname()}-{os.getpid()}"
        if d.is_dir():
            for p in d.glob("*.json"):
                p.unlink(missing_ok=True)
        d.mkdir(parents=True, exist_ok=True)
        self.records_dir = d
        os.environ[RECORDS_ENV] = str(d)   # inherited by joblib workers and (sbatch --export=ALL) SLURM jobs
        self.started = now()
        # Hydra's sweeper saves multirun.yaml next: a dry run puts the launch's own one back at the end
        grid = self._sweep_dir(config) / "multirun.yaml"
        self.saved_grid = grid.read_text() if config.get("dry_run") and grid.is_file() else None

    def on_multirun_end(self, config: DictConfig, **kwargs: Any) -> None:
        sweep_dir = self._sweep_dir(config)
        dry = bool(config.get("dry_run"))
        d = self.records_dir or sweep_dir / JOBS_DIR
        records = read_records(d)
        os.environ.pop(RECORDS_ENV, None)
        if dry and self.saved_grid is not None:
            write_text_atomic(sweep_dir / "multirun.yaml", self.saved_grid)
        if not records:
            log.warning("no job records in %s (did the jobs run train.py's task function?)", d)
            return
        counts = print_summary(records, sweep_dir, dry)
        if dry:
            return
        summary = {"sweep_dir": str(sweep_dir), "started": self.started, "finished": now(), "counts": counts,
                   "jobs": records}
        write_text_atomic(sweep_dir / SUMMARY_FILE, json.dumps(summary, indent=2, default=str))
        failed, changed = counts.get(FAILED, 0), counts.get(CHANGED, 0)
        if failed:
            log.error("%d of %d jobs failed (their status.json has the error and traceback); the others ran",
                      failed, len(records))
        if changed:
            log.error("%d of %d jobs finished earlier with another config and were left alone: rerun=true runs "
                      "them with this one (replacing their results), or use another run_name", changed, len(records))
        if (failed or changed) and self.exit_on_failure:
            sys.stdout.flush()
            sys.exit(1)
