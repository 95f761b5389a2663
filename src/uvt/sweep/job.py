"""One job (a single run or one point of a multirun): checks, dry run, skip or resume, the run-dir
lock, ``status.json``, then ``uvt.pipeline.run``. Under DDP, ranks > 0 follow rank 0's decision."""

from __future__ import annotations

import json
import logging
import os
import socket
import time
import traceback
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from uvt.core.config import config_hash, job_config, to_plain
from uvt.core.fileio import write_text_atomic
from uvt.core.machine import machine_info
from uvt.core.runfiles import METRICS_FILE, STATUS_FILE, forget_resumes, read_resumes, read_status
from uvt.pipeline.trainer import is_global_zero
from uvt.sweep.checks import check_benchmark, check_choices
from uvt.sweep.status import (
    BUSY,
    CHANGED,
    DONE,
    FAILED,
    INVALID,
    PARTIAL,
    RUNNING,
    SKIPPED,
    JobState,
    decide,
    job_state,
    now,
    write_status,
)

log = logging.getLogger(__name__)

LOCK_FILE = ".job.lock"
JOBS_DIR = ".jobs"                 # in the sweep dir: <host>-<pid>/ per launch, one record per job of it
RECORDS_ENV = "UVT_SWEEP_RECORDS"  # set by SweepCallback: where the jobs of this multirun write their records
LOCK_WAIT_S = 5.0                  # how long a job waits for another process's lock on its run dir

@dataclass(frozen=True)
class JobInfo:
    multirun: bool
    num: int | None
    name: str                  # override_dirname ("" for a single run)
    overrides: list[str]
    run_dir: Path
    records: Path | None       # where this multirun collects its job records

    @classmethod
    def from_hydra(cls, run_dir: Path) -> JobInfo:
        from hydra.core.hydra_config import HydraConfig
        from hydra.types import RunMode

        if not HydraConfig.initialized():
            return cls(False, None, "", [], run_dir, None)
        hc = HydraConfig.get()
        multirun = hc.mode == RunMode.MULTIRUN
        num = OmegaConf.select(hc, "job.num") if multirun else None
        # The callback's directory (the multirun's sweep dir, set in the parent process) rather than this
        # job's own hydra.sweep.dir, which differs per job when the jobs have different run_names.
        records = os.environ.get(RECORDS_ENV) or str(Path(hc.sweep.dir) / JOBS_DIR) if multirun else None
        return cls(multirun, int(num) if num is not None else None, str(hc.job.override_dirname or ""),
                   list(hc.overrides.task), run_dir, Path(records) if records else None)

    def record(self, outcome: str, **fields: Any) -> None:
        """``<sweep dir>/.jobs/<num>.json``: what happened to this job in this multirun (read by
        ``SweepCallback``). Nothing outside a multirun."""
        if not self.multirun or self.records is None or self.num is None:
            return
        d = self.records
        d.mkdir(parents=True, exist_ok=True)
        rec = {"num": self.num, "job": self.name, "overrides": self.overrides, "run_dir": str(self.run_dir),
               "outcome": outcome, "time": now(), **fields}
        write_text_atomic(d / f"{self.num}.json", json.dumps(rec, indent=2, default=str))


def headline(metrics: Mapping | None) -> dict:
    """The few numbers a summary row shows: evaluation success by step, steps trained."""
    m = metrics or {}
    out: dict[str, Any] = {}
    if "policy/eval_history" in m:
        out["eval_history"] = m["policy/eval_history"]
    if "policy/steps" in m:
        out["steps"] = m["policy/steps"]
    return out


def _objective(cfg: DictConfig, metrics: Mapping | None) -> float:
    key = cfg.objective
    if metrics is None:
        raise FileNotFoundError(f"objective={key!r}: the run finished but its metrics.json is missing or unreadable")
    if key not in metrics:
        raise KeyError(f"objective={key!r} is not a metric of this run; it has: {sorted(metrics)}")
    return float(metrics[key])


