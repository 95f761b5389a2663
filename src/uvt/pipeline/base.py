"""The stage graph's types: a ``Stage`` (what it needs, what keys it, how it is built), the
``StageResult`` it leaves and the ``Context`` the builders read upstream results from."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from omegaconf import DictConfig

from uvt.core.cache import ArtifactCache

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
    upstream: tuple[str, ...]                 # keyed on those of them that ran
    config: Callable[[DictConfig], Any]       # the subtree that changes its output
    build: Callable[[Context, Path, str], dict]   # (context, output dir, key) -> metrics
    version: str = "1"
    cached: bool = True       # False: built in the run directory every run (the policy)
    resumable: bool = False   # a cached builder that writes kill-safe pieces: a killed build continues
    artifact: str = ""        # the result path inside the output dir ("": the dir itself)
    # A stand-in for building (a user's own demos directory); None when the stage must be built.
    provided: Callable[[Context], StageResult | None] | None = None
