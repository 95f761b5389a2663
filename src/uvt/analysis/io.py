"""Inputs of the §IV-F analysis, read from a pipeline run directory.

A run directory holds ``metrics.json`` (``{"stages": {name: {"key", "path", "hit", "seconds"}},
"metrics": {...}}``, written by ``uvt.pipeline.run``). The stage directories it points at hold the
artifacts of docs/architecture.md: ``targets/targets.npz``, ``demos/<Task>.hdf5``, ``mvae/mvae.pt``
and the policy checkpoint. Every error names the stage, file or key that is missing and the command
that produces it.
"""

from __future__ import annotations

import json
import logging
import os
import subprocess
import sys
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from uvt.data.artifacts import load_targets
from uvt.data.hdf5 import DemoFile

log = logging.getLogger(__name__)

PRODUCE = "python train.py +experiment=<experiment>"   # what writes a run directory
ANALYSIS_DIR = "analysis"   # a run's analyses; its record keeps analysis/*.json (uvt.report.records)
FLOW_DIAGNOSTICS = "flow_diagnostics.json"   # uvt.analysis.flow writes it, uvt.analysis.flow_screen reads it
SMOKE_COMMAND = ("train.py", "+experiment=smoke")      # run with sys.executable from the repo root
POLICY_CKPT = "policy.ckpt"
MVAE_CKPT = "mvae.pt"                                  # uvt.mvae.artifact.CKPT (not imported: it pulls Lightning)


class RunDirError(FileNotFoundError):
    """A run directory lacks a stage, a file or a key the analysis needs."""


# --- run directory ---------------------------------------------------------------------------------

def repo_root(start: str | os.PathLike | None = None) -> Path:
    """The checkout holding ``train.py`` and ``conf/``: ``start`` (default: cwd) or a parent of it.
    Notebooks run with cwd = notebooks/, so relative run dirs are resolved against this."""
    here = Path(start or Path.cwd()).resolve()
    for p in (here, *here.parents):
        if (p / "train.py").is_file() and (p / "conf").is_dir():
            return p
    raise RunDirError(f"no uvt checkout (a folder with train.py and conf/) at or above {here}")


def resolve_run_dir(run_dir: str | os.PathLike) -> Path:
    """Absolute paths stay; a relative one is taken from the cwd if it exists there, else from the repo root."""
    p = Path(run_dir).expanduser()
    if p.is_absolute() or p.exists():
        return p.resolve()
    try:
        return repo_root() / p
    except RunDirError:
        return p.resolve()


def ensure_run_dir(run_dir: str | os.PathLike, produce: Sequence[str] | None = None,
                   cwd: str | os.PathLike | None = None) -> Path:
    """The run directory, with its ``metrics.json``. When that is missing and ``produce`` is given
    (e.g. ``SMOKE_COMMAND``), run ``[sys.executable, *produce]`` in ``cwd`` (default: the repo root)
    once to create it; otherwise, or if it still is missing, raise RunDirError."""
    p = resolve_run_dir(run_dir)
    if (p / "metrics.json").is_file():
        return p
    if produce is None:
        raise RunDirError(f"{p / 'metrics.json'}: no such file; run `{PRODUCE}` to write the run directory")
    cmd = [sys.executable, *produce]
    where = Path(cwd) if cwd is not None else repo_root()
    log.info("%s missing: running %s in %s", p / "metrics.json", " ".join(cmd), where)
    done = subprocess.run(cmd, cwd=where)
    if done.returncode != 0:
        raise RunDirError(f"{p}: no metrics.json, and `{' '.join(cmd)}` (in {where}) failed with exit code "
                          f"{done.returncode}")
    if not (p / "metrics.json").is_file():
        raise RunDirError(f"`{' '.join(cmd)}` finished but wrote no {p / 'metrics.json'}")
    return p


def read_metrics(run_dir: str | os.PathLike) -> dict:
    f = Path(run_dir) / "metrics.json"
    if not f.is_file():
        raise RunDirError(f"{f}: no such file; run `{PRODUCE}` to write the run directory")
    out = json.loads(f.read_text())
    if not isinstance(out.get("stages"), dict):
        raise RunDirError(f"{f}: key 'stages' missing (written by uvt.pipeline.run)")
    return out


