"""Logging of the policy stage: the CSV log (always), wandb (``logger=wandb``), the progress display,
and what a resumed run continues. See docs/logging.md.

``run_policy`` wires it::

    lcfg = logger_config(cfg)
    setup = policy_loggers(cfg, run_dir, lcfg, resuming=ckpt_path is not None, meta=run_meta(...))
    bar = uvt.core.progress.progress_bar(lcfg, max_steps)     # when trainer.enable_progress_bar
    trainer = L.Trainer(..., logger=setup.loggers, callbacks=[..., *setup.callbacks, bar])
    try:
        trainer.fit(...)
    finally:
        setup.finish(metrics, ok)

The MVAE and LAM stages keep their own CSV logs in their artifact directories (not this module).
"""

from __future__ import annotations

import csv
import importlib.util
import logging
import os
import secrets
import string
import subprocess
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import lightning as L
from lightning.fabric.loggers.logger import rank_zero_experiment
from lightning.pytorch.loggers import CSVLogger, Logger, WandbLogger
from lightning.pytorch.loggers.csv_logs import ExperimentWriter
from lightning.pytorch.utilities import rank_zero_only

from uvt.core.config import to_plain
from uvt.core.fileio import atomic_path, write_text_atomic
from uvt.core.progress import PROGRESS_MODES

log = logging.getLogger(__name__)

# conf/logger/csv.yaml, for configs composed without the logger group
DEFAULTS: dict[str, Any] = {
    "name": "csv",
    "log_every_n_steps": 10,
    "flush_every_n_steps": 100,
    "lr_monitor": True,
    "progress": "auto",
    "progress_every_n_steps": None,
    "wandb": None,
}
WANDB_ID_FILE = "wandb_run_id"      # in the run directory
CSV_ROWS_KEY = "uvt_csv_rows"       # checkpoint entry: rows of logs/metrics.csv written when it was saved


def logger_config(cfg: Mapping) -> dict:
    """The ``logger`` node of the config over the defaults, validated."""
    node = cfg.get("logger") if hasattr(cfg, "get") else None
    out = {**DEFAULTS, **(to_plain(node) if node is not None else {})}
    unknown = set(out) - set(DEFAULTS)
    if unknown:
        raise ValueError(f"logger: unknown key(s) {sorted(unknown)}; valid: {sorted(DEFAULTS)}")
    if out["name"] not in ("csv", "wandb"):
        raise ValueError(f"logger={out['name']!r}; valid: csv | wandb")
    if out["progress"] not in PROGRESS_MODES:
        raise ValueError(f"logger.progress={out['progress']!r}; valid: {' | '.join(PROGRESS_MODES)}")
    for k in ("log_every_n_steps", "flush_every_n_steps"):
        if int(out[k]) < 1:
            raise ValueError(f"logger.{k} must be >= 1, got {out[k]}")
    if out["name"] == "wandb" and not out["wandb"]:
        raise ValueError("logger=wandb needs a logger.wandb block (conf/logger/wandb.yaml)")
    return out


# --- what a run records --------------------------------------------------------------------------

def git_info(root: str | os.PathLike | None = None) -> dict:
    """``{"sha": HEAD or None, "dirty": tracked files modified (None when unknown)}`` of the checkout
    holding the uvt sources (or ``root``). Read-only git calls; no git or no checkout gives Nones."""
    root = Path(root) if root is not None else Path(__file__).resolve().parents[2]
    try:
        sha = subprocess.run(["git", "-C", str(root), "rev-parse", "HEAD"], capture_output=True, text=True,
                             timeout=10)
        if sha.returncode != 0:
            return {"sha": None, "dirty": None}
        # --no-optional-locks: do not refresh the index (the run must not write into the checkout)
        st = subprocess.run(["git", "--no-optional-locks", "-C", str(root), "status", "--porcelain",
                             "--untracked-files=no"], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.TimeoutExpired):
        return {"sha": None, "dirty": None}
    return {"sha": sha.stdout.strip(), "dirty": bool(st.stdout.strip()) if st.returncode == 0 else None}


def run_meta(ctx, policy_key: str) -> dict:
    """What identifies the run besides its config: git state and the cache keys of every stage."""
    g = git_info()
    return {"git_sha": g["sha"], "git_dirty": g["dirty"], "policy_key": policy_key,
            "stage_keys": {name: r.key for name, r in ctx.results.items()}}


def run_identity(run_name: str, run_dir: Path, sweep_dir: str | os.PathLike | None) -> tuple[str, str | None]:
    """(wandb name, group): a sweep point (a run dir below ``sweep_dir``) is named after its
    sub-directory (Hydra's override dirname) and grouped under ``run_name``; a single run is
    ``run_name`` with no group."""
    if sweep_dir:
        try:
            rel = Path(run_dir).resolve().relative_to(Path(sweep_dir).resolve())
        except ValueError:
            rel = None
        if rel is not None:
            return (str(rel) if str(rel) != "." else run_name), run_name
    return run_name, None


# --- CSV -----------------------------------------------------------------------------------------

