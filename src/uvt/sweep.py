"""Hydra multirun sweeps: per-job status, skip / resume decisions, dry runs, the end-of-sweep summary.

``python train.py -m +sweep=<name>`` (see docs/sweeps.md). Every job (one point of the sweep) runs
``run_job(cfg)``, which wraps ``uvt.pipeline.run``:

* ``<run dir>/status.json`` records the job: ``state`` (running / done / failed), the hash of its
  composed config, timestamps, and for a failure the error and the tail of its traceback.
* Relaunching the same sweep skips a job whose status is ``done`` with the same config hash
  (``decide``); a ``failed`` or killed (``running``, no live process) job runs again and its policy
  resumes from ``checkpoints/last.ckpt`` (``resume=auto``). ``rerun=true`` runs finished jobs again,
  from scratch. A job that finished with another config is left alone (``changed``: its results are
  not replaced) unless ``rerun=true``.
* In a multirun a failing job is recorded and the sweep goes on with the next one; the
  ``SweepCallback`` (``hydra.callbacks``) prints a table of every job at the end, writes
  ``<sweep dir>/summary.json`` and makes the command exit with status 1 when a job failed.
* ``dry_run=true`` prints each job's state (done / partial / failed / todo, or changed / running /
  invalid) and trains nothing.

Sweep configs live in ``sweeps/<name>.yaml`` at the repository root; ``register_sweeps`` puts them in
Hydra's ConfigStore as the config group ``sweep`` (a search-path entry cannot map a folder called
``sweeps`` to a group called ``sweep``), which works from any working directory and reaches
joblib / submitit workers with the rest of Hydra's state.

Everything here imports only light modules: a dry run of a 12-job sweep takes seconds.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import shutil
import socket
import sys
import time
import traceback
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from uvt.fileio import write_text_atomic
from uvt.machine import machine_info

log = logging.getLogger(__name__)

STATUS_FILE = "status.json"
LOCK_FILE = ".job.lock"
JOBS_DIR = ".jobs"                 # in the sweep dir: <host>-<pid>/ per launch, one record per job of it
RECORDS_ENV = "UVT_SWEEP_RECORDS"  # set by SweepCallback: where the jobs of this multirun write their records
SUMMARY_FILE = "summary.json"      # in the sweep dir, written at the end of a (non-dry) multirun
LOCK_WAIT_S = 5.0                  # how long a job waits for another process's lock on its run dir

# Keys that do not change what a job computes, only how it is run: left out of the config hash, so
# that relaunching with e.g. `num_threads=2 rerun=true` still recognises a finished job. The same
# keys are left out of the sweep's job directory names (conf/hydra/default.yaml; `logger` excepted:
# `logger=wandb` on the command line names another directory, a change in its yaml does not count).
IGNORED_KEYS = ("dry_run", "rerun", "force", "resume", "num_threads", "paths", "logger",
                "trainer.enable_progress_bar", "eval.progress", "eval.workers", "data.workers")

# Job states, as the dry run prints them.
DONE, PARTIAL, FAILED, TODO, RUNNING = "done", "partial", "failed", "todo", "running"
CHANGED = "changed"                # finished with another config: left alone unless rerun=true
INVALID = "invalid"                # dry run: the job's config fails a check (check_choices, check_benchmark)
# Outcomes of a launched job, as the summary prints them.
SKIPPED, BUSY = "skipped", "busy"


# --- sweeps as a config group ------------------------------------------------------------------

def register_sweeps(sweeps_dir: str | os.PathLike) -> list[str]:
    """Store every ``<sweeps_dir>/<name>.yaml`` as ``sweep/<name>`` (package ``_global_``) in
    Hydra's ConfigStore, so ``+sweep=<name>`` selects it. Returns the names."""
    from hydra.core.config_store import ConfigStore

    sweeps_dir = Path(sweeps_dir)
    if not sweeps_dir.is_dir():
        raise FileNotFoundError(f"no sweeps directory at {sweeps_dir}")
    cs = ConfigStore.instance()
    names = []
    for path in sorted(sweeps_dir.glob("*.yaml")):
        try:
            node = OmegaConf.load(path)
        except Exception as e:  # a YAML error: say which file
            raise ValueError(f"{path}: not a valid sweep config: {e}") from e
        cs.store(group="sweep", name=path.stem, node=node, package="_global_", provider="uvt-sweeps")
        names.append(path.stem)
    return names


SWEEPER_PLUGINS = {"optuna": ("hydra_plugins.hydra_optuna_sweeper", 'pip install -e ".[optuna]"')}


