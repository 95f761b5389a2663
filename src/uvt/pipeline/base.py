"""The stage graph's types: a ``Stage`` (what it needs, what keys it, how it is built), the
``StageResult`` it leaves and the ``Context`` the builders read upstream results from."""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from uvt.core.cache import ArtifactCache, cached_stage
from uvt.core.config import stage_key

# pretrain runs only when the config has a `pretrain` node (+pretrain=<name>); it needs none of the
# stages before it, and its key enters the policy's.
STAGE_ORDER = ("demos", "lam", "codes", "mvae", "targets", "pretrain", "policy")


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

    def path_of(self, name: str) -> Path | None:
        return self.results[name].path if name in self.results else None

    def codes_file(self) -> Path | None:
        if self.cfg.mvae.get("codes_file"):
            return Path(self.cfg.mvae.codes_file)
        p = self.path_of("codes")
        return p / "codes.npz" if p else None


@dataclass(frozen=True)
class Stage:
    name: str
    upstream: tuple[str, ...]                 # keyed on those of them that ran
    config: Callable[[DictConfig], Any]       # the subtree that changes its output
    build: Callable[[Context, Path, str], dict]   # (context, output dir, key) -> metrics
    version: str = "1"
    cached: bool = True       # False: built in the run directory every run (the policy)
    resumable: bool = False   # a cached builder that writes kill-safe pieces: a killed build continues
    artifact: str = ""        # the result path inside the output dir ("": the dir itself)
    # A stand-in for building (a user's own demos directory); None when the stage must be built.
    provided: Callable[[Context], StageResult | None] | None = None


def run_stage(ctx: Context, stage: Stage) -> StageResult:
    """Key ``stage`` from its config and the keys of its upstream stages in ``ctx.results``, then take
    it from the cache or build it (a stage that is not cached: in the run directory)."""
    if stage.provided is not None and (given := stage.provided(ctx)) is not None:
        return given
    upstream = {u: ctx.results[u].key for u in stage.upstream if u in ctx.results}
    key = stage_key(stage.name, stage.config(ctx.cfg), upstream, stage.version)
    t0 = time.time()
    if not stage.cached:
        metrics = stage.build(ctx, ctx.run_dir, key)
        return StageResult(stage.name, key, ctx.run_dir / stage.artifact, False, time.time() - t0, metrics)
    built: dict = {}

    def build(tmp: Path):
        built.update(stage.build(ctx, tmp, key) or {})
        (tmp / "stage_metrics.json").write_text(json.dumps(built, indent=2, default=float))

    force = stage.name in set(ctx.cfg.get("force") or [])
    art, hit = cached_stage(ctx.cache, stage.name, key, build, meta={"upstream": upstream}, force=force,
                            resumable=stage.resumable)
    metrics = built if not hit else json.loads((art.path / "stage_metrics.json").read_text())
    return StageResult(stage.name, key, art.path / stage.artifact, hit, time.time() - t0, metrics)
