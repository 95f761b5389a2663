"""What every VLM backbone does: two camera views + proprio + instruction (+ a head's learnable
queries) -> one transformer sequence -> hidden states of every layer.

Sequence layout (B, S, H):  [view_0 patches | view_1 patches | proprio | text (padded) | queries]
Subclasses supply the vision tower, the text embeddings and the language model run.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch
import torch.nn.functional as F
from torch import Tensor, nn


@dataclass
class BackboneOutput:
    """hidden_states: num_layers + 1 tensors (B, S, H): the input embeddings, then each layer's output.
    mask: bool (B, S), False on text padding. vision/queries: slices of the sequence; proprio: index."""

    hidden_states: tuple[Tensor, ...]
    mask: Tensor
    vision: slice
    proprio: int
    queries: slice

    @property
    def final(self) -> Tensor:
        return self.hidden_states[-1]

    @property
    def prefix(self) -> slice:
        """Everything the head did not append (vision, proprio, text)."""
        return slice(0, self.queries.start)


def require_model_dir(path: str | None, key: str) -> Path:
    """A real backbone loads from a local transformers directory only (no hub access here)."""
    if not path:
        raise ValueError(f"backbone.{key} is not set: give a local directory written by save_pretrained "
                         f"(config.json + weights), e.g. backbone.{key}=/models/paligemma-3b-pt-224; "
                         f"nothing is downloaded from a model hub")
    p = Path(path).expanduser()
    if not (p / "config.json").is_file():
        raise FileNotFoundError(f"backbone.{key}={path} is not a transformers model directory (no config.json "
                                f"in it); point it at a folder saved with save_pretrained or a downloaded snapshot")
    return p


class VLMBackbone(nn.Module):
    """Shared sequence assembly. Subclasses set ``hidden_size``, ``num_layers``, ``image_size`` and
    ``patch_tokens`` and implement ``embed_images``, ``embed_text`` and ``run_lm``."""

    hidden_size: int
    num_layers: int
    image_size: int          # the vision tower's input resolution; camera frames are resized to it
    # SigLIP normalisation ((x - 0.5) / 0.5); a subclass with another tower overrides these.
    pixel_mean: tuple[float, float, float] = (0.5, 0.5, 0.5)
    pixel_std: tuple[float, float, float] = (0.5, 0.5, 0.5)

    def __init__(self, *, proprio_dim: int, num_views: int):
        super().__init__()
        if num_views < 1 or proprio_dim < 1:
            raise ValueError(f"backbone needs num_views >= 1 and proprio_dim >= 1, got {num_views}, {proprio_dim}")
        self.proprio_dim = int(proprio_dim)
        self.num_views = int(num_views)

    def _init_proprio(self) -> None:
        # Called by subclasses once hidden_size is known: normalised proprio -> one token.
        self.proprio_proj = nn.Linear(self.proprio_dim, self.hidden_size)
        self.register_buffer("_mean", torch.tensor(self.pixel_mean).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("_std", torch.tensor(self.pixel_std).view(1, 3, 1, 1), persistent=False)

    # --- to implement -------------------------------------------------------------------------
    def embed_images(self, pixels: Tensor) -> Tensor:
        """(N, 3, image_size, image_size) normalised float -> (N, n_patches, hidden_size)."""
        raise NotImplementedError

    def embed_text(self, ids: Tensor) -> Tensor:
        """(B, L) int64 -> (B, L, hidden_size)."""
        raise NotImplementedError

    def run_lm(self, embeds: Tensor, mask: Tensor, position_ids: Tensor, causal_from: int) -> tuple[Tensor, ...]:
        """Run the language model on ``embeds`` (B, S, H); tokens from ``causal_from`` on are the head's
        queries. Returns num_layers + 1 hidden states."""
        raise NotImplementedError

    # --- shared -------------------------------------------------------------------------------
    def preprocess(self, images: Tensor) -> Tensor:
        """uint8 (B, V, 3, H, W) -> normalised float (B*V, 3, s, s), on the images' device."""
        if images.dtype != torch.uint8 or images.ndim != 5 or images.shape[2] != 3:
            raise ValueError(f"images must be uint8 (B, V, 3, H, W), got {images.dtype} {tuple(images.shape)}")
        if images.shape[1] != self.num_views:
            raise ValueError(f"images have {images.shape[1]} views but the backbone was built for "
                             f"num_views={self.num_views} ([agentview, eye_in_hand])")
        x = images.flatten(0, 1).float().div_(255.0)
        if x.shape[-2:] != (self.image_size, self.image_size):
            x = F.interpolate(x, size=(self.image_size, self.image_size), mode="bilinear",
                              align_corners=False, antialias=True)
        return (x - self._mean) / self._std

    def forward(self, images: Tensor, proprio: Tensor, text_ids: Tensor, text_mask: Tensor,
                queries: Tensor | None = None) -> BackboneOutput:
        """images uint8 (B, V, 3, H, W); proprio normalised float (B, P); text_ids/text_mask (B, L);
        queries (Q, H) learnable embeddings appended at the end (or None)."""
        B = images.shape[0]
        # The residual stream stays in the weights' dtype (fp32 under bf16-mixed autocast).
        dtype = self.proprio_proj.weight.dtype
        vis = self.embed_images(self.preprocess(images).to(dtype)).to(dtype)   # (B*V, n, H)
        vis = vis.reshape(B, -1, vis.shape[-1])                                # views side by side
        prop = self.proprio_proj(proprio.to(dtype)).unsqueeze(1).to(dtype)     # (B, 1, H)
        txt = self.embed_text(text_ids).to(dtype)
        parts = [vis, prop, txt]
        n_q = 0 if queries is None else queries.shape[0]
        if n_q:
            parts.append(queries.to(dtype).unsqueeze(0).expand(B, -1, -1))
        embeds = torch.cat(parts, dim=1)
        mask = torch.ones(embeds.shape[:2], dtype=torch.bool, device=embeds.device)
        n_vis = vis.shape[1]
        mask[:, n_vis + 1:n_vis + 1 + txt.shape[1]] = text_mask.to(embeds.device, torch.bool)
        # Positions skip padding so a padded prompt sees the same positions as an unpadded one.
        position_ids = mask.long().cumsum(dim=1) - 1
        q_start = embeds.shape[1] - n_q
        hidden = self.run_lm(embeds, mask, position_ids, causal_from=q_start)
        return BackboneOutput(hidden_states=tuple(hidden), mask=mask, vision=slice(0, n_vis),
                              proprio=n_vis, queries=slice(q_start, embeds.shape[1]))


def freeze(module: nn.Module) -> None:
    for p in module.parameters():
        p.requires_grad_(False)


def add_lora(module: nn.Module, lora: dict | None) -> nn.Module:
    """Inject LoRA adapters (peft) into ``module`` in place and leave only them trainable there."""
    if not lora:
        return module
    from peft import LoraConfig, inject_adapter_in_model

    cfg = LoraConfig(r=int(lora.get("r", 16)), lora_alpha=float(lora.get("alpha", 2 * lora.get("r", 16))),
                     lora_dropout=float(lora.get("dropout", 0.0)),
                     target_modules=lora.get("target_modules", "all-linear"), bias="none")
    module = inject_adapter_in_model(cfg, module)
    for name, p in module.named_parameters():
        p.requires_grad_("lora_" in name)
    return module
