"""target=uvt (the paper, §III-D): the head predicts u_t in R^D (D from the MVAE); a trainable action
decoder g_a, initialised as an exact copy of the MVAE's action decoder, maps the prediction to the
normalised chunk.

  L = L_align(u_hat, u) + gamma * L1(g_a(u_hat), a)

L_align: L2 (paper) or L1 (authors' release) for a regression head; the flow-matching loss over u for a
flow head, whose u_hat is the one-step clean estimate x_t - t * v_hat. ``decode_grad_to_policy`` False
detaches u_hat, so the decode term trains g_a only. Samples without a target (uvt_valid False) are
left out of both terms.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn

from uvt.policy.targets.base import Target, action_weights, masked_mean, require_keys


class UVTTarget(Target):
    name = "uvt"

    def __init__(self, *, chunk: int, action_dim: int, latent_dim: int | None = None,
                 decoder: nn.Module | None = None, align_loss: str | None = None, decode_weight: float = 0.5,
                 decode_loss: str = "l1", decode_grad_to_policy: bool = True, tokens: int = 1, **_unused):
        super().__init__(chunk=chunk, action_dim=action_dim)
        if decoder is None or latent_dim is None:
            raise ValueError("target 'uvt' needs the MVAE artifact: pass mvae_artifact=uvt.mvae.load_artifact(dir) "
                             "to build_policy (run the pipeline's mvae stage first)")
        if latent_dim % tokens:
            raise ValueError(f"target.tokens={tokens} must divide the MVAE latent_dim={latent_dim}")
        if align_loss not in (None, "l2", "l1"):
            raise ValueError(f"target.align_loss must be null, 'l2' or 'l1', got {align_loss!r}")
        if decode_loss not in ("l1", "l2"):
            raise ValueError(f"target.decode_loss must be 'l1' or 'l2', got {decode_loss!r}")
        self.latent_dim = int(latent_dim)
        self.shape = (int(tokens), self.latent_dim // int(tokens))
        self.decoder = decoder
        self.align_loss = align_loss
        self.decode_weight = float(decode_weight)
        self.decode_loss = decode_loss
        self.decode_grad_to_policy = bool(decode_grad_to_policy)

    def attach(self, head) -> None:
        super().attach(head)
        if head.kind == "flow" and self.align_loss is not None:
            raise ValueError(f"target.align_loss={self.align_loss!r} applies to regression heads; a flow head is "
                             f"trained with the flow-matching loss over u: set target.align_loss=null")
        if head.kind == "regression" and self.align_loss is None:
            self.align_loss = "l2"  # the paper's choice; the release's L1 is target.align_loss=l1

    def decode(self, u: Tensor) -> Tensor:
        """u (B, T, c) -> normalised chunk (B, k, d)."""
        return self.decoder(u.flatten(1)).view(-1, self.chunk, self.action_dim)

    def loss(self, head, feats, batch, actions):
        require_keys(batch, ("uvt", "uvt_valid", "action_mask"), self.name,
                     "attach the targets artifact to the DataModule (pipeline stage 'targets')")
        u = batch["uvt"].to(actions.dtype)
        if u.shape[1:] != (self.latent_dim,):
            raise ValueError(f"batch uvt has shape {tuple(u.shape)}, the MVAE's latent_dim is {self.latent_dim}")
        u = u.view(-1, *self.shape)
        valid = batch["uvt_valid"].view(-1, 1, 1)
        if head.kind == "flow":
            ft = head.flow_terms(feats, u)
            align, u_hat = masked_mean((ft.v_hat - ft.v).pow(2), valid), ft.x_hat
        else:
            u_hat = head(feats)
            err = u_hat - u
            align = masked_mean(err.pow(2) if self.align_loss == "l2" else err.abs(), valid)
        a_hat = self.decode(u_hat if self.decode_grad_to_policy else u_hat.detach())
        derr = a_hat - actions
        derr = derr.abs() if self.decode_loss == "l1" else derr.pow(2)
        dec = masked_mean(derr, action_weights(batch) & valid)
        return {"loss": align + self.decode_weight * dec, "align_loss": align, "decode_loss": dec}

    def predict(self, head, feats, generator: torch.Generator | None = None) -> Tensor:
        return self.decode(self.head_output(head, feats, generator))
