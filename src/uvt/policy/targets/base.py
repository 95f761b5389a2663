"""What a prediction target is: the shape the head emits, the training loss, and the way back to a
normalised action chunk at inference. A target drives the head through two calls:
regression heads ``head(feats) -> (B, T, c)``; flow heads ``head.flow_terms(feats, x)`` and
``head.sample(feats, generator)``.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from uvt.policy.backbones.base import BackboneOutput


def masked_mean(err: Tensor, mask: Tensor) -> Tensor:
    """Mean of ``err`` over the entries where ``mask`` (broadcast to err's shape) is True; 0 if none."""
    w = mask.to(err.dtype).expand_as(err)
    return (err * w).sum() / w.sum().clamp_min(1.0)


def action_weights(batch: dict) -> Tensor:
    """Which action entries count, broadcastable to (B, k, d): padded steps (action_mask) and, in a
    mixed-embodiment dataset, padded action dimensions (action_dim_mask, when present) are left out."""
    m = batch["action_mask"].unsqueeze(-1)
    if "action_dim_mask" in batch:
        m = m & batch["action_dim_mask"].unsqueeze(1)
    return m


def require_keys(batch: dict, keys: tuple[str, ...], target: str, fix: str) -> None:
    missing = [k for k in keys if k not in batch]
    if missing:
        raise KeyError(f"target '{target}' needs batch keys {missing}: {fix}")


class Target(nn.Module):
    name: str = "?"
    #: (T, c): the head's output layout
    shape: tuple[int, int]

    def __init__(self, *, chunk: int, action_dim: int):
        super().__init__()
        self.chunk, self.action_dim = int(chunk), int(action_dim)

    def attach(self, head: nn.Module) -> None:
        """Check the head can serve this target and build any auxiliary modules (fails at start-up)."""
        if getattr(head, "kind", None) not in ("regression", "flow"):
            raise ValueError(f"target '{self.name}' needs a head of kind 'regression' or 'flow', got "
                             f"{type(head).__name__} (kind={getattr(head, 'kind', None)!r})")
        if tuple(head.out_shape) != tuple(self.shape):
            raise ValueError(f"head emits {tuple(head.out_shape)} but target '{self.name}' needs {self.shape}")

    def loss(self, head: nn.Module, feats: BackboneOutput, batch: dict, actions: Tensor) -> dict[str, Tensor]:
        """``actions`` normalised (B, k, d). Returns named terms; 'loss' is the one to minimise."""
        raise NotImplementedError

    def predict(self, head: nn.Module, feats: BackboneOutput, generator: torch.Generator | None,
                noise: Tensor | None = None) -> Tensor:
        """Normalised action chunk (B, k, d). ``noise``: a flow head's initial noise, instead of a draw from
        ``generator``."""
        raise NotImplementedError

    @staticmethod
    def head_output(head: nn.Module, feats: BackboneOutput, generator: torch.Generator | None,
                    noise: Tensor | None = None) -> Tensor:
        return head.sample(feats, generator, noise) if head.kind == "flow" else head(feats)
