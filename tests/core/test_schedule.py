"""The one warm-up + cosine lr schedule (uvt.core.schedule) gives the LAM, the MVAE and the policy
exactly the lr sequences of the three schedules it replaced (copied below as they were)."""

from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from uvt.core.schedule import warmup_cosine


def old_policy(warmup, total, min_ratio):           # uvt.policy.optim.warmup_cosine
    def fn(step):
        if step < warmup:
            return (step + 1) / warmup
        frac = min(1.0, (step - warmup) / max(1, total - warmup))
        return min_ratio + (1.0 - min_ratio) * 0.5 * (1.0 + math.cos(math.pi * frac))
    return fn


def old_lam(max_steps, warmup, floor):               # uvt.lam.module.LAMModule.configure_optimizers
    total = max(max_steps, warmup + 1)

    def factor(step):
        if step < warmup:
            return (step + 1) / warmup
        progress = min(1.0, (step - warmup) / max(1, total - warmup))
        return floor + (1.0 - floor) * 0.5 * (1.0 + math.cos(math.pi * progress))
    return factor


def old_mvae(max_steps, lr, min_lr):                 # uvt.mvae.module.MVAEModule.configure_optimizers
    total = max(1, int(max_steps))
    floor = min_lr / lr

    def cosine(step):
        p = min(1.0, step / total)
        return floor + (1 - floor) * 0.5 * (1 + math.cos(math.pi * p))
    return cosine


def lrs(sched_dict, steps: int) -> list[float]:
    """The lr of every group at each of ``steps`` optimiser steps, as Lightning steps the scheduler."""
    opt = sched_dict["optimizer"]
    sched = sched_dict["lr_scheduler"]["scheduler"]
    out = []
    for _ in range(steps):
        out.append([g["lr"] for g in opt.param_groups])
        opt.step()
        sched.step()
    return out


def expected(fn, base_lrs, steps):
    return [[lr * fn(s) for lr in base_lrs] for s in range(steps)]


@pytest.mark.parametrize("warmup,total,ratio", [(100, 4000, 0.1), (0, 50, 0.0), (2, 8, 0.1), (5, 5, 0.3),
                                                (10, 3, 0.5), (1, 1, 1.0)])
def test_the_function_equals_the_old_policy_schedule(warmup, total, ratio):
    new, old = warmup_cosine(warmup, total, ratio), old_policy(warmup, total, ratio)
    assert [new(s) for s in range(total + 20)] == [old(s) for s in range(total + 20)]


@pytest.mark.parametrize("max_steps,warmup,floor", [(30, 100, 0.1), (200, 20, 0.1), (1500, 100, 0.0), (5, 0, 0.2)])
def test_lam_lr_sequence_is_unchanged(max_steps, warmup, floor):
    from uvt.lam.module import LAMModule

    cfg = {"model": {"_target_": "uvt.lam.models.PixelLAM", "image_size": 32, "num_tokens": 4, "codebook_size": 8},
           "optim": {"lr": 1e-3, "warmup_steps": warmup, "min_lr_ratio": floor}}
    module = LAMModule(cfg, max_steps)
    steps = max_steps + 10
    assert lrs(module.configure_optimizers(), steps) == expected(old_lam(max_steps, warmup, floor), [1e-3], steps)


@pytest.mark.parametrize("max_steps,lr,min_lr", [(60, 1e-3, 1e-5), (3000, 3e-4, 3e-6), (1, 1e-3, 0.0)])
def test_mvae_lr_sequence_is_unchanged(max_steps, lr, min_lr):
    from uvt.mvae.module import MVAEModule

    module = MVAEModule({"chunk": 8, "action_dim": 7, "num_tokens": 4, "codebook_size": 16, "latent_dim": 8,
                         "hidden": 16}, {"q01": [-1.0] * 7, "q99": [1.0] * 7},
                        optim={"lr": lr, "min_lr": min_lr, "max_steps": max_steps})
    steps = max_steps + 10
    assert lrs(module.configure_optimizers(), steps) == expected(old_mvae(max_steps, lr, min_lr), [lr], steps)


@pytest.mark.parametrize("warmup,total,ratio,scale", [(2, 8, 0.1, 1.0), (100, 400, 0.1, 0.1), (0, 30, 0.0, 1.0)])
def test_policy_lr_sequence_is_unchanged(warmup, total, ratio, scale):
    from uvt.policy.optim import build_optimizer

    torch.manual_seed(0)
    cfg = {"lr": 3e-4, "warmup_steps": warmup, "min_lr_ratio": ratio, "backbone_lr_scale": scale}
    optim = build_optimizer(nn.Linear(2, 2), [nn.Linear(2, 2)], cfg, total_steps=total)
    steps = total + 10
    assert lrs(optim, steps) == expected(old_policy(warmup, total, ratio), [3e-4 * scale, 3e-4], steps)


def test_negative_warmup_is_refused():
    with pytest.raises(ValueError, match="warmup_steps must be >= 0"):
        warmup_cosine(-1, 10, 0.1)
