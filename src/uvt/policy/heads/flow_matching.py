"""pi0.5-style flow-matching action expert.

A small transformer whose block i attends jointly to the backbone's prefix states of one layer and to
its own tokens (pi0's shared attention), with the flow time injected by adaptive norm (adaLN-Zero).
Training: t ~ Beta(1.5, 1) * 0.999 + 0.001, x_t = t * eps + (1 - t) * x, velocity target eps - x.
Inference: Euler from t = 1 (noise) to t = 0 in ``num_steps`` steps.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor, nn

from uvt.policy.backbones.base import BackboneOutput
from uvt.policy.heads.layers import AdaptiveNorm, Attention, layer_schedule, mlp, sinusoidal_time


class ExpertBlock(nn.Module):
    def __init__(self, width: int, backbone_hidden: int, heads: int, mlp_ratio: int):
        super().__init__()
        self.norm1 = AdaptiveNorm(width, width)
        self.prefix_norm = nn.LayerNorm(backbone_hidden)
        self.attn = Attention(width, heads, [backbone_hidden, width])
        self.norm2 = AdaptiveNorm(width, width)
        self.ffn = mlp(width, mlp_ratio)

    def forward(self, x: Tensor, cond: Tensor, prefix: Tensor, prefix_mask: Tensor) -> Tensor:
        h, gate = self.norm1(x, cond)
        x = x + gate * self.attn(h, [self.prefix_norm(prefix), h], [prefix_mask, None])
        h, gate = self.norm2(x, cond)
        return x + gate * self.ffn(h)


class ActionExpert(nn.Module):
    """Token stack (B, T, width) conditioned on a vector (B, width) and on the backbone's layers."""

    def __init__(self, *, backbone_hidden: int, backbone_layers: int, width: int, depth: int, heads: int,
                 mlp_ratio: int):
        super().__init__()
        self.layers = layer_schedule(backbone_layers, depth)
        self.blocks = nn.ModuleList(ExpertBlock(width, backbone_hidden, heads, mlp_ratio) for _ in self.layers)
        self.final_norm = AdaptiveNorm(width, width)

    def forward(self, x: Tensor, cond: Tensor, feats: BackboneOutput) -> Tensor:
        prefix_mask = feats.mask[:, feats.prefix]
        for block, layer in zip(self.blocks, self.layers):
            x = block(x, cond, feats.hidden_states[layer][:, feats.prefix], prefix_mask)
        return self.final_norm(x, cond)[0]


@dataclass
class FlowTerms:
    """What a target needs from one flow-matching training pass."""

    v_hat: Tensor   # predicted velocity (B, T, c)
    v: Tensor       # target velocity eps - x
    x_hat: Tensor   # one-step clean estimate x_t - t * v_hat
    t: Tensor       # the flow time of each sample (B,)