def run_job(cfg: DictConfig, runner: Callable[[DictConfig], dict] | None = None) -> Any:
    """One job (a single run or one point of a multirun): checks, dry run, skip, status, then
    ``runner(cfg)`` (default ``uvt.pipeline.run``). Returns the run's summary, or the value of
    ``cfg.objective`` when one is set (for optimising sweepers such as Optuna)."""
    cfg = OmegaConf.create(to_plain(cfg))   # plain values from here on
    run_dir = Path(cfg.paths.run_dir)
    job = JobInfo.from_hydra(run_dir)
    cfg_hash = config_hash(cfg)
    conf = job_config(cfg)
    state = job_state(run_dir, cfg_hash, conf)

    if cfg.get("dry_run"):
        if cfg.get("objective"):
            raise ValueError("dry_run=true lists the points of a grid sweep; an optimising sweeper (objective="
                             f"{cfg.objective!r}, e.g. Optuna) picks its points as results come in: there is no list")
        state = _with_lock_check(run_dir, state)
        try:
            check_choices(cfg, job.overrides)
            check_benchmark(cfg)
        except ValueError as e:   # the job would fail at once: say so instead of "todo"
            state = JobState(INVALID, str(e), state.status)
        label = f"#{job.num}" if job.num is not None else "run"
        print(f"[dry-run] {label:<4} {state.state:<8} {job.name or run_dir.name}  {run_dir}  ({state.reason})",
              flush=True)
        job.record(state.state, reason=state.reason)
        return None

    decision = decide(state, rerun=bool(cfg.get("rerun")))
    if job.multirun and not decision.run:
        if state.state == CHANGED:
            log.error("not running %s: %s", run_dir, decision.reason)
            job.record(CHANGED, reason=decision.reason)
            if cfg.get("objective"):
                raise RuntimeError(f"{run_dir}: {decision.reason}")
            return None
        log.info("skipping %s: %s", run_dir, decision.reason)
        metrics = _read_metrics(run_dir)
        job.record(SKIPPED, reason=decision.reason, **headline(metrics), seconds=(state.status or {}).get("seconds"))
        return _objective(cfg, metrics) if cfg.get("objective") else metrics
    if decision.fresh:
        log.info("%s: %s", run_dir, decision.reason)
        cfg.resume = False
    elif state.state in (FAILED, PARTIAL):
        log.info("%s: %s", run_dir, decision.reason)

    if not is_global_zero():  # other ranks of a distributed job: rank 0's decision, no bookkeeping
        return _call(_follow_rank_zero(cfg, run_dir, cfg_hash), runner)
    from filelock import FileLock, Timeout

    run_dir.mkdir(parents=True, exist_ok=True)
    lock = FileLock(str(run_dir / LOCK_FILE))
    try:
        lock.acquire(timeout=LOCK_WAIT_S)
    except Timeout:
        msg = (f"another process holds {run_dir / LOCK_FILE}: this job is running elsewhere, not starting it "
               f"twice (if nothing runs it, e.g. a stale lock on a network file system, delete the file)")
        if not job.multirun or cfg.get("objective"):
            raise RuntimeError(msg) from None
        log.error(msg)
        job.record(BUSY, reason=msg)
        return None
    try:
        return _run_locked(cfg, runner, job, run_dir, cfg_hash, conf, state)
    finally:
        lock.release()


def _run_locked(cfg, runner, job: JobInfo, run_dir: Path, cfg_hash: str, conf: dict, state: JobState) -> Any:
    prev = state.status or {}
    # time of the earlier attempts this one resumes (a killed attempt recorded none); total_seconds sums them
    continues = prev.get("state") in (RUNNING, FAILED) and not state.changed
    earlier = float(prev.get("total_seconds", prev.get("seconds")) or 0.0) if continues else 0.0
    if not continues:
        forget_resumes(run_dir)   # the resumes of an earlier, finished or replaced job are not this one's
    t0 = time.time()
    status = {"state": RUNNING, "run_dir": str(run_dir), "job": job.name, "job_num": job.num,
              "overrides": job.overrides, "config_hash": cfg_hash, "started": now(), "finished": None,
              "seconds": None, "attempt": int(prev.get("attempt", 0)) + 1 if not state.changed else 1,
              "host": socket.gethostname(), "pid": os.getpid(), "error": None, "traceback": None,
              "metrics": None, "resume": cfg.get("resume", "auto"), "resumes": read_resumes(run_dir),
              "launch": _launch_id(create=True),
              "config": conf, "machine": _machine(cfg)}   # known from the start: a running job's page line names it
    write_status(run_dir, status)
    job.record(RUNNING)
    try:
        check_choices(cfg, job.overrides)
        check_benchmark(cfg)
        summary = _call(cfg, runner)
    except BaseException as e:
        tb = traceback.format_exc()
        error = f"{type(e).__name__}: {e}".strip()
        status.update(state=FAILED, finished=now(), seconds=round(time.time() - t0, 1), error=error,
                      traceback="\n".join(tb.rstrip().splitlines()[-30:]))
        status.update(total_seconds=round(earlier + status["seconds"], 1), machine=machine_info(),
                      resumes=read_resumes(run_dir))
        write_status(run_dir, status)
        job.record(FAILED, error=error, seconds=status["seconds"])
        if not job.multirun or not isinstance(e, Exception) or cfg.get("objective"):
            # a single run fails as before; Ctrl-C stops the whole sweep; an optimising sweeper counts
            # the failed trial itself (Optuna: hydra.sweeper.max_failure_rate)
            raise
        log.error("job %s failed (the sweep goes on): %s\n%s", run_dir, error, tb)
        return None
    metrics = (summary or {}).get("metrics") if isinstance(summary, Mapping) else None
    status.update(state=DONE, finished=now(), seconds=round(time.time() - t0, 1), metrics=headline(metrics))
    status.update(total_seconds=round(earlier + status["seconds"], 1), machine=machine_info(),
                  resumes=read_resumes(run_dir))
    write_status(run_dir, status)
    job.record(DONE, seconds=status["seconds"], **headline(metrics))
    return _objective(cfg, metrics) if cfg.get("objective") else summary