def check_sweep_plugins(argv: list[str], sweeps_dir: str | os.PathLike) -> None:
    """Fail early, naming the fix, when a selected sweep needs a sweeper plugin that is not installed
    (Hydra would only say that ``hydra/sweeper/optuna`` does not exist), or when it is asked for a dry
    run, which an optimising sweeper cannot list."""
    import importlib.util

    chosen = [a.split("=", 1)[1] for a in argv if a.startswith(("+sweep=", "sweep="))]
    for name in chosen:
        path = Path(sweeps_dir) / f"{name}.yaml"
        if not path.is_file():
            continue  # Hydra reports the unknown option with the list of valid ones
        defaults = OmegaConf.load(path).get("defaults") or []
        for d in defaults:
            if not isinstance(d, Mapping):
                continue
            for k, v in d.items():
                if str(k).strip().endswith("hydra/sweeper") and str(v) in SWEEPER_PLUGINS:
                    module, fix = SWEEPER_PLUGINS[str(v)]
                    if importlib.util.find_spec(module) is None:
                        raise SystemExit(f"sweep {name!r} ({path}) uses the {v} sweeper, which is not installed "
                                         f"({module} is missing): {fix}")
                    if any(a.lower() in ("dry_run=true", "dry_run=1") for a in argv):
                        raise SystemExit(f"dry_run=true lists the points of a grid sweep; sweep {name!r} uses the "
                                         f"{v} sweeper, which picks its points as results come in: there is no list")


# --- config hash -------------------------------------------------------------------------------

def _drop(d: dict, dotted: str) -> None:
    *parents, leaf = dotted.split(".")
    for p in parents:
        d = d.get(p)
        if not isinstance(d, dict):
            return
    d.pop(leaf, None)


def job_config(cfg: DictConfig | Mapping) -> dict:
    """The job's resolved config without the keys that only change how it runs (``IGNORED_KEYS``)."""
    plain = OmegaConf.to_container(cfg, resolve=True) if isinstance(cfg, DictConfig) else json.loads(
        json.dumps(cfg, default=str))
    plain.pop("hydra", None)
    for k in IGNORED_KEYS:
        _drop(plain, k)
    return plain


