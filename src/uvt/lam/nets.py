"""Small conv building blocks shared by the LAMs: everything meets on an 8x8 feature grid, so one
network works at 32, 64 (one stride-2 stage after the 4x4 patchify) and 128 px (two stages)."""

from __future__ import annotations

import math
import zlib

import torch
import torch.nn.functional as F
from torch import nn

GRID = 8   # spatial size of every feature map
PATCH = 4  # the first conv patchifies 4x4 (stride 4) and the pixel decoder un-patchifies (PixelShuffle):
           # full-resolution convolutions dominated the cost on CPU.


def num_stages(image_size: int) -> int:
    """Stride-2 stages between the patch grid (S/4) and the 8x8 grid; S must be 32 * 2^m."""
    m = math.log2(image_size / (GRID * PATCH)) if image_size > 0 else -1
    if m < 0 or m != int(m):
        raise ValueError(f"image_size={image_size}: must be 32 * 2^m (32, 64, 128, 256)")
    return int(m)


def _norm(ch: int) -> nn.GroupNorm:
    # GroupNorm, not BatchNorm: codes of a sample must not depend on the rest of its batch.
    return nn.GroupNorm(min(8, ch), ch)


class ConvEncoder(nn.Module):
    """(B, in_ch, S, S) -> (B, out_ch, 8, 8)."""

    def __init__(self, in_ch: int, width: int, out_ch: int, image_size: int):
        super().__init__()
        layers = [nn.Conv2d(in_ch, width, PATCH, stride=PATCH), _norm(width), nn.SiLU()]
        ch = width
        for _ in range(num_stages(image_size)):
            layers += [nn.Conv2d(ch, 2 * width, 3, stride=2, padding=1), _norm(2 * width), nn.SiLU()]
            ch = 2 * width
        layers += [nn.Conv2d(ch, 2 * width, 3, padding=1), _norm(2 * width), nn.SiLU(), nn.Conv2d(2 * width, out_ch, 1)]
        self.net = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


class PixelDecoder(nn.Module):
    """(B, in_ch, 8, 8) -> (B, out_ch, S, S). The last layer starts at zero, so a residual model
    starts as "nothing changes"."""

    def __init__(self, in_ch: int, width: int, image_size: int, out_ch: int = 3):
        super().__init__()
        ch = 2 * width
        layers = [nn.Conv2d(in_ch, ch, 3, padding=1), _norm(ch), nn.SiLU()]
        for _ in range(num_stages(image_size)):
            layers += [nn.ConvTranspose2d(ch, ch, 4, stride=2, padding=1), _norm(ch), nn.SiLU()]
        layers += [nn.Conv2d(ch, ch, 3, padding=1), _norm(ch), nn.SiLU()]
        last = nn.Conv2d(ch, out_ch * PATCH * PATCH, 3, padding=1)
        nn.init.zeros_(last.weight)
        nn.init.zeros_(last.bias)
        self.net = nn.Sequential(*layers, last, nn.PixelShuffle(PATCH))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.net(x)


class TokenHead(nn.Module):
    """(B, in_ch, 8, 8) -> (B, N, C): the N pre-quantisation latent-action tokens.

    Local motion features are pooled over space (mean and max) before the tokens are formed, so the
    codes say *how* things moved rather than *where* they ended up: an unpooled head can code an
    object's absolute future position, which decodes as well but is not an action."""

    def __init__(self, in_ch: int, hidden: int, num_tokens: int, code_dim: int):
        super().__init__()
        self.num_tokens, self.code_dim = num_tokens, code_dim
        self.conv = nn.Sequential(nn.Conv2d(in_ch, hidden, 3, padding=1), _norm(hidden), nn.SiLU(),
                                  nn.Conv2d(hidden, hidden, 3, padding=1), _norm(hidden), nn.SiLU())
        self.mlp = nn.Sequential(nn.Linear(2 * hidden, 2 * hidden), nn.SiLU(),
                                 nn.Linear(2 * hidden, num_tokens * code_dim))

    def forward(self, f: torch.Tensor) -> torch.Tensor:
        h = self.conv(f).flatten(2)
        pooled = torch.cat([h.mean(-1), h.amax(-1)], 1)
        return self.mlp(pooled).view(-1, self.num_tokens, self.code_dim)


class GridConditioner(nn.Module):
    """A flat vector (B, D) -> a conditioning map (B, out_ch, 8, 8), so codes can say *where* things move."""

    def __init__(self, in_dim: int, out_ch: int):
        super().__init__()
        self.out_ch = out_ch
        self.proj = nn.Linear(in_dim, out_ch * GRID * GRID)

    def forward(self, v: torch.Tensor) -> torch.Tensor:
        return self.proj(v.flatten(1)).view(-1, self.out_ch, GRID, GRID)


class InstructionEmbedding(nn.Module):
    """Bag of hashed words -> (B, dim). crc32, not hash(): Python's str hash is salted per process."""

    def __init__(self, dim: int, num_buckets: int = 1024):
        super().__init__()
        self.num_buckets = num_buckets
        self.bag = nn.EmbeddingBag(num_buckets, dim, mode="mean")

    def forward(self, instructions: list[str]) -> torch.Tensor:
        if not isinstance(instructions, (list, tuple)) or not all(isinstance(s, str) for s in instructions):
            raise ValueError("instruction: expected a list[str] (one instruction per sample)")
        ids, offsets = [], []
        for s in instructions:
            offsets.append(len(ids))
            words = s.lower().split() or [""]
            ids += [zlib.crc32(w.encode()) % self.num_buckets for w in words]
        dev = self.bag.weight.device
        return self.bag(torch.tensor(ids, device=dev), torch.tensor(offsets, device=dev))


def channel_layernorm(f: torch.Tensor) -> torch.Tensor:
    """LayerNorm over channels at every grid cell (no affine): fixes the scale of a feature space so a
    feature-prediction loss cannot be lowered by shrinking the features."""
    return F.layer_norm(f.permute(0, 2, 3, 1), (f.shape[1],)).permute(0, 3, 1, 2)
