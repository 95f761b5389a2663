"""Quantile normalisation of actions (and proprio): per dimension q01/q99 -> [-1, 1], clipped.

This is the normalisation of the UVT release and of openpi's LIBERO configs. Statistics are plain
tensors so they can live in checkpoints that load with ``torch.load(weights_only=True)``.
"""

from __future__ import annotations

import numpy as np
import torch
from torch import nn


def quantile_stats(x: np.ndarray | torch.Tensor, low: float = 0.01, high: float = 0.99) -> dict[str, np.ndarray]:
    """Per-last-dimension quantiles of ``x`` (any leading shape). Returns {'q01', 'q99'} float32."""
    arr = x.detach().cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x)
    flat = arr.reshape(-1, arr.shape[-1]).astype(np.float64)
    if not np.isfinite(flat).all():
        raise ValueError("quantile_stats: input contains NaN or inf")
    return {"q01": np.quantile(flat, low, axis=0).astype(np.float32),
            "q99": np.quantile(flat, high, axis=0).astype(np.float32)}


class QuantileNormalizer(nn.Module):
    """Maps [q01, q99] to [-1, 1] per dimension, clipping outside. Dimensions with q01 == q99
    (e.g. an unused gripper) map to 0 and invert to their constant value."""

    def __init__(self, q01: np.ndarray | torch.Tensor, q99: np.ndarray | torch.Tensor, eps: float = 1e-6):
        super().__init__()
        q01 = torch.as_tensor(np.asarray(q01), dtype=torch.float32)
        q99 = torch.as_tensor(np.asarray(q99), dtype=torch.float32)
        if q01.shape != q99.shape or q01.ndim != 1:
            raise ValueError(f"QuantileNormalizer: q01 {tuple(q01.shape)} and q99 {tuple(q99.shape)} "
                             "must be equal 1-d shapes")
        self.register_buffer("q01", q01)
        self.register_buffer("q99", q99)
        self.eps = eps

    @classmethod
    def fit(cls, x, low: float = 0.01, high: float = 0.99) -> QuantileNormalizer:
        s = quantile_stats(x, low, high)
        return cls(s["q01"], s["q99"])

    @property
    def dim(self) -> int:
        return int(self.q01.shape[0])

    def _scale(self) -> torch.Tensor:
        return (self.q99 - self.q01).clamp_min(self.eps)

    def normalize(self, x: torch.Tensor) -> torch.Tensor:
        y = 2.0 * (x - self.q01) / self._scale() - 1.0
        y = torch.where((self.q99 - self.q01) > self.eps, y, torch.zeros_like(y))
        return y.clamp(-1.0, 1.0)

    def unnormalize(self, y: torch.Tensor) -> torch.Tensor:
        return (y.clamp(-1.0, 1.0) + 1.0) * 0.5 * self._scale() + self.q01

    def stats(self) -> dict[str, list[float]]:
        """Plain lists, for JSON metadata and hyperparameters."""
        return {"q01": self.q01.tolist(), "q99": self.q99.tolist()}