def stage_path(run_dir: str | os.PathLike, stage: str) -> Path:
    """The artifact path the run used for ``stage``."""
    stages = read_metrics(run_dir)["stages"]
    if stage not in stages:
        raise RunDirError(f"{Path(run_dir) / 'metrics.json'}: stage {stage!r} missing (stages: {sorted(stages)}); "
                          f"run the pipeline up to it: `{PRODUCE} run_until={stage}`")
    if "path" not in stages[stage]:
        raise RunDirError(f"{Path(run_dir) / 'metrics.json'}: key 'stages.{stage}.path' missing")
    p = Path(stages[stage]["path"])
    if not p.exists():
        raise RunDirError(f"{p}: artifact of stage {stage!r} (from {Path(run_dir) / 'metrics.json'}) no longer "
                          f"exists; re-run `{PRODUCE} run_until={stage}` to rebuild it")
    return p


def parse_overrides(argv: Sequence[str], allowed: Mapping[str, type]) -> dict:
    """``key=value`` arguments (Hydra style) -> typed kwargs; 'null'/'none' -> None."""
    out = {}
    for arg in argv:
        key, sep, val = arg.partition("=")
        if not sep or key not in allowed:
            raise SystemExit(f"unknown argument {arg!r}; expected key=value with key in {sorted(allowed)}")
        out[key] = None if val.lower() in ("null", "none", "") else allowed[key](val)
    return out


# --- demos -----------------------------------------------------------------------------------------

def open_demos(run_dir: str | os.PathLike, key_map: Any = None) -> dict[str, DemoFile]:
    """Task name -> DemoFile for every ``<Task>.hdf5`` in the demos stage. Close them when done."""
    d = stage_path(run_dir, "demos")
    files = sorted(d.glob("*.hdf5")) if d.is_dir() else [d]
    if not files:
        raise RunDirError(f"{d}: no <Task>.hdf5 files in the demos stage; run `{PRODUCE} run_until=demos`")
    out = {}
    for f in files:
        df = DemoFile(f, key_map)
        out[df.task] = df
    return out


def _close(files: dict[str, DemoFile]) -> None:
    for f in files.values():
        f.close()


def _split_demo(name: str) -> tuple[str, str]:
    task, sep, demo = str(name).rpartition("/")
    if not sep:
        raise RunDirError(f"sample key {name!r} is not '<Task>/demo_<i>'")
    return task, demo


def action_chunks(actions: np.ndarray, t: np.ndarray, k: int) -> np.ndarray:
    """a_{t:t+k} for each t: (len(t), k, d); past the episode end the last action is repeated
    (the training batch's convention)."""
    T = actions.shape[0]
    idx = np.minimum(np.asarray(t)[:, None] + np.arange(k)[None, :], T - 1)
    return actions[idx]


def chunk_length(run_dir: str | os.PathLike) -> int:
    """k of the MVAE the run trained (its artifact's hparams), which is the chunk u_t encodes."""
    p = stage_path(run_dir, "mvae")
    f = p / MVAE_CKPT if p.is_dir() else p
    if not f.is_file():
        raise RunDirError(f"{f}: no MVAE checkpoint in the mvae stage; pass chunk=k or run "
                          f"`{PRODUCE} run_until=mvae`")
    import torch

    payload = torch.load(f, map_location="cpu", weights_only=True)
    try:
        return int(payload["hparams"]["model"]["chunk"])
    except (KeyError, TypeError):
        raise RunDirError(f"{f}: key 'hparams.model.chunk' missing; pass chunk=k explicitly") from None


