"""A job's ``status.json`` (running / done / failed, config hash, timestamps, machine, traceback
tail) and the state machine that decides, on a relaunch, whether the job is skipped, resumed or
started over."""

from __future__ import annotations

import json
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from uvt.core.config import config_diff
from uvt.core.fileio import write_text_atomic
from uvt.core.runfiles import STATUS_FILE, read_status

# Job states, as the dry run prints them.
DONE, PARTIAL, FAILED, TODO, RUNNING = "done", "partial", "failed", "todo", "running"
CHANGED = "changed"                # finished with another config: left alone unless rerun=true
INVALID = "invalid"                # dry run: the job's config fails a check (check_choices, check_benchmark)
# Outcomes of a launched job, as the summary prints them.
SKIPPED, BUSY = "skipped", "busy"


def now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S")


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


