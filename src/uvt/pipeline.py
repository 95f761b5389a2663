"""The stage graph: demos -> lam -> codes -> mvae -> targets -> policy (+ eval) -> report.

Each stage is cached by ``uvt.cache`` (key = its config subtree + upstream keys + code version), so a
multirun ablation reuses upstream work. ``run(cfg)`` takes the composed config as plain values and
reads no Hydra globals but the run mode (``uvt.stages.check_launch`` refuses a local multirun with
DDP); it writes ``<run dir>/metrics.json`` with the final metrics and the keys of the stages it used.
"""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from uvt import stages as S
from uvt.cache import ArtifactCache, cached_stage, stage_key
from uvt.fileio import write_text_atomic

log = logging.getLogger(__name__)

STAGE_ORDER = ("demos", "lam", "codes", "mvae", "targets", "policy")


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
    upstream: tuple[str, ...]
    config: Callable[[DictConfig], Any]
    build: Callable[[Context, Path], dict]
    version: str = "1"
    resumable: bool = False     # builder writes kill-safe pieces; a killed build continues


STAGES: dict[str, Stage] = {
    "demos": Stage("demos", (), S.demos_config, lambda c, out: S.build_demos(c.cfg, out), resumable=True),
    "lam": Stage("lam", ("demos",), S.lam_config, lambda c, out: S.build_lam(c.cfg, out, c.path_of("demos"))),
    "codes": Stage("codes", ("lam",), S.lam_config, lambda c, out: S.build_codes(
        c.cfg, out, c.path_of("demos"), c.path_of("lam"), c.results["lam"].metrics)),
    "mvae": Stage("mvae", ("demos", "codes"), S.mvae_config, lambda c, out: S.build_mvae(
        c.cfg, out, c.path_of("demos"), c.codes_file())),
    "targets": Stage("targets", ("mvae",), S.mvae_config, lambda c, out: S.build_targets(
        c.cfg, out, c.path_of("mvae"), c.path_of("demos"), c.codes_file())),
}


def plan(cfg: DictConfig) -> list[str]:
    """The stages this config needs, in order, up to ``run_until``."""
    if cfg.run_until not in STAGE_ORDER:
        raise ValueError(f"run_until={cfg.run_until!r}; valid stages: {list(STAGE_ORDER)}")
    if cfg.mvae.get("source") == "synthetic":
        needed = ["mvae", "targets"]
    else:
        target = cfg.target.name if "target" in cfg else "uvt"
        codes = [] if cfg.mvae.get("codes_file") else ["lam", "codes"]
        needed = {"action": ["demos"], "two_head": ["demos", "lam", "codes"],
                  "uvt": ["demos", *codes, "mvae", "targets"]}[target] + ["policy"]
    cut = STAGE_ORDER.index(cfg.run_until)
    return [s for s in needed if STAGE_ORDER.index(s) <= cut]


def _external_demos(ctx: Context) -> StageResult | None:
    """A user-supplied demos directory (``data.demos_dir``) stands in for the collection stage."""
    d = ctx.cfg.data.get("demos_dir") if "data" in ctx.cfg else None
    if not d:
        return None
    return StageResult("demos", S.external_demos_key(d), Path(d), True, 0.0, {"external": str(d)})


def run_stage(ctx: Context, stage: Stage) -> StageResult:
    if stage.name == "demos" and (ext := _external_demos(ctx)) is not None:
        return ext
    upstream = {u: ctx.results[u].key for u in stage.upstream if u in ctx.results}
    key = stage_key(stage.name, stage.config(ctx.cfg), upstream, stage.version)
    t0 = time.time()
    built: dict = {}

    def build(tmp: Path):
        built.update(stage.build(ctx, tmp) or {})
        (tmp / "stage_metrics.json").write_text(json.dumps(built, indent=2, default=float))

    force = stage.name in set(ctx.cfg.get("force") or [])
    art, hit = cached_stage(ctx.cache, stage.name, key, build, meta={"upstream": upstream}, force=force,
                            resumable=stage.resumable)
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
    cfg = S.rank_config(cfg)  # DDP/multirun checks; DDP ranks > 0 take upstream stages from the cache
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
        if name == "policy":
            from uvt.policy_stage import run_policy

            res = run_policy(ctx)
        else:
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
    }
    if not S.is_global_zero():  # DDP ranks > 0 ran the same stages: rank 0 alone prints and writes
        return summary
    print_stage_table(results)
    table = summary["metrics"].get("policy/eval_table")
    if table and Path(table).is_file():
        print(f"\nevaluation ({table}):\n" + Path(table).read_text())
    print(f"outputs: {run_dir}")
    write_text_atomic(run_dir / "metrics.json", json.dumps(summary, indent=2, default=float))
    log.info("metrics: %s", run_dir / "metrics.json")
    return summary