def load_targets_with_actions(run_dir: str | os.PathLike, chunk: int | None = None, key_map: Any = None
                              ) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray]]:
    """The valid rows of targets.npz joined with their action chunks and labels.

    Returns ``u`` (S, D) float32, ``a_flat`` (S, k*d) float32 (a_{t:t+k} in robot units, flattened
    step-major as the MVAE sees it) and ``labels``: ``task`` (S,), ``suite`` (S,) when every demo file
    names its suite, and ``demo`` (S,) (the trajectory a row comes from; used as the CV group).
    ``chunk``: k; default the MVAE artifact's."""
    run_dir = Path(run_dir)
    tdir = stage_path(run_dir, "targets")
    tfile = tdir / "targets.npz" if tdir.is_dir() else tdir
    if not tfile.is_file():
        raise RunDirError(f"{tfile}: no targets.npz in the targets stage; run `{PRODUCE} run_until=targets`")
    z = load_targets(tfile)
    keep = z["valid"]
    if not keep.any():
        raise RunDirError(f"{tfile}: key 'valid': no valid row, nothing to analyse")
    demo, t, u = z["demo"][keep], z["t"][keep], z["u"][keep]
    k = int(chunk) if chunk is not None else chunk_length(run_dir)
    if k < 1:
        raise ValueError(f"chunk must be >= 1, got {k}")
    files = open_demos(run_dir, key_map)
    try:
        a_flat = np.empty((len(demo), 0), np.float32)
        tasks = np.empty(len(demo), dtype=object)
        suites = np.empty(len(demo), dtype=object)
        names, inv = np.unique(demo, return_inverse=True)
        order = np.argsort(inv, kind="stable")          # rows grouped by demo, without an S x demos scan
        bounds = np.searchsorted(inv[order], np.arange(len(names) + 1))
        for j, name in enumerate(names):
            task, dname = _split_demo(name)
            if task not in files:
                raise RunDirError(f"{tfile}: rows of {name!r} but the demos stage has no file for task {task!r} "
                                  f"(tasks: {sorted(files)})")
            f = files[task]
            rows = order[bounds[j]:bounds[j + 1]]
            acts = f.actions(dname)   # KeyError naming the file and demo when absent
            if t[rows].max() >= acts.shape[0]:
                raise RunDirError(f"{tfile}: {name!r} has a row at t={int(t[rows].max())} but the demo has "
                                  f"{acts.shape[0]} steps: targets and demos come from different data")
            ch = action_chunks(acts, t[rows], k).reshape(len(rows), -1)
            if a_flat.shape[1] == 0:
                a_flat = np.empty((len(demo), ch.shape[1]), np.float32)
            elif ch.shape[1] != a_flat.shape[1]:
                raise RunDirError(f"{f.path}: action dim {acts.shape[1]} differs from the other tasks'")
            a_flat[rows] = ch
            tasks[rows] = task
            suites[rows] = f.suite
    finally:
        _close(files)
    labels = {"task": tasks.astype(str)}
    if all(s is not None for s in suites):
        labels["suite"] = suites.astype(str)
    else:
        log.warning("some demo files carry no 'suite' attribute: no suite labels")
    labels["demo"] = demo.astype(str)
    return u.astype(np.float32), a_flat, labels


# --- policy vs demonstration -------------------------------------------------------------------------

def policy_checkpoint(run_dir: str | os.PathLike) -> Path:
    p = stage_path(run_dir, "policy")
    f = p / POLICY_CKPT if p.is_dir() else p
    if not f.is_file():
        raise RunDirError(f"{f}: no policy checkpoint in the policy stage (expected a .ckpt or a folder with "
                          f"{POLICY_CKPT}); run `{PRODUCE} run_until=policy`")
    return f


def load_run_policy(run_dir: str | os.PathLike):
    """The trained policy of the run (``uvt.policy.load_policy`` on its checkpoint)."""
    f = policy_checkpoint(run_dir)
    from uvt.policy import load_policy

    return load_policy(f)


def policy_target(policy: Any) -> str:
    """The policy's target name ('uvt', 'action', 'two_head'), or its class name if it has none."""
    hp = getattr(policy, "hparams", None)
    target = hp.get("target") if isinstance(hp, dict) else None
    name = target.get("name") if isinstance(target, dict) else None
    return str(name or type(policy).__name__)


def pick_demos(files: dict[str, DemoFile], n: int, split: str | None = "valid") -> list[str]:
    """``n`` sample keys '<Task>/demo_<i>', round-robin over tasks in name order so every task shows up.
    Demos of the held-out ``split`` (which the policy never trained on) come first, where a file has
    one; the other demos only fill up when more are asked for. ``split=None``: all demos alike."""
    if n < 1:
        raise ValueError(f"demos must be >= 1, got {n}")

    def round_robin(lists: list[list[str]]) -> list[str]:
        width = max((len(x) for x in lists), default=0)
        return [x[i] for i in range(width) for x in lists if i < len(x)]

    first, rest = [], []
    for task in sorted(files):
        f = files[task]
        held = set(f.split(split) or []) if split else set()
        first.append([f"{task}/{d}" for d in f.demo_names if d in held])
        rest.append([f"{task}/{d}" for d in f.demo_names if d not in held])
    return (round_robin(first) + round_robin(rest))[:n]


