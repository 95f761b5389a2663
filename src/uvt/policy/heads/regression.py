"""VLA-Adapter-style regression head: learnable action queries ride through the backbone; a stack of
bridge-attention blocks reads, at every backbone layer, the queries' states (+ the proprio token's)
and the raw vision states, the latter through a learnable gate tanh(g) that starts closed (g = 0).
Output: one vector per sample of size prod(out_shape), returned as (B, *out_shape).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn

from uvt.policy.backbones.base import BackboneOutput
from uvt.policy.heads.layers import Attention, layer_schedule, mlp


class BridgeBlock(nn.Module):
    """Self-attention over the head's latents, cross-attention to [query states ; proprio state] and
    gated cross-attention to the raw vision states of one backbone layer; concatenated, merged, FFN."""

    def __init__(self, width: int, backbone_hidden: int, heads: int, mlp_ratio: int):
        super().__init__()
        self.norm = nn.LayerNorm(width)
        self.norm_aq = nn.LayerNorm(backbone_hidden)
        self.norm_raw = nn.LayerNorm(backbone_hidden)
        self.self_attn = Attention(width, heads, [width])
        self.aq_attn = Attention(width, heads, [backbone_hidden])
        self.raw_attn = Attention(width, heads, [backbone_hidden])
        self.gate = nn.Parameter(torch.zeros(1))  # VLA-Adapter: raw-feature branch enters gradually
        self.merge = nn.Linear(3 * width, width)
        self.norm_ffn = nn.LayerNorm(width)
        self.ffn = mlp(width, mlp_ratio)

    def forward(self, x: Tensor, aq: Tensor, raw: Tensor) -> Tensor:
        h = self.norm(x)
        a = torch.cat([self.self_attn(h, [h]),
                       self.aq_attn(h, [self.norm_aq(aq)]),
                       torch.tanh(self.gate) * self.raw_attn(h, [self.norm_raw(raw)])], dim=-1)
        x = x + self.merge(a)
        return x + self.ffn(self.norm_ffn(x))


class RegressionHead(nn.Module):
    kind = "regression"

    def __init__(self, *, backbone_hidden: int, backbone_layers: int, out_shape: tuple[int, int],
                 num_queries: int = 8, num_latents: int = 8, width: int = 64, heads: int = 4,
                 depth: int | None = None, mlp_ratio: int = 4, owns_queries: bool = True):
        super().__init__()
        if num_queries < 1 or num_latents < 1:
            raise ValueError(f"regression head needs num_queries >= 1 and num_latents >= 1, "
                             f"got {num_queries}, {num_latents}")
        self.config = dict(backbone_hidden=backbone_hidden, backbone_layers=backbone_layers, num_queries=num_queries,
                           num_latents=num_latents, width=width, heads=heads, depth=depth, mlp_ratio=mlp_ratio)
        self.out_shape = tuple(int(s) for s in out_shape)
        self.num_queries = num_queries
        # A duplicated (auxiliary) head reads the main head's query positions instead of adding its own.
        self.queries = nn.Parameter(torch.randn(num_queries, backbone_hidden) * 0.02) if owns_queries else None
        self.latents = nn.Parameter(torch.randn(num_latents, width) * 0.02)
        self.layers = layer_schedule(backbone_layers, depth)
        self.blocks = nn.ModuleList(BridgeBlock(width, backbone_hidden, heads, mlp_ratio) for _ in self.layers)
        self.norm = nn.LayerNorm(width)
        self.out = nn.Linear(num_latents * width, math.prod(self.out_shape))

    def forward(self, feats: BackboneOutput) -> Tensor:
        if feats.queries.stop - feats.queries.start != self.num_queries:
            raise ValueError(f"backbone output carries {feats.queries.stop - feats.queries.start} query tokens, "
                             f"the regression head expects {self.num_queries}")
        B = feats.mask.shape[0]
        x = self.latents.unsqueeze(0).expand(B, -1, -1)
        for block, layer in zip(self.blocks, self.layers):
            h = feats.hidden_states[layer]
            aq = torch.cat([h[:, feats.queries], h[:, feats.proprio:feats.proprio + 1]], dim=1)
            x = block(x, aq, h[:, feats.vision])
        return self.out(self.norm(x).flatten(1)).view(B, *self.out_shape)

    def make_aux(self, out_shape: tuple[int, int]) -> RegressionHead:
        """A duplicate of this head (same architecture, fresh weights) for an auxiliary output."""
        return RegressionHead(**self.config, out_shape=out_shape, owns_queries=False)
