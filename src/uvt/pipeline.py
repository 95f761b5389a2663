"""The stage graph: demos -> lam -> codes -> mvae -> targets -> policy (+ eval) -> report.

Each stage is cached by ``uvt.cache`` (key = its config subtree + upstream keys + code version), so a
multirun ablation reuses upstream work. ``run(cfg)`` takes the composed config as plain values and
never reads Hydra globals; it writes ``<run dir>/metrics.json`` with the final metrics and the keys
of the stages it used.
"""

from __future__ import annotations

import json
import logging
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

from uvt.cache import ArtifactCache, cached_stage, stage_key

log = logging.getLogger(__name__)

STAGE_ORDER = ("mvae", "targets")


@dataclass
class StageResult:
    name: str
    key: str
    path: Path
    hit: bool
    seconds: float
    metrics: dict = field(default_factory=dict)


@dataclass
class Context:
    cfg: DictConfig
    cache: ArtifactCache
    run_dir: Path
    results: dict[str, StageResult] = field(default_factory=dict)

    def key_of(self, name: str) -> str:
        return self.results[name].key

    def path_of(self, name: str) -> Path:
        return self.results[name].path


# --- stage definitions ---------------------------------------------------------------------

def _mvae_pairs(ctx: Context):
    """The (action chunk, code) pairs the MVAE trains on, and a config-like description of their origin."""
    from uvt.mvae.data import synthetic_pairs

    m = ctx.cfg.mvae
    if m.source == "synthetic":
        s = OmegaConf.to_container(m.synthetic, resolve=True)
        return synthetic_pairs(seed=int(ctx.cfg.seed), **s)
    raise ValueError(f"mvae.source={m.source!r} is not available yet in this build; valid: ['synthetic']")


def _mvae_config(ctx: Context) -> dict:
    m = OmegaConf.to_container(ctx.cfg.mvae, resolve=True)
    m.pop("name", None)
    return {"mvae": m, "seed": int(ctx.cfg.seed)}


def build_mvae(ctx: Context, out: Path) -> dict:
    from uvt.mvae.artifact import save_artifact, train_mvae

    m = ctx.cfg.mvae
    pairs = _mvae_pairs(ctx)
    train, val = pairs.split_by_demo(float(m.val_fraction), int(ctx.cfg.seed))
    trainer_kwargs = OmegaConf.to_container(ctx.cfg.trainer, resolve=True)
    module, metrics = train_mvae(
        train, val, OmegaConf.to_container(m.model, resolve=True), OmegaConf.to_container(m.loss, resolve=True),
        OmegaConf.to_container(m.optim, resolve=True), batch_size=int(m.batch_size), max_steps=int(m.max_steps),
        out_dir=out, seed=int(ctx.cfg.seed), trainer_kwargs=trainer_kwargs, val_every=int(m.val_every))
    save_artifact(out, module, metrics)
    # Lightning's own checkpoint dir is only needed during training.
    import shutil
    shutil.rmtree(out / "checkpoints", ignore_errors=True)
    return metrics


def build_targets(ctx: Context, out: Path) -> dict:
    import numpy as np

    from uvt.mvae.artifact import load_artifact, precompute_targets

    art = load_artifact(ctx.path_of("mvae"))
    pairs = _mvae_pairs(ctx)
    arrays = precompute_targets(art, pairs)
    tmp = out / "targets.npz"
    np.savez(tmp, **arrays)
    return {"targets": int(arrays["valid"].sum()), "masked": int((~arrays["valid"]).sum()),
            "latent_dim": int(arrays["u"].shape[1])}


@dataclass(frozen=True)
class Stage:
    name: str
    upstream: tuple[str, ...]
    config: Callable[[Context], Any]
    build: Callable[[Context, Path], dict]
    version: str = "1"


STAGES: dict[str, Stage] = {
    "mvae": Stage("mvae", (), _mvae_config, build_mvae, version="1"),
    "targets": Stage("targets", ("mvae",), _mvae_config, build_targets, version="1"),
}


def stages_for(run_until: str) -> list[str]:
    if run_until not in STAGE_ORDER:
        raise ValueError(f"run_until={run_until!r}; valid stages: {list(STAGE_ORDER)}")
    return list(STAGE_ORDER[: STAGE_ORDER.index(run_until) + 1])


def run_stage(ctx: Context, stage: Stage) -> StageResult:
    upstream = {u: ctx.key_of(u) for u in stage.upstream}
    key = stage_key(stage.name, stage.config(ctx), upstream, stage.version)
    t0 = time.time()
    built: dict = {}

    def build(tmp: Path):
        built.update(stage.build(ctx, tmp) or {})
        (tmp / "stage_metrics.json").write_text(json.dumps(built, indent=2, default=float))

    force = stage.name in set(ctx.cfg.get("force") or [])
    art, hit = cached_stage(ctx.cache, stage.name, key, build, meta={"upstream": upstream}, force=force)
    metrics = built if not hit else json.loads((art.path / "stage_metrics.json").read_text())
    return StageResult(stage.name, key, art.path, hit, time.time() - t0, metrics)


def print_stage_table(results: list[StageResult]) -> None:
    from rich.console import Console
    from rich.table import Table

    table = Table(title="uvt stages")
    for col in ("stage", "key", "status", "seconds"):
        table.add_column(col)
    for r in results:
        table.add_row(r.name, r.key, "cache hit" if r.hit else "computed", f"{r.seconds:.1f}")
    Console().print(table)


def run(cfg: DictConfig) -> dict:
    """Run every stage up to ``cfg.run_until``; return (and write) the run's metrics."""
    run_dir = Path(cfg.paths.run_dir)
    run_dir.mkdir(parents=True, exist_ok=True)
    cache = ArtifactCache(cfg.paths.cache_dir)
    removed = cache.clean_partial()
    if removed:
        log.info("removed %d partial artifact(s) left by a killed run", removed)
    ctx = Context(cfg, cache, run_dir)
    for name in stages_for(cfg.run_until):
        res = run_stage(ctx, STAGES[name])
        ctx.results[name] = res
        log.info("stage %-8s %s %s (%.1fs)", name, res.key, "cache hit" if res.hit else "computed", res.seconds)
    results = list(ctx.results.values())
    print_stage_table(results)
    summary = {
        "run_name": cfg.run_name,
        "seed": int(cfg.seed),
        "stages": {r.name: {"key": r.key, "path": str(r.path), "hit": r.hit, "seconds": round(r.seconds, 2)}
                   for r in results},
        "metrics": {f"{r.name}/{k}": v for r in results for k, v in r.metrics.items()},
    }
    tmp = run_dir / f".metrics.json.{os.getpid()}"
    tmp.write_text(json.dumps(summary, indent=2, default=float))
    os.replace(tmp, run_dir / "metrics.json")
    log.info("metrics: %s", run_dir / "metrics.json")
    return summary
