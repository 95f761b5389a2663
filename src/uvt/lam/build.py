"""Build a LAM from its plain config, and save / load it as a plain checkpoint
(``torch.load(weights_only=True)``: a state dict plus the config dict, nothing pickled)."""

from __future__ import annotations

import importlib
import os
from pathlib import Path

import torch

from uvt.core.config import plain_mapping
from uvt.core.fileio import atomic_path

from .models import LAM_CLASSES, LAMBase

CHECKPOINT_FORMAT = "uvt.lam/1"


def _resolve_class(target: str) -> type:
    if target in LAM_CLASSES:
        return LAM_CLASSES[target]
    module, _, name = target.rpartition(".")
    try:
        cls = getattr(importlib.import_module(module), name) if module else None
    except (ImportError, AttributeError):
        cls = None
    if not (isinstance(cls, type) and issubclass(cls, LAMBase)):
        raise ValueError(f"lam.model._target_={target!r} is not a LAM class; valid: "
                         f"{sorted('uvt.lam.models.' + k for k in LAM_CLASSES)} or a uvt.lam.models.LAMBase subclass")
    return cls


def build_lam(lam_cfg) -> LAMBase:
    """LAM from the ``lam`` config group: ``model`` ({_target_, ...constructor kwargs}), ``view_index``
    and ``frame_gap`` (recorded on the model)."""
    cfg = plain_mapping(lam_cfg, "LAM config")
    if "model" not in cfg or "_target_" not in (cfg["model"] or {}):
        raise ValueError(f"LAM config needs model._target_ (e.g. uvt.lam.models.FeatureLAM); got keys {sorted(cfg)}")
    kwargs = dict(cfg["model"])
    cls = _resolve_class(kwargs.pop("_target_"))
    try:
        lam = cls(**kwargs)
    except TypeError as e:
        raise ValueError(f"lam.model: {e}") from e
    lam.view_index = int(cfg.get("view_index", 0))
    lam.frame_gap = int(cfg.get("frame_gap", 8))
    if lam.frame_gap < 1:
        raise ValueError(f"lam.frame_gap must be >= 1, got {lam.frame_gap}")
    lam.name = str(cfg.get("name", type(lam).__name__))
    lam.config = cfg
    return lam


def save_lam(lam: LAMBase, path: str | os.PathLike) -> Path:
    """Atomic write of {format, config, state_dict}."""
    path = Path(path)
    with atomic_path(path) as tmp:
        torch.save({"format": CHECKPOINT_FORMAT, "config": lam.config,
                    "state_dict": {k: v.detach().cpu() for k, v in lam.state_dict().items()}}, tmp)
    return path


def load_lam(ckpt_path: str | os.PathLike, map_location: str | torch.device = "cpu") -> LAMBase:
    """The LAM saved by ``save_lam`` / ``train_lam``, in eval mode."""
    path = Path(ckpt_path)
    if not path.is_file():
        raise FileNotFoundError(f"LAM checkpoint not found: {path}")
    ckpt = torch.load(path, map_location=map_location, weights_only=True)
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise ValueError(f"{path}: not a uvt LAM checkpoint (expected format {CHECKPOINT_FORMAT!r})")
    lam = build_lam(ckpt["config"])
    lam.load_state_dict(ckpt["state_dict"])
    return lam.eval()
