"""Building blocks shared by the policy heads: multi-source attention, adaptive norm, time embedding."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor, nn


def layer_schedule(num_backbone_layers: int, depth: int | None) -> list[int]:
    """Which backbone hidden state (index into ``hidden_states``, 1..L; 0 is the embeddings) feeds each
    head block: one block per layer when ``depth`` is None, else ``depth`` evenly spaced layers ending
    at the last one."""
    L = int(num_backbone_layers)
    if depth is None:
        return list(range(1, L + 1))
    if depth < 1:
        raise ValueError(f"head depth must be >= 1 (or null for one block per backbone layer), got {depth}")
    return [max(1, round((i + 1) * L / depth)) for i in range(depth)]


class Attention(nn.Module):
    """Queries from ``x``; keys/values from one or more sources, each with its own projection
    (so sources of different widths can be attended jointly in one softmax)."""

    def __init__(self, width: int, heads: int, source_dims: list[int]):
        super().__init__()
        if width % heads:
            raise ValueError(f"head width {width} must be divisible by heads={heads}")
        self.heads = heads
        self.q = nn.Linear(width, width)
        self.kv = nn.ModuleList(nn.Linear(d, 2 * width) for d in source_dims)
        self.o = nn.Linear(width, width)

    def _split(self, t: Tensor) -> Tensor:
        B, S, W = t.shape
        return t.view(B, S, self.heads, W // self.heads).transpose(1, 2)

    def forward(self, x: Tensor, sources: list[Tensor], masks: list[Tensor | None] | None = None) -> Tensor:
        """x (B, T, W); sources[i] (B, S_i, D_i); masks[i] bool (B, S_i), True = attend, or None."""
        B, T, W = x.shape
        keys, values, parts = [], [], []
        masks = masks if masks is not None else [None] * len(sources)
        for proj, src, m in zip(self.kv, sources, masks):
            k, v = proj(src).chunk(2, dim=-1)
            keys.append(k)
            values.append(v)
            parts.append(m if m is not None else torch.ones(src.shape[:2], dtype=torch.bool, device=src.device))
        k = self._split(torch.cat(keys, dim=1))
        v = self._split(torch.cat(values, dim=1))
        q = self._split(self.q(x))
        mask = torch.cat(parts, dim=1)[:, None, None, :]  # (B, 1, 1, S) broadcast over heads and queries
        out = F.scaled_dot_product_attention(q, k, v, attn_mask=mask)
        return self.o(out.transpose(1, 2).reshape(B, T, W))


def mlp(width: int, ratio: int) -> nn.Sequential:
    return nn.Sequential(nn.Linear(width, ratio * width), nn.GELU(approximate="tanh"), nn.Linear(ratio * width, width))


class AdaptiveNorm(nn.Module):
    """adaLN-Zero (DiT; pi0.5's adaRMSNorm): RMS-normalise, then scale/shift/gate from a condition
    vector. The modulation starts at zero, so every block begins as the identity."""

    def __init__(self, width: int, cond_dim: int):
        super().__init__()
        self.norm = nn.RMSNorm(width, elementwise_affine=False)
        self.mod = nn.Linear(cond_dim, 3 * width)
        nn.init.zeros_(self.mod.weight)
        nn.init.zeros_(self.mod.bias)

    def forward(self, x: Tensor, cond: Tensor) -> tuple[Tensor, Tensor]:
        scale, shift, gate = self.mod(cond).unsqueeze(1).chunk(3, dim=-1)
        return self.norm(x) * (1 + scale) + shift, gate


def sinusoidal_time(t: Tensor, width: int, min_period: float = 4e-3, max_period: float = 4.0) -> Tensor:
    """Sine-cosine embedding of flow time t in [0, 1] (B,) -> (B, width), periods as in openpi."""
    if width % 2:
        raise ValueError(f"time embedding width must be even, got {width}")
    frac = torch.linspace(0.0, 1.0, width // 2, device=t.device, dtype=torch.float32)
    period = min_period * (max_period / min_period) ** frac
    angle = t.float()[:, None] * (2 * math.pi / period)[None, :]
    return torch.cat([angle.sin(), angle.cos()], dim=-1)
