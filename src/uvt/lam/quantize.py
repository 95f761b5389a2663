"""Token quantisers for LAMs, on top of vector-quantize-pytorch, behind one small interface.

Plain VQ is known to collapse to one or two codes on toy data. The default is FSQ (finite scalar quantisation:
each token is projected to a few scalars rounded to fixed levels, so there is no codebook to
collapse; on the toy data its codes were also the most action-like, docs/lam.md); the alternative is
VQ with k-means initialisation (from the first training batch) and EMA dead-code restarts. Both map
(B, N, C) token vectors to indices in [0, K) and back.
"""

from __future__ import annotations

import math

import torch
from torch import nn
from vector_quantize_pytorch import FSQ, VectorQuantize

QUANTIZER_KINDS = ("fsq", "vq")
# Options each kind accepts (anything else in the config is an error, not silently ignored).
KIND_OPTIONS = {"fsq": ("levels",),
                "vq": ("kmeans_init", "kmeans_iters", "decay", "commitment_weight", "dead_code_threshold_ratio")}


class CodeQuantizer(nn.Module):
    """forward(x (B, N, C)) -> (quantized (B, N, C), indices int64 (B, N), aux loss scalar)."""

    def __init__(self, kind: str, dim: int, codebook_size: int, *, kmeans_init: bool = True,
                 kmeans_iters: int = 10, decay: float = 0.8, commitment_weight: float = 0.25,
                 dead_code_threshold_ratio: float = 0.1, levels: list[int] | None = None):
        super().__init__()
        if kind not in QUANTIZER_KINDS:
            raise ValueError(f"quantizer.kind={kind!r}: valid choices are {QUANTIZER_KINDS}")
        if codebook_size < 2:
            raise ValueError(f"codebook_size must be >= 2, got {codebook_size}")
        self.kind = kind
        self.dim = int(dim)
        self.codebook_size = int(codebook_size)
        if kind == "vq":
            self.vq = VectorQuantize(dim=dim, codebook_size=codebook_size, kmeans_init=kmeans_init,
                                     kmeans_iters=kmeans_iters, decay=decay,
                                     commitment_weight=commitment_weight,
                                     dead_code_threshold_ratio=dead_code_threshold_ratio)
        else:
            levels = list(levels) if levels is not None else _default_fsq_levels(codebook_size)
            if math.prod(levels) != codebook_size:
                raise ValueError(f"quantizer.levels={levels} give {math.prod(levels)} codes, "
                                 f"but codebook_size K={codebook_size}")
            # FSQ needs preserve_symmetry for levels of 2 (the library asserts otherwise).
            self.fsq = FSQ(levels=levels, dim=dim, preserve_symmetry=any(lv == 2 for lv in levels))

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        if x.ndim != 3 or x.shape[-1] != self.dim:
            raise ValueError(f"quantizer input: expected (B, N, {self.dim}), got {tuple(x.shape)}")
        if self.kind == "vq":
            q, idx, loss = self.vq(x)
            return q, idx.long(), loss.reshape(())
        q, idx = self.fsq(x)
        return q, idx.long(), x.new_zeros(())

    @property
    def initialised(self) -> bool:
        """False for a VQ whose k-means init (first training batch) has not run yet."""
        return self.kind != "vq" or bool(self.vq._codebook.initted)

    def indices_to_codes(self, indices: torch.Tensor) -> torch.Tensor:
        """(B, N) int64 -> (B, N, C) quantised vectors (the same vectors forward returns in eval)."""
        if self.kind == "vq":
            return self.vq.get_output_from_indices(indices)
        return self.fsq.indices_to_codes(indices)


def _default_fsq_levels(codebook_size: int) -> list[int]:
    """Levels >= 3 whose product is K where possible (16 -> [4, 4], 32 -> [8, 4]); else K itself."""
    for a in range(int(math.isqrt(codebook_size)), 2, -1):
        if codebook_size % a == 0 and codebook_size // a >= 3:
            return sorted([codebook_size // a, a], reverse=True)
    return [codebook_size]


def build_quantizer(cfg: dict | None, dim: int, codebook_size: int) -> CodeQuantizer:
    """Quantiser from a plain config dict ({'kind': 'fsq'|'vq', ...options}); None means FSQ defaults."""
    cfg = dict(cfg or {})
    kind = cfg.pop("kind", "fsq")
    if kind not in QUANTIZER_KINDS:
        raise ValueError(f"quantizer.kind={kind!r}: valid choices are {QUANTIZER_KINDS}")
    unknown = sorted(set(cfg) - set(KIND_OPTIONS[kind]))
    if unknown:
        raise ValueError(f"quantizer options {unknown} do not apply to kind={kind!r}; "
                         f"it takes {list(KIND_OPTIONS[kind])}")
    return CodeQuantizer(kind, dim, codebook_size, **cfg)


def code_histogram(indices: torch.Tensor, codebook_size: int) -> torch.Tensor:
    """Counts per code over all tokens: (K,) float."""
    return torch.bincount(indices.reshape(-1).long(), minlength=codebook_size).float()


def usage_and_perplexity(indices: torch.Tensor, codebook_size: int) -> tuple[float, float]:
    """Fraction of the K codes that occur, and exp(entropy) of the code distribution (1 = collapsed,
    K = uniform)."""
    counts = code_histogram(indices, codebook_size)
    p = counts / counts.sum().clamp_min(1.0)
    entropy = -(p[p > 0] * p[p > 0].log()).sum()
    return float((counts > 0).float().mean()), float(entropy.exp())