class _Writer(ExperimentWriter):
    """Lightning's CSV writer, but it never deletes an existing ``metrics.csv`` (the logger decides)
    and it picks up the header of one it continues, so appended rows keep the file's columns."""

    def __init__(self, log_dir: str) -> None:
        super().__init__(log_dir)
        self.rows_on_disk = 0
        if os.path.isfile(self.metrics_file_path):
            with open(self.metrics_file_path, newline="") as f:
                reader = csv.DictReader(f)
                self.metrics_keys = sorted(reader.fieldnames or [])
                self.rows_on_disk = sum(1 for _ in reader)

    def _check_log_dir_exists(self) -> None:
        pass

    def _rewrite_with_new_header(self, fieldnames: list[str]) -> None:
        # Lightning rewrites the file in place when a new column appears; a kill in the middle of
        # that would lose the whole log. Write a sibling and rename it over the file instead.
        with open(self.metrics_file_path, newline="") as f:
            rows = list(csv.DictReader(f))
        with atomic_path(self.metrics_file_path) as tmp, open(tmp, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=fieldnames)
            writer.writeheader()
            writer.writerows(rows)

    def save(self) -> None:
        n = len(self.metrics)
        super().save()
        self.rows_on_disk += n


class ResumableCSVLogger(CSVLogger):
    """``<save_dir>/<name>/metrics.csv`` that a resumed run continues instead of overwriting.

    ``fresh=True`` (a run that starts at step 0) removes a previous ``metrics.csv``; otherwise the
    file is kept and ``truncate`` cuts it back to the rows the resumed checkpoint had seen, so the
    steps a killed run logged after its last checkpoint are not in the file twice."""

    def __init__(self, save_dir: str | os.PathLike, name: str = "logs", *, fresh: bool,
                 flush_logs_every_n_steps: int = 100):
        super().__init__(str(save_dir), name=name, version="", flush_logs_every_n_steps=flush_logs_every_n_steps)
        self._fresh = fresh

    @property
    def metrics_file(self) -> Path:
        return Path(self.log_dir) / ExperimentWriter.NAME_METRICS_FILE

    @property
    @rank_zero_experiment
    def experiment(self) -> _Writer:
        if self._experiment is None:
            os.makedirs(self.log_dir, exist_ok=True)
            if self._fresh and self.metrics_file.is_file():
                log.info("starting the policy over: replacing %s", self.metrics_file)
                self.metrics_file.unlink()
            self._experiment = _Writer(log_dir=self.log_dir)
        return self._experiment

    @rank_zero_only
    def truncate(self, rows: int | None, before_step: int) -> None:
        """Cut the file back to what the resumed checkpoint (at global step ``before_step``) has seen:
        the first ``rows`` data rows (on disk when it was saved), plus the later rows of batches it
        had completed (``step < before_step``): Lightning logs a batch's training row, and runs the
        validation due at that step, after ``on_train_batch_end`` where the checkpoint is written,
        and does not redo either on resume. Rows of later batches are dropped; the resumed run logs
        them again. ``rows=None`` (a checkpoint without the count) keeps the rows with
        ``step < before_step``."""
        w = self.experiment
        w.save()
        if not self.metrics_file.is_file():
            return
        with open(self.metrics_file, newline="") as f:
            reader = csv.DictReader(f)
            fields = list(reader.fieldnames or [])
            data = list(reader)
        def done(r: dict) -> bool:
            try:
                return int(float(r["step"])) < before_step
            except (KeyError, TypeError, ValueError):   # a row cut short by the kill
                return False

        if rows is None:
            keep = [r for r in data if done(r)]
        else:
            if rows > len(data):
                log.warning("%s has %d rows but the checkpoint saw %d: it was edited or replaced; keeping it",
                            self.metrics_file, len(data), rows)
            keep = data[:rows] + [r for r in data[rows:] if done(r)]
        if len(keep) != len(data):
            log.info("resume: dropping %d row(s) of %s logged after the checkpoint", len(data) - len(keep),
                     self.metrics_file)
        with atomic_path(self.metrics_file) as tmp, open(tmp, "w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=fields)
            writer.writeheader()
            writer.writerows(keep)
        w.metrics_keys = sorted(fields)
        w.rows_on_disk = len(keep)


class CSVCheckpointSync(L.Callback):
    """Flushes the CSV log whenever a checkpoint is written and stores its row count in the
    checkpoint; on resume cuts the file back to it (see ``ResumableCSVLogger.truncate``). The rows
    Lightning logs for the checkpoint's own step come after the checkpoint (training row,
    validation): they are flushed at the start of the next batch."""

    def __init__(self, csv_logger: ResumableCSVLogger):
        self.csv_logger = csv_logger
        self._flush_next = False

    def on_save_checkpoint(self, trainer, pl_module, checkpoint: dict) -> None:
        if trainer.is_global_zero:
            self.csv_logger.save()
            checkpoint[CSV_ROWS_KEY] = int(self.csv_logger.experiment.rows_on_disk)
            self._flush_next = True

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        if self._flush_next and trainer.is_global_zero:
            self.csv_logger.save()
            self._flush_next = False

    def on_load_checkpoint(self, trainer, pl_module, checkpoint: dict) -> None:
        if trainer.is_global_zero:
            self.csv_logger.truncate(checkpoint.get(CSV_ROWS_KEY), before_step=int(checkpoint.get("global_step", 0)))


# --- wandb ---------------------------------------------------------------------------------------

def wandb_mode(configured: str | None) -> str:
    """``logger.wandb.mode`` when set, else ``$WANDB_MODE`` when set, else offline."""
    return configured or os.environ.get("WANDB_MODE") or "offline"


def wandb_run_id(run_dir: Path, resuming: bool) -> str:
    """The id of the wandb run for this job: the stored one when the run resumes from its checkpoint,
    a new one (stored in ``<run dir>/wandb_run_id``) when the policy starts at step 0."""
    f = Path(run_dir) / WANDB_ID_FILE
    if resuming and f.is_file() and f.read_text().strip():
        return f.read_text().strip()
    # wandb's own format (8 of [a-z0-9]); generated here so the id is on disk before wandb starts
    run_id = "".join(secrets.choice(string.ascii_lowercase + string.digits) for _ in range(8))
    if rank_zero_only.rank == 0:
        write_text_atomic(f, run_id + "\n")
    return run_id


def build_wandb_logger(cfg: Mapping, run_dir: Path, wcfg: Mapping, *, resuming: bool, meta: Mapping) -> WandbLogger:
    if importlib.util.find_spec("wandb") is None:
        raise ImportError("logger=wandb needs the wandb package (pip install wandb), or use logger=csv")
    auto_name, auto_group = run_identity(str(cfg.run_name), run_dir, wcfg.get("sweep_dir"))
    run_id = wandb_run_id(run_dir, resuming)
    mode = wandb_mode(wcfg.get("mode"))
    config = {**to_plain(cfg), "uvt": dict(meta)}
    logger = WandbLogger(name=wcfg.get("name") or auto_name, save_dir=str(run_dir), id=run_id,
                         project=wcfg.get("project") or "uvt", entity=wcfg.get("entity"),
                         group=wcfg.get("group") or auto_group, tags=list(wcfg.get("tags") or []),
                         job_type="policy", mode=mode, config=config, log_model=False)
    log.info("wandb run %s (%s, %s) in %s%s", run_id, mode, logger.name, Path(run_dir) / "wandb",
             ", continuing it" if resuming else "")
    return logger


# --- the policy's loggers ------------------------------------------------------------------------

@dataclass
class PolicyLogging:
    loggers: list[Logger]
    callbacks: list[L.Callback] = field(default_factory=list)

    @property
    def wandb(self) -> WandbLogger | None:
        return next((lg for lg in self.loggers if isinstance(lg, WandbLogger)), None)

    def finish(self, metrics: Mapping[str, Any] | None = None, ok: bool = True) -> None:
        """Flush the CSV log, put the final metrics into the wandb summary and close the wandb run
        (so a sweep's next job in this process gets its own run)."""
        for lg in self.loggers:
            if isinstance(lg, CSVLogger):
                lg.save()
        w = self.wandb
        if w is None or rank_zero_only.rank != 0 or w._experiment is None:
            return
        run = w.experiment
        if metrics and ok:
            run.summary.update({f"final/{k}": v for k, v in metrics.items() if isinstance(v, (int, float))})
        run.finish(exit_code=0 if ok else 1)


def policy_loggers(cfg: Mapping, run_dir: Path, lcfg: Mapping, *, resuming: bool, meta: Mapping) -> PolicyLogging:
    """CSV in ``<run dir>/logs`` always, plus wandb for ``logger=wandb``; ``meta`` (``run_meta``) goes
    into the CSV's ``hparams.yaml`` and the wandb config."""
    run_dir = Path(run_dir)
    csv_logger = ResumableCSVLogger(run_dir, name="logs", fresh=not resuming,
                                    flush_logs_every_n_steps=int(lcfg["flush_every_n_steps"]))
    csv_logger.log_hyperparams({"uvt": dict(meta)})
    loggers: list[Logger] = [csv_logger]
    callbacks: list[L.Callback] = [CSVCheckpointSync(csv_logger)]
    if lcfg["name"] == "wandb":
        wlogger = build_wandb_logger(cfg, run_dir, lcfg["wandb"], resuming=resuming, meta=meta)
        if rank_zero_only.rank == 0:
            try:
                run = wlogger.experiment     # start it now: a failing wandb stops the job before training
            except Exception as e:
                if "is in use" not in str(e):
                    raise
                raise RuntimeError(
                    f"wandb run {wlogger._id} is still open in a wandb service ({e}). It is shared with another "
                    f"process through WANDB_SERVICE={os.environ.get('WANDB_SERVICE')!r}, which still holds the "
                    "run of the killed job: unset WANDB_SERVICE (or end that process) and run again") from e
            run.summary.update({"git_sha": meta.get("git_sha"), "git_dirty": meta.get("git_dirty")})
        loggers.append(wlogger)
    if lcfg["lr_monitor"]:
        callbacks.append(L.pytorch.callbacks.LearningRateMonitor(logging_interval="step"))
    return PolicyLogging(loggers, callbacks)
