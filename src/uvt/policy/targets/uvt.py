"""target=uvt (the paper, §III-D): the head predicts u_t in R^D (D from the MVAE); a trainable action
decoder g_a, initialised as an exact copy of the MVAE's action decoder, maps the prediction to the
normalised chunk.

  L = L_align(u_hat, u) + gamma * L1(g_a(u_hat), a)

L_align: L2 (paper) or L1 (authors' release) for a regression head; the flow-matching loss over u for a
flow head, whose u_hat is the one-step clean estimate x_t - t * v_hat. ``decode_grad_to_policy`` False
detaches u_hat, so the decode term trains g_a only. Samples without a target (uvt_valid False) are
left out of both terms.

Two options exist for the flow head (docs/policy.md, "UVT on the flow-matching head"):
* ``standardize``: the head works on (u - shift) / scale, with training-set statistics of u (per_dim:
  mean and std of each dimension; global: one std, no shift, as latent diffusion scales its latents);
  the statistics live in the target's config, so a checkpoint carries them, and are undone before g_a.
* ``decode_time``: which flow times t the decode term sees. Its input x_hat = x_t - t * v_hat is mostly
  noise near t = 1: ``all`` (the default), ``one_minus_t`` (weight 1 - t), or ``below`` (only t <
  ``decode_t_max``).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor, nn

from uvt.policy.targets.base import Target, action_weights, masked_mean, require_keys

STANDARDIZE = ("none", "per_dim", "global")
DECODE_TIME = ("all", "one_minus_t", "below")


def u_statistics(u: np.ndarray, mode: str) -> tuple[list[float], list[float]]:
    """(shift, scale) for ``standardize=mode`` from the valid training rows ``u`` (S, D)."""
    if mode not in STANDARDIZE[1:]:
        raise ValueError(f"standardize={mode!r} has no statistics; valid: {list(STANDARDIZE[1:])}")
    u = np.asarray(u, dtype=np.float64)
    if u.ndim != 2 or u.shape[0] < 2:
        raise ValueError(f"u statistics need >= 2 rows of shape (S, D), got {u.shape}")
    if mode == "per_dim":
        shift, scale = u.mean(0), u.std(0)
    else:
        shift, scale = np.zeros(u.shape[1]), np.full(u.shape[1], u.std())
    return [float(x) for x in shift], [float(x) for x in np.maximum(scale, 1e-6)]


class UVTTarget(Target):
    name = "uvt"

    def __init__(self, *, chunk: int, action_dim: int, latent_dim: int | None = None,
                 decoder: nn.Module | None = None, align_loss: str | None = None, decode_weight: float = 0.5,
                 decode_loss: str = "l1", decode_grad_to_policy: bool = True, tokens: int = 1,
                 standardize: str = "none", u_shift: list[float] | None = None, u_scale: list[float] | None = None,
                 decode_time: str = "all", decode_t_max: float = 0.5, **_unused):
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
        if standardize not in STANDARDIZE:
            raise ValueError(f"target.standardize must be one of {list(STANDARDIZE)}, got {standardize!r}")
        if decode_time not in DECODE_TIME:
            raise ValueError(f"target.decode_time must be one of {list(DECODE_TIME)}, got {decode_time!r}")
        if not 0.0 < float(decode_t_max) <= 1.0:
            raise ValueError(f"target.decode_t_max must be in (0, 1], got {decode_t_max}")
        self.latent_dim = int(latent_dim)
        shift, scale = np.zeros(self.latent_dim), np.ones(self.latent_dim)
        if standardize != "none":
            if u_shift is None or u_scale is None:
                raise ValueError(f"target.standardize={standardize!r} needs u_shift and u_scale (build_policy computes "
                                 f"them from the targets artifact: pass u_train)")
            shift, scale = np.asarray(u_shift, dtype=np.float64), np.asarray(u_scale, dtype=np.float64)
            if shift.shape != (self.latent_dim,) or scale.shape != (self.latent_dim,) or (scale <= 0).any():
                raise ValueError(f"u_shift / u_scale must be {self.latent_dim} values (scale > 0), got "
                                 f"{shift.shape} / {scale.shape}")
        self.standardize = standardize
        self.register_buffer("u_shift", torch.as_tensor(shift, dtype=torch.float32))
        self.register_buffer("u_scale", torch.as_tensor(scale, dtype=torch.float32))
        self.decode_time, self.decode_t_max = decode_time, float(decode_t_max)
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

    def decode(self, x: Tensor) -> Tensor:
        """The head's output x (B, T, c), in its (possibly standardised) units -> normalised chunk (B, k, d)."""
        u = x.flatten(1) * self.u_scale.to(x.dtype) + self.u_shift.to(x.dtype)
        return self.decoder(u).view(-1, self.chunk, self.action_dim)

    def head_units(self, u: Tensor) -> Tensor:
        """u (B, D) -> what the head predicts (B, T, c)."""
        return ((u - self.u_shift.to(u.dtype)) / self.u_scale.to(u.dtype)).view(-1, *self.shape)

    def decode_weights(self, t: Tensor) -> Tensor:
        """Per-sample weight (B, 1, 1) of the decode term at flow time t (B,)."""
        if self.decode_time == "one_minus_t":
            w = 1.0 - t
        elif self.decode_time == "below":
            w = (t < self.decode_t_max).to(t.dtype)
        else:
            w = torch.ones_like(t)
        return w.view(-1, 1, 1)

    def loss(self, head, feats, batch, actions):
        require_keys(batch, ("uvt", "uvt_valid", "action_mask"), self.name,
                     "attach the targets artifact to the DataModule (pipeline stage 'targets')")
        u = batch["uvt"].to(actions.dtype)
        if u.shape[1:] != (self.latent_dim,):
            raise ValueError(f"batch uvt has shape {tuple(u.shape)}, the MVAE's latent_dim is {self.latent_dim}")
        u = self.head_units(u)
        valid = batch["uvt_valid"].view(-1, 1, 1)
        weight = torch.ones_like(valid, dtype=actions.dtype)
        if head.kind == "flow":
            ft = head.flow_terms(feats, u)
            align, u_hat = masked_mean((ft.v_hat - ft.v).pow(2), valid), ft.x_hat
            weight = self.decode_weights(ft.t)
        else:
            u_hat = head(feats)
            err = u_hat - u
            align = masked_mean(err.pow(2) if self.align_loss == "l2" else err.abs(), valid)
        a_hat = self.decode(u_hat if self.decode_grad_to_policy else u_hat.detach())
        derr = a_hat - actions
        derr = derr.abs() if self.decode_loss == "l1" else derr.pow(2)
        mask = (action_weights(batch) & valid).to(derr.dtype) * weight
        dec = (derr * mask).sum() / mask.expand_as(derr).sum().clamp_min(1.0)
        return {"loss": align + self.decode_weight * dec, "align_loss": align, "decode_loss": dec}

    def predict(self, head, feats, generator: torch.Generator | None = None, noise: Tensor | None = None) -> Tensor:
        return self.decode(self.head_output(head, feats, generator, noise))