def _machine(cfg: DictConfig) -> dict:
    """``machine_info()`` of a job about to start: with the torch threads ``num_threads`` asks for,
    which uvt.pipeline.run sets only after this status is written."""
    info = machine_info()
    if cfg.get("num_threads"):
        info["torch_threads"] = int(cfg.num_threads)
    return info


LAUNCH_ENV = "UVT_LAUNCH_ID"
RANK_ZERO_WAIT_S = 300.0


def _launch_id(create: bool = False) -> str | None:
    """What the ranks of one distributed launch share: the id rank 0 puts in the environment (which
    Lightning's DDP launcher hands to the ranks it starts), or the SLURM job (all its tasks)."""
    if os.environ.get(LAUNCH_ENV):
        return os.environ[LAUNCH_ENV]
    if os.environ.get("SLURM_JOB_ID"):
        return f"slurm-{os.environ['SLURM_JOB_ID']}-{os.environ.get('SLURM_RESTART_COUNT', '0')}"
    if not create:
        return None
    os.environ[LAUNCH_ENV] = f"{socket.gethostname()}-{os.getpid()}-{time.time_ns()}"
    return os.environ[LAUNCH_ENV]


def _follow_rank_zero(cfg: DictConfig, run_dir: Path, cfg_hash: str) -> DictConfig:
    """A rank > 0 must resume (or start over) exactly as rank 0 does: rank 0 may have just turned a
    finished job into a fresh run (rerun=true) while this rank reads the status it left. Wait for
    rank 0's status of this launch and take its ``resume``."""
    launch = _launch_id()
    if launch is None:
        return cfg
    deadline = time.time() + RANK_ZERO_WAIT_S
    while time.time() < deadline:
        st = read_status(run_dir) or {}
        if st.get("launch") == launch and st.get("config_hash") == cfg_hash:
            cfg.resume = st.get("resume", cfg.get("resume"))
            return cfg
        time.sleep(0.5)
    raise TimeoutError(f"rank 0 wrote no status for this launch ({launch}) in {run_dir / STATUS_FILE} within "
                       f"{RANK_ZERO_WAIT_S:.0f} s; is rank 0 running this job with the same config?")


def _call(cfg: DictConfig, runner) -> Any:
    if runner is None:
        from uvt.pipeline.graph import run as runner
    return runner(cfg)


def _read_metrics(run_dir: Path) -> dict | None:
    p = run_dir / METRICS_FILE
    try:
        return json.loads(p.read_text()).get("metrics")
    except (OSError, json.JSONDecodeError):
        return None


def _with_lock_check(run_dir: Path, state: JobState) -> JobState:
    """A ``partial`` job whose run dir is locked is running now, in another process."""
    if state.state != PARTIAL or not (run_dir / LOCK_FILE).exists():
        return state
    from filelock import FileLock, Timeout

    try:
        with FileLock(str(run_dir / LOCK_FILE)).acquire(timeout=0):
            return state
    except Timeout:
        return JobState(RUNNING, f"running now in another process ({state.reason})", state.status)


