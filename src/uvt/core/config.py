"""Config values as plain data, and the hashes that key stages and jobs.

``to_plain`` is the one config-to-plain helper. ``RESULT_NEUTRAL_KEYS`` is the one list of keys that
change how a job runs but not what it computes: the job's config hash leaves them out (a relaunch
with other threads still finds its finished job), Hydra's job directory names leave them out
(conf/hydra/default.yaml; a test checks the two agree) and the report never splits methods on them.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, ListConfig, OmegaConf

# How a job runs, not what it computes (dotted keys; a top-level key drops its whole subtree).
RESULT_NEUTRAL_KEYS = ("dry_run", "rerun", "force", "resume", "num_threads", "paths", "logger",
                       "trainer.enable_progress_bar", "eval.progress", "eval.workers", "data.workers")
# Hydra's override_dirname also leaves out the run's name and the experiment / sweep selectors, and
# names the paths keys one by one. `logger` stays in: `logger=wandb` on the command line names another
# directory (a change in its yaml does not count).
DIRNAME_EXTRA_KEYS = ("run_name", "+experiment", "experiment", "+sweep", "sweep")
PATHS_KEYS = ("paths.output_dir", "paths.cache_dir", "paths.root_dir")
# Options added after runs were kept, off while null: a null one is left out of the job config (and of
# the policy's stage key), so every job and stage keeps the hash it had before the option existed.
OFF_WHEN_NULL_KEYS = ("policy.init_from", "policy.augment")


def hydra_exclude_keys() -> list[str]:
    """The ``hydra.job.config.override_dirname.exclude_keys`` that RESULT_NEUTRAL_KEYS implies."""
    keys: list[str] = list(DIRNAME_EXTRA_KEYS)
    for k in RESULT_NEUTRAL_KEYS:
        if k == "logger":
            continue
        keys += PATHS_KEYS if k == "paths" else [k]
    return keys


def to_plain(node: Any, resolve: bool = True) -> Any:
    """An OmegaConf node, mapping, sequence or path as plain JSON-able values (other values as they are)."""
    if isinstance(node, (DictConfig, ListConfig)):
        return OmegaConf.to_container(node, resolve=resolve)
    if isinstance(node, Mapping):
        return {str(k): to_plain(v, resolve) for k, v in node.items()}
    if isinstance(node, (list, tuple)):
        return [to_plain(v, resolve) for v in node]
    if isinstance(node, Path):
        return str(node)
    return node


def plain_mapping(node: Any, what: str) -> dict:
    """``to_plain(node)``, which must be a mapping; ``what`` names the config in the error."""
    out = to_plain(node)
    if not isinstance(out, Mapping):
        raise TypeError(f"{what} must be a mapping, got {type(out).__name__}: {out!r}")
    return dict(out)


def drop_key(d: dict, dotted: str) -> None:
    """Remove a dotted key from nested dicts (nothing when a parent is missing)."""
    *parents, leaf = dotted.split(".")
    for p in parents:
        d = d.get(p)
        if not isinstance(d, dict):
            return
    d.pop(leaf, None)


def digest(payload: Any, length: int = 16, *, stable: bool = True) -> str:
    """Hex SHA-256 of a JSON rendering of ``payload``: key-sorted and compact (``stable``), or as plain
    ``json.dumps`` writes it (``stable=False``). The plain rendering is the one the keys of user-supplied
    demos (HDF5 folders, LeRobot datasets: lists of file signatures) were made with; their cached demos
    stages keep their keys only while it stays."""
    blob = (json.dumps(payload, sort_keys=True, separators=(",", ":"), default=str) if stable
            else json.dumps(payload, default=str))
    return hashlib.sha256(blob.encode()).hexdigest()[:length]


def drop_null_options(d: dict) -> dict:
    """``d`` without the OFF_WHEN_NULL_KEYS that are null (in place; returned for chaining)."""
    for k in OFF_WHEN_NULL_KEYS:
        *parents, leaf = k.split(".")
        node = d
        for p in parents:
            node = node.get(p) if isinstance(node, dict) else None
        if isinstance(node, dict) and leaf in node and node[leaf] is None:
            del node[leaf]
    return d


def job_config(cfg: Any) -> dict:
    """A job's resolved config without hydra's node, the RESULT_NEUTRAL_KEYS and the null OFF_WHEN_NULL_KEYS."""
    plain = to_plain(cfg) if isinstance(cfg, DictConfig) else json.loads(json.dumps(cfg, default=str))
    plain.pop("hydra", None)
    for k in RESULT_NEUTRAL_KEYS:
        drop_key(plain, k)
    return drop_null_options(plain)


def config_hash(cfg: Any) -> str:
    """What a job computes, as 16 hex chars (status.json's ``config_hash``)."""
    return digest(job_config(cfg))


def stage_key(stage: str, config: Any, upstream: Mapping[str, str] | None = None, version: str = "1") -> str:
    """Hash of a stage's config subtree, its upstream keys and its code version (16 hex chars)."""
    return digest({"stage": stage, "config": to_plain(config), "upstream": dict(sorted((upstream or {}).items())),
                   "version": str(version)})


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
