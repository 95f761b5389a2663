"""Entry point: `python train.py +experiment=<name> [overrides]` (Hydra). See README.md."""

import hydra
from omegaconf import DictConfig, OmegaConf


@hydra.main(version_base="1.3", config_path="conf", config_name="train")
def main(cfg: DictConfig) -> None:
    # Resolve Hydra interpolations here so the pipeline sees plain values only.
    from uvt.pipeline import run

    run(OmegaConf.create(OmegaConf.to_container(cfg, resolve=True)))


if __name__ == "__main__":
    main()
