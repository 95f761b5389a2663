"""Entry point: `python train.py +experiment=<name> [overrides]` (Hydra). See README.md.

Sweeps: `python train.py -m +sweep=<name>` runs every point of sweeps/<name>.yaml (docs/sweeps.md);
each job goes through uvt.sweep.run_job (status.json, skip / resume, dry_run=true), then uvt.pipeline.run.
"""

import sys
from pathlib import Path

import hydra
from omegaconf import DictConfig

from uvt.sweep import check_sweep_plugins, register_sweeps

SWEEPS = Path(__file__).resolve().parent / "sweeps"
register_sweeps(SWEEPS)   # the config group `sweep` (+sweep=<name>), from any working directory


@hydra.main(version_base="1.3", config_path="conf", config_name="train")
def main(cfg: DictConfig):
    from uvt.sweep import run_job

    return run_job(cfg)


if __name__ == "__main__":
    check_sweep_plugins(sys.argv[1:], SWEEPS)
    main()