def demo_action_series(run_dir: str | os.PathLike, demos: int = 5, split: str | None = "valid",
                       key_map: Any = None) -> dict[str, np.ndarray]:
    """'<Task>/demo_<i>' -> recorded actions (T, d) for the picked demos (see ``pick_demos``)."""
    files = open_demos(run_dir, key_map)
    try:
        out = {}
        for key in pick_demos(files, demos, split):
            task, d = _split_demo(key)
            out[key] = files[task].actions(d)
        return out
    finally:
        _close(files)


@dataclass
class PolicyDemoSeries:
    """Per picked demo: the executed policy actions and the recorded ones, both (T, d)."""
    demos: list[str]
    policy: list[np.ndarray]
    demo: list[np.ndarray]
    execute_steps: int
    chunk: int
    target: str

    def series(self) -> dict[str, list[np.ndarray]]:
        label = "decoded from û_t" if self.target == "uvt" else f"policy ({self.target} target)"
        return {label: self.policy, "demonstration": self.demo}


def rollout_on_demo(policy: Any, images: np.ndarray, proprio: np.ndarray, instruction: str,
                    execute_steps: int | None = None, batch_size: int = 64) -> tuple[np.ndarray, int, int]:
    """Open loop on a demo's recorded observations: at t = 0, n, 2n, ... the policy predicts a chunk
    from the observation at t, and its first n steps fill a_t .. a_{t+n-1}; the series is cut to the
    demo's length T, so it has one action per step. n = ``execute_steps``, default the chunk k.
    Returns (actions (T, d), n, k)."""
    T = images.shape[0]

    def predict(s: np.ndarray) -> np.ndarray:
        obs = {"images": images[s], "proprio": proprio[s].astype(np.float32), "instruction": [instruction] * len(s)}
        return np.asarray(policy.predict_action(obs))

    if hasattr(policy, "reset"):
        policy.reset()
    first = predict(np.array([0]))
    k = first.shape[1]
    n = k if execute_steps is None else int(execute_steps)
    if not 1 <= n <= k:
        raise ValueError(f"execute_steps must be in [1, {k}] (the policy's chunk), got {execute_steps}")
    starts = np.arange(n, T, n)
    # Batched: in open loop the query states do not depend on earlier predictions.
    chunks = np.concatenate([first] + [predict(starts[i:i + batch_size]) for i in range(0, len(starts), batch_size)])
    return chunks[:, :n].reshape(-1, chunks.shape[2])[:T], n, k


def policy_vs_demo_series(run_dir: str | os.PathLike, demos: int = 5, execute_steps: int | None = None, *,
                          policy: Any = None, split: str | None = "valid", key_map: Any = None) -> PolicyDemoSeries:
    """For ``demos`` demos (see ``pick_demos``): the policy's executed actions on the demo's own
    observations (``rollout_on_demo``; ``execute_steps`` n defaults to the full chunk k) and the
    recorded actions. ``policy``: anything with ``predict_action``; default the run's policy stage."""
    if policy is None:
        policy = load_run_policy(run_dir)
    files = open_demos(run_dir, key_map)
    try:
        keys, pol, rec, n, k = pick_demos(files, demos, split), [], [], None, None
        for key in keys:
            task, d = _split_demo(key)
            f = files[task]
            acts, n, k = rollout_on_demo(policy, f.images(d), f.proprio(d), f.instruction, execute_steps)
            pol.append(acts.astype(np.float32))
            rec.append(f.actions(d))
            if pol[-1].shape != rec[-1].shape:
                raise ValueError(f"{key}: policy actions {pol[-1].shape} vs recorded {rec[-1].shape}: the policy "
                                 f"was trained on other data (action dim)")
    finally:
        _close(files)
    return PolicyDemoSeries(keys, pol, rec, int(n), int(k), policy_target(policy))
