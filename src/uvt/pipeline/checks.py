"""Checks that fail a run before any stage starts, naming the key and the problem: every path the
config names must exist (a missing codes file must not cost a demo collection first)."""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig

from uvt.pipeline.base import STAGE_ORDER


def check_paths(cfg: DictConfig) -> None:
    data = cfg.get("data") or {}
    demos_dir = data.get("demos_dir")
    if demos_dir and not Path(demos_dir).expanduser().is_dir():
        raise FileNotFoundError(f"data.demos_dir={demos_dir}: no such directory")
    fmt = data.get("format", "hdf5")
    if fmt not in ("hdf5", "lerobot"):
        raise ValueError(f"data.format={fmt!r}; valid: hdf5 | lerobot")
    if fmt == "lerobot" and not demos_dir and _planned(cfg) != ["demos"]:
        raise ValueError("data.format=lerobot reads a LeRobot dataset: set data.demos_dir=<dataset root> "
                         "(collection writes HDF5 demos, the default format)")
    mvae = cfg.get("mvae") or {}
    codes = mvae.get("codes_file")
    if codes and not Path(codes).expanduser().is_file():
        raise FileNotFoundError(f"mvae.codes_file={codes}: no such file (a codes .npz, see docs/mvae.md)")
    if cfg.get("backbone") is not None and "policy" in _planned(cfg):
        from uvt.policy.build import check_backbone_paths

        check_backbone_paths(cfg.backbone)


def _planned(cfg: DictConfig) -> list[str]:
    until = cfg.get("run_until", "policy")
    return list(STAGE_ORDER[: STAGE_ORDER.index(until) + 1]) if until in STAGE_ORDER else []
