"""AdamW with linear warm-up then cosine decay, per-step (values come from the head's ``optim`` config)."""

from __future__ import annotations

import torch
from torch import nn

from uvt.core.schedule import warmup_cosine

DEFAULT_OPTIM = {"lr": 3e-4, "backbone_lr_scale": 1.0, "weight_decay": 0.0, "betas": (0.9, 0.95), "eps": 1e-8,
                 "warmup_steps": 100, "total_steps": None, "min_lr_ratio": 0.1}


def build_optimizer(backbone: nn.Module, rest: list[nn.Module], cfg: dict, total_steps: int):
    """Two parameter groups (backbone at lr * backbone_lr_scale, heads/targets at lr); frozen
    parameters are left out. Returns Lightning's optimiser dict."""
    c = {**DEFAULT_OPTIM, **(cfg or {})}
    unknown = set(c) - set(DEFAULT_OPTIM)
    if unknown:
        raise ValueError(f"unknown optim keys {sorted(unknown)}; known: {sorted(DEFAULT_OPTIM)}")
    trainable = lambda mods: [p for m in mods for p in m.parameters() if p.requires_grad]  # noqa: E731
    groups = [{"params": trainable([backbone]), "lr": c["lr"] * c["backbone_lr_scale"]},
              {"params": trainable(rest), "lr": c["lr"]}]
    groups = [g for g in groups if g["params"]]
    opt = torch.optim.AdamW(groups, lr=c["lr"], betas=tuple(c["betas"]), eps=c["eps"], weight_decay=c["weight_decay"])
    total = int(c["total_steps"] or total_steps)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, warmup_cosine(int(c["warmup_steps"]), total,
                                                                 float(c["min_lr_ratio"])))
    return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step", "frequency": 1}}
