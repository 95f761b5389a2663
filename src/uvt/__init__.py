"""uvt: Unified Visuomotor Targets for training vision-language-action robot policies."""

import os
from pathlib import Path

# OpenMP threads that finished a parallel region sleep instead of spinning (libgomp spins by default):
# a trainer's idle threads then leave the cores to the env workers and other jobs beside it
# (benchmarks/bench_contention.py). Read when torch first starts its thread pool, so set before that;
# an explicit setting wins.
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from omegaconf import OmegaConf  # noqa: E402

__version__ = "0.1.0"

# `${uvt.cwd:}`: the directory the command started in. Unlike `${hydra:runtime.cwd}` it resolves
# before Hydra has a job too, which the sweep directory of a multirun needs (conf/paths/default.yaml).
if not OmegaConf.has_resolver("uvt.cwd"):
    OmegaConf.register_new_resolver("uvt.cwd", os.getcwd)


def _dry_run_subdir(dry_run, output_dir) -> str | None:
    """``hydra.output_subdir``: ``.hydra``, except in a dry run over a job that has started (its
    ``status.json`` exists): a dry run only reads such a job and must not replace its saved config.
    Never-started points still get ``.hydra`` (``scripts/records_from_report.py --configs`` reads it)."""
    if dry_run and (Path(str(output_dir)) / "status.json").is_file():
        return None
    return ".hydra"


if not OmegaConf.has_resolver("uvt.dry_run_subdir"):
    OmegaConf.register_new_resolver("uvt.dry_run_subdir", _dry_run_subdir)