def config_hash(cfg: DictConfig | Mapping) -> str:
    blob = json.dumps(job_config(cfg), sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def config_diff(old: Mapping, new: Mapping, prefix: str = "", limit: int = 6) -> list[str]:
    """``key: old -> new`` lines for the leaves that differ (at most ``limit``)."""
    out: list[str] = []
    for k in sorted(set(old) | set(new), key=str):
        a, b, key = old.get(k, "<absent>"), new.get(k, "<absent>"), f"{prefix}{k}"
        if isinstance(a, Mapping) and isinstance(b, Mapping):
            out += config_diff(a, b, f"{key}.", limit - len(out))
        elif a != b:
            out.append(f"{key}: {a!r} -> {b!r}")
        if len(out) >= limit:
            break
    return out[:limit]


# --- status.json and the skip decision ---------------------------------------------------------

def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S")


def read_status(run_dir: str | os.PathLike) -> dict | None:
    p = Path(run_dir) / STATUS_FILE
    if not p.is_file():
        return None
    try:
        return json.loads(p.read_text())
    except json.JSONDecodeError as e:
        log.warning("%s is not valid JSON (%s): treating the job as never run", p, e)
        return None


def write_status(run_dir: str | os.PathLike, status: Mapping) -> None:
    """Write ``<run_dir>/status.json`` atomically (a reader never sees half a file)."""
    run_dir = Path(run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    write_text_atomic(run_dir / STATUS_FILE, json.dumps(dict(status), indent=2, default=str))


@dataclass(frozen=True)
class JobState:
    state: str                  # done | partial | failed | changed | todo
    reason: str = ""
    status: dict | None = None  # the status.json it was read from
    changed: bool = False       # a status exists, but for another config


def job_state(run_dir: str | os.PathLike, cfg_hash: str, config: Mapping | None = None) -> JobState:
    """What a run dir holds for a job whose config hashes to ``cfg_hash``:

    * ``done``: it finished with this config;
    * ``failed``: its last attempt with this config raised (the next one resumes from last.ckpt);
    * ``partial``: it was started with this config and did not finish (killed, or still running);
    * ``changed``: it finished, but with another config (its results would be replaced);
    * ``todo``: never started, or an unfinished attempt of another config is there."""
    run_dir = Path(run_dir)
    st = read_status(run_dir)
    ckpt = run_dir / "checkpoints" / "last.ckpt"
    if st is None:
        if ckpt.is_file():
            return JobState(PARTIAL, "a checkpoint but no status.json (started before status files existed)")
        return JobState(TODO, "never started")
    if st.get("config_hash") != cfg_hash:
        diff = config_diff(st.get("config") or {}, config or {}) if config is not None else []
        what = f" ({'; '.join(diff)})" if diff else ""
        old = st.get("state", "?")
        return JobState(CHANGED if old == DONE else TODO, f"config changed since it was {old}{what}", st,
                        changed=True)
    state = st.get("state")
    if state == DONE:
        return JobState(DONE, f"finished {st.get('finished', '?')}", st)
    if state == FAILED:
        return JobState(FAILED, f"failed {st.get('finished', '?')}: {st.get('error', '?')}", st)
    if state == RUNNING:
        step = " (has checkpoints/last.ckpt)" if ckpt.is_file() else ""
        return JobState(PARTIAL, f"started {st.get('started', '?')}, not finished{step}", st)
    return JobState(TODO, f"unknown state {state!r} in {run_dir / STATUS_FILE}", st)


@dataclass(frozen=True)
class Decision:
    run: bool         # False: skip the job, it is done
    fresh: bool       # True: start the policy over (resume=false) instead of resuming
    reason: str


def decide(state: JobState, rerun: bool = False) -> Decision:
    """Skip a finished job (``rerun=true``: start it over). Leave alone a job that finished with
    another config (its results are not replaced unless ``rerun=true``). Resume a failed or killed
    one. Never-started jobs simply run."""
    if state.state == DONE:
        if rerun:
            return Decision(True, True, "rerun=true: running the finished job again from scratch")
        return Decision(False, False, f"done ({state.reason}); rerun=true runs it again")
    if state.state == CHANGED:
        if rerun:
            return Decision(True, True, f"rerun=true, {state.reason}: running it again from scratch")
        return Decision(False, False, f"it finished with another config, {state.reason}: not replacing its "
                                      f"results; rerun=true runs it with this config, or give this sweep "
                                      f"another run_name")
    if state.state in (FAILED, PARTIAL):
        return Decision(True, False, f"{state.state} ({state.reason}): resuming")
    return Decision(True, False, state.reason)


# --- checks that name the problem before any work -----------------------------------------------

CHOICE_GROUPS = ("backbone", "head", "target", "lam", "eval")


def check_choices(cfg: DictConfig, overrides: list[str] | tuple[str, ...] = ()) -> None:
    """A sweep (top-level ``sweep:`` node) and a ``conf/variant`` option (``variant:``) name the group
    choices they stand for. Fail if a config composed after them replaced one (typically
    ``+experiment=...`` written after ``+sweep=...``): the job would silently compare something else.
    A choice given on the command line (``overrides``, e.g. ``head=flow_matching``) is deliberate."""
    given = {o.split("=", 1)[0].lstrip("+~") for o in overrides if "=" in o}
    for node_key in ("sweep", "variant"):
        node = cfg.get(node_key)
        if not node:
            continue
        for group in CHOICE_GROUPS:
            want = node.get(group)
            if want is None or group in given:
                continue
            got = cfg[group].get("name") if group in cfg else None
            if got != want:
                raise ValueError(
                    f"{node_key} {node.get('name')!r} stands for {group}={want}, but the composed config has "
                    f"{group}={got}: a config composed after the {node_key} replaced it (an +experiment=... written "
                    f"after +sweep=... does). Put +experiment=... before +sweep=... on the command line, or choose "
                    f"{group}=... on the command line.")


def check_benchmark(cfg: DictConfig) -> None:
    b = cfg.get("benchmark")
    if not b:
        return
    early, late = int(b.early_steps), int(b.late_steps)
    if not 0 < early < late:
        raise ValueError(f"benchmark.early_steps={early} must be in (0, benchmark.late_steps={late})")


# --- the job ---------------------------------------------------------------------------------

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
               "outcome": outcome, "time": _now(), **fields}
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
    cfg = OmegaConf.create(OmegaConf.to_container(cfg, resolve=True))   # plain values from here on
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

    from uvt.stages import is_global_zero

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
    resumes = prev.get("state") in (RUNNING, FAILED) and not state.changed
    earlier = float(prev.get("total_seconds", prev.get("seconds")) or 0.0) if resumes else 0.0
    t0 = time.time()
    status = {"state": RUNNING, "run_dir": str(run_dir), "job": job.name, "job_num": job.num,
              "overrides": job.overrides, "config_hash": cfg_hash, "started": _now(), "finished": None,
              "seconds": None, "attempt": int(prev.get("attempt", 0)) + 1 if not state.changed else 1,
              "host": socket.gethostname(), "pid": os.getpid(), "error": None, "traceback": None,
              "metrics": None, "resume": cfg.get("resume", "auto"), "launch": _launch_id(create=True),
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
        status.update(state=FAILED, finished=_now(), seconds=round(time.time() - t0, 1), error=error,
                      traceback="\n".join(tb.rstrip().splitlines()[-30:]))
        status.update(total_seconds=round(earlier + status["seconds"], 1), machine=machine_info())
        write_status(run_dir, status)
        job.record(FAILED, error=error, seconds=status["seconds"])
        if not job.multirun or not isinstance(e, Exception) or cfg.get("objective"):
            # a single run fails as before; Ctrl-C stops the whole sweep; an optimising sweeper counts
            # the failed trial itself (Optuna: hydra.sweeper.max_failure_rate)
            raise
        log.error("job %s failed (the sweep goes on): %s\n%s", run_dir, error, tb)
        return None
    metrics = (summary or {}).get("metrics") if isinstance(summary, Mapping) else None
    status.update(state=DONE, finished=_now(), seconds=round(time.time() - t0, 1), metrics=headline(metrics))
    status.update(total_seconds=round(earlier + status["seconds"], 1), machine=machine_info())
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
        from uvt.pipeline import run as runner
    return runner(cfg)


def _read_metrics(run_dir: Path) -> dict | None:
    p = run_dir / "metrics.json"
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


# --- the end-of-multirun summary ---------------------------------------------------------------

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
        self.started = _now()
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
        summary = {"sweep_dir": str(sweep_dir), "started": self.started, "finished": _now(), "counts": counts,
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