class FlowMatchingHead(nn.Module):
    kind = "flow"
    num_queries = 0
    queries = None  # conditions on the backbone's prefix directly; appends nothing to the sequence

    def __init__(self, *, backbone_hidden: int, backbone_layers: int, out_shape: tuple[int, int],
                 width: int = 64, depth: int = 4, heads: int = 4, mlp_ratio: int = 4, num_steps: int = 10,
                 time_beta: tuple[float, float] = (1.5, 1.0), time_min: float = 0.001):
        super().__init__()
        if num_steps < 1:
            raise ValueError(f"flow head num_steps must be >= 1, got {num_steps}")
        self.config = dict(backbone_hidden=backbone_hidden, backbone_layers=backbone_layers, width=width,
                           depth=depth, heads=heads, mlp_ratio=mlp_ratio)
        self.out_shape = tuple(int(s) for s in out_shape)
        T, c = self.out_shape
        self.num_steps = int(num_steps)
        self.time_beta = (float(time_beta[0]), float(time_beta[1]))
        self.time_min = float(time_min)
        self.width = width
        self.in_proj = nn.Linear(c, width)
        self.pos = nn.Parameter(torch.randn(T, width) * 0.02)
        self.time_mlp = nn.Sequential(nn.Linear(width, width), nn.SiLU(), nn.Linear(width, width))
        self.expert = ActionExpert(backbone_hidden=backbone_hidden, backbone_layers=backbone_layers, width=width,
                                   depth=depth, heads=heads, mlp_ratio=mlp_ratio)
        self.out = nn.Linear(width, c)

    def velocity(self, feats: BackboneOutput, x_t: Tensor, t: Tensor) -> Tensor:
        """x_t (B, T, c), t (B,) -> predicted velocity (B, T, c)."""
        cond = self.time_mlp(sinusoidal_time(t, self.width).to(x_t.dtype))
        h = self.in_proj(x_t) + self.pos
        return self.out(self.expert(h, cond, feats))

    def sample_time(self, batch: int, device: torch.device) -> Tensor:
        a = torch.tensor(self.time_beta[0], device=device)
        b = torch.tensor(self.time_beta[1], device=device)
        return torch.distributions.Beta(a, b).sample((batch,)) * (1.0 - self.time_min) + self.time_min

    def flow_terms(self, feats: BackboneOutput, x: Tensor) -> FlowTerms:
        """One training pass on clean targets x (B, T, c)."""
        t = self.sample_time(x.shape[0], x.device).to(x.dtype)
        eps = torch.randn_like(x)
        tt = t.view(-1, 1, 1)
        x_t = tt * eps + (1.0 - tt) * x
        v_hat = self.velocity(feats, x_t, t)
        return FlowTerms(v_hat=v_hat, v=eps - x, x_hat=x_t - tt * v_hat, t=t)

    @torch.no_grad()
    def sample(self, feats: BackboneOutput, generator: torch.Generator | None = None,
               noise: Tensor | None = None) -> Tensor:
        """Euler integration from noise (t = 1) to data (t = 0) -> (B, T, c). ``noise``: the initial noise
        (B, T, c) (``draw_noise``), instead of a draw from ``generator``."""
        B = feats.mask.shape[0]
        dtype = self.out.weight.dtype  # integrate in the weights' dtype (fp32 under autocast)
        if noise is None:
            x = self.draw_noise(B, generator, feats.mask.device)
        elif tuple(noise.shape) != (B, *self.out_shape):
            raise ValueError(f"noise must be {(B, *self.out_shape)} for this batch, got {tuple(noise.shape)}")
        else:
            x = noise.to(device=feats.mask.device, dtype=dtype)
        dt = 1.0 / self.num_steps
        for i in range(self.num_steps):
            t = torch.full((B,), 1.0 - i * dt, device=x.device, dtype=dtype)
            x = x - dt * self.velocity(feats, x, t).to(dtype)
        return x

    def draw_noise(self, batch: int, generator: torch.Generator | None, device: torch.device) -> Tensor:
        """The initial noise of ``batch`` samples, drawn from ``generator`` (what ``sample`` draws)."""
        return torch.randn((batch, *self.out_shape), generator=generator, device=device, dtype=self.out.weight.dtype)

    def make_aux(self, out_shape: tuple[int, int]) -> ExpertReadout:
        """A duplicate expert that reads out a deterministic output (e.g. code logits)."""
        return ExpertReadout(**self.config, out_shape=out_shape)


class ExpertReadout(nn.Module):
    """The flow head's expert architecture used deterministically: learnable tokens instead of noisy
    inputs, a learnable condition instead of the flow time. Serves the two-head target's code head."""

    kind = "regression"

    def __init__(self, *, backbone_hidden: int, backbone_layers: int, out_shape: tuple[int, int], width: int = 64,
                 depth: int = 4, heads: int = 4, mlp_ratio: int = 4):
        super().__init__()
        self.out_shape = tuple(int(s) for s in out_shape)
        T, c = self.out_shape
        self.tokens = nn.Parameter(torch.randn(T, width) * 0.02)
        self.cond = nn.Parameter(torch.zeros(width))
        self.expert = ActionExpert(backbone_hidden=backbone_hidden, backbone_layers=backbone_layers, width=width,
                                   depth=depth, heads=heads, mlp_ratio=mlp_ratio)
        self.out = nn.Linear(width, c)

    def forward(self, feats: BackboneOutput) -> Tensor:
        B = feats.mask.shape[0]
        x = self.tokens.unsqueeze(0).expand(B, -1, -1)
        return self.out(self.expert(x, self.cond.expand(B, -1), feats))
