"""target=action (the baseline): the head predicts the normalised chunk a_t (k x d) directly;
L1 for a regression head, flow matching over a_t for a flow head. Padded steps (and padded
action dimensions of a mixed-embodiment dataset) are masked."""

from __future__ import annotations

import torch
from torch import Tensor

from uvt.policy.backbones.base import BackboneOutput
from uvt.policy.targets.base import Target, action_weights, masked_mean, require_keys


class ActionTarget(Target):
    name = "action"

    def __init__(self, *, chunk: int, action_dim: int, **_unused):
        super().__init__(chunk=chunk, action_dim=action_dim)
        self.shape = (self.chunk, self.action_dim)

    def action_loss(self, head, feats: BackboneOutput, batch: dict, actions: Tensor) -> Tensor:
        require_keys(batch, ("actions", "action_mask"), self.name, "use the policy DataModule's batches")
        w = action_weights(batch)
        if head.kind == "flow":
            ft = head.flow_terms(feats, actions)
            return masked_mean((ft.v_hat - ft.v).pow(2), w)
        return masked_mean((head(feats) - actions).abs(), w)

    def loss(self, head, feats, batch, actions):
        a = self.action_loss(head, feats, batch, actions)
        return {"loss": a, "action_loss": a}

    def predict(self, head, feats, generator: torch.Generator | None = None, noise: Tensor | None = None) -> Tensor:
        return self.head_output(head, feats, generator, noise)
