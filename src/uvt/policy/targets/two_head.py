"""target=two_head: the action baseline plus a duplicated head that predicts the LAM code z_t
(N tokens x K classes) with cross-entropy; samples whose code is missing (code_valid False) are
left out of that term. Inference uses the action head only."""

from __future__ import annotations

import torch.nn.functional as F

from uvt.policy.targets.action import ActionTarget
from uvt.policy.targets.base import masked_mean, require_keys


class TwoHeadTarget(ActionTarget):
    name = "two_head"

    def __init__(self, *, chunk: int, action_dim: int, num_tokens: int | None = None,
                 codebook_size: int | None = None, code_weight: float = 1.0, **_unused):
        super().__init__(chunk=chunk, action_dim=action_dim)
        if not num_tokens or not codebook_size:
            raise ValueError("target 'two_head' needs the LAM's code layout: pass "
                             "lam_meta={'num_tokens': N, 'codebook_size': K} (from the codes artifact) to build_policy")
        self.num_tokens, self.codebook_size = int(num_tokens), int(codebook_size)
        self.code_weight = float(code_weight)
        self.code_head = None

    def attach(self, head) -> None:
        super().attach(head)
        self.code_head = head.make_aux((self.num_tokens, self.codebook_size))

    def loss(self, head, feats, batch, actions):
        require_keys(batch, ("codes", "code_valid"), self.name,
                     "attach the codes artifact to the DataModule (pipeline stage 'codes')")
        a = self.action_loss(head, feats, batch, actions)
        logits = self.code_head(feats)                                   # (B, N, K)
        codes = batch["codes"].long()
        if codes.shape[1:] != (self.num_tokens,):
            raise ValueError(f"batch codes have shape {tuple(codes.shape)}, the target expects (B, {self.num_tokens})")
        ce = F.cross_entropy(logits.float().transpose(1, 2), codes, reduction="none")  # (B, N)
        valid = batch["code_valid"].unsqueeze(-1)
        code_ce = masked_mean(ce, valid)
        acc = masked_mean((logits.argmax(-1) == codes).float(), valid)
        return {"loss": a + self.code_weight * code_ce, "action_loss": a, "code_ce": code_ce,
                "code_acc": acc.detach()}
