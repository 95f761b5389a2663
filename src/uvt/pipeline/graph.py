"""The stage graph: demos -> lam -> codes -> mvae -> targets -> [pretrain] -> policy (+ eval).

A ``Stage`` is data: its upstream stages, the config subtree that keys it, a builder and whether it is
content-cached. Cached stages (``uvt.pipeline.stages``) are built once per key under ``uvt.core.cache``
and reused by every run that needs them, so a multirun ablation never retrains the LAM or the MVAE. The
policy (``uvt.pipeline.policy``) is the job itself: uncached, built inside the run directory, resumable
from its own checkpoints. ``run(cfg)`` takes the composed config as plain values and writes
``<run dir>/metrics.json`` with the final metrics and the keys of the stages it used.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from uvt.core.cache import ArtifactCache
from uvt.core.config import stage_key
from uvt.core.fileio import write_json_atomic
from uvt.core.runfiles import METRICS_FILE, read_resumes
from uvt.pipeline import trainer as T
from uvt.pipeline.base import STAGE_ORDER, Context, Stage, StageResult, run_stage
from uvt.pipeline.checks import check_paths
from uvt.pipeline.policy import POLICY_STAGE
from uvt.pipeline.pretrain import PRETRAIN_STAGE
from uvt.pipeline.stages import CACHED_STAGES

log = logging.getLogger(__name__)

STAGES: dict[str, Stage] = {s.name: s for s in (*CACHED_STAGES, PRETRAIN_STAGE, POLICY_STAGE)}


def plan(cfg: DictConfig) -> list[str]:
    """The stages this config needs, in order, up to ``run_until``."""
    if cfg.run_until not in STAGE_ORDER:
        raise ValueError(f"run_until={cfg.run_until!r}; valid stages: {list(STAGE_ORDER)}")
    if cfg.mvae.get("source") == "synthetic":
        needed = ["mvae", "targets"]
    else:
        target = cfg.target.name if "target" in cfg else "uvt"
        codes = [] if cfg.mvae.get("codes_file") else ["lam", "codes"]
        pretrain = ["pretrain"] if cfg.get("pretrain") is not None else []   # +pretrain=<name>
        needed = {"action": ["demos"], "two_head": ["demos", "lam", "codes"],
                  "uvt": ["demos", *codes, "mvae", "targets"]}[target] + pretrain + ["policy"]
    cut = STAGE_ORDER.index(cfg.run_until)
    return [s for s in needed if STAGE_ORDER.index(s) <= cut]


def stage_artifacts(cfg: DictConfig) -> dict[str, StageResult]:
    """The upstream stages ``cfg`` uses, keyed and located as ``run`` would, without building any: a
    stage not in the cache yet has ``hit`` False and a path that does not exist."""
    ctx = Context(cfg, ArtifactCache(cfg.paths.cache_dir), Path())   # the run dir is only the policy's
    for name in plan(cfg):
        stage = STAGES[name]
        if not stage.cached:
            continue
        if stage.provided is not None and (given := stage.provided(ctx)) is not None:
            ctx.results[name] = given
            continue
        up = {u: ctx.results[u].key for u in stage.upstream if u in ctx.results}
        key = stage_key(name, stage.config(cfg), up, stage.version)
        art = ctx.cache.get(name, key)
        path = (art.path if art else ctx.cache.path(name, key)) / stage.artifact
        ctx.results[name] = StageResult(name, key, path, art is not None, 0.0, {})
    return ctx.results


def print_stage_table(results: list[StageResult]) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title="uvt stages")
    for col in ("stage", "key", "status", "seconds"):
        table.add_column(col)
    for r in results:
        table.add_row(r.name, r.key, "cache hit" if r.hit else "computed", f"{r.seconds:.1f}")
    Console().print(table)


class _DropTips(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return "litlogger" not in record.getMessage()


def quiet_lightning() -> None:
    """One log line per message: Lightning installs its own handler when imported before the root
    logger is configured; hand its records to the root (Hydra's) handlers instead, minus ads."""
    import warnings

    import lightning.pytorch  # noqa: F401  (its import installs the handler we remove)

    for name in ("lightning.pytorch", "lightning.fabric", "lightning"):
        lg = logging.getLogger(name)
        lg.handlers.clear()
        lg.propagate = True
    for h in logging.getLogger().handlers:
        h.addFilter(_DropTips())
    # Lightning 2.6 on torch 2.13 warns about its own pytree use on every fit.
    warnings.filterwarnings("ignore", message=r".*isinstance\(treespec, LeafSpec\).*")


def run(cfg: DictConfig) -> dict:
    """Run every stage up to ``cfg.run_until``; return (and write) the run's metrics."""
    quiet_lightning()
    cfg = T.rank_config(cfg)  # DDP/multirun checks; DDP ranks > 0 take upstream stages from the cache
    check_paths(cfg)          # every path the config names exists, before any stage starts
    if cfg.get("num_threads"):
        import torch

        torch.set_num_threads(int(cfg.num_threads))
    run_dir = Path(cfg.paths.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    cache = ArtifactCache(cfg.paths.cache_dir)
    removed = cache.clean_partial()
    if removed:
        log.info("removed %d partial artifact(s) left by a killed run", removed)
    ctx = Context(cfg, cache, run_dir)
    for name in plan(cfg):
        res = run_stage(ctx, STAGES[name])
        ctx.results[name] = res
        log.info("stage %-8s %s %s (%.1fs)", name, res.key, "cache hit" if res.hit else "computed", res.seconds)
    results = list(ctx.results.values())
    summary = {
        "run_name": cfg.run_name,
        "seed": int(cfg.seed),
        "stages": {r.name: {"key": r.key, "path": str(r.path), "hit": r.hit, "seconds": round(r.seconds, 2)}
                   for r in results},
        "metrics": {f"{r.name}/{k}": v for r in results for k, v in r.metrics.items()},
        # every resume of a training stage since this job started (uvt.core.resume; docs/logging.md)
        "resumes": read_resumes(run_dir),
    }
    summary["resumed"] = bool(summary["resumes"])
    if not T.is_global_zero():  # DDP ranks > 0 ran the same stages: rank 0 alone prints and writes
        return summary
    print_stage_table(results)
    table = summary["metrics"].get("policy/eval_table")
    if table and Path(table).is_file():
        print(f"\nevaluation ({table}):\n" + Path(table).read_text())
    history = summary["metrics"].get("policy/eval_history") or {}
    if len(history) > 1:
        steps = sorted(history, key=int)
        print("suite success by training step: " + ", ".join(f"{s}: {100 * float(history[s]):.1f} %" for s in steps))
        print("longer runs, on all tasks and on LIBERO, with seeds and intervals: docs/results.md "
              "(python -m uvt.report.results regenerates it)")
        from uvt.pipeline.evidence import evidence_lines

        for line in evidence_lines(str(OmegaConf.select(cfg, "head.name", default="")),
                                   str(OmegaConf.select(cfg, "target.name", default=""))):
            print(line)
    print(f"outputs: {run_dir}")
    write_json_atomic(run_dir / METRICS_FILE, _floats(summary))
    log.info("metrics: %s", run_dir / METRICS_FILE)
    return summary


def _floats(obj: Any) -> Any:
    """JSON-able values with numpy / torch scalars as floats (metrics.json was written with default=float)."""
    return json.loads(json.dumps(obj, default=float))
