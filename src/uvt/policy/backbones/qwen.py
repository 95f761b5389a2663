"""Qwen2-architecture LM + SigLIP vision tower + 2-layer GELU MLP projector: the Prismatic-style VLM
family that VLA-Adapter builds on (its release pairs Qwen2.5-0.5B with DINOv2+SigLIP; one SigLIP tower
here).

``lm_path`` / ``vision_path`` null: random init at the widths in ``text`` / ``vision`` (tiny_qwen).
Otherwise each is loaded with ``from_pretrained`` from a local directory. Attention is causal, with
the head's queries last, as in VLA-Adapter.
"""

from __future__ import annotations

import torch
from torch import Tensor, nn
from transformers import AutoConfig, AutoModel, Qwen2Config, Qwen2Model, SiglipVisionConfig, SiglipVisionModel

from uvt.policy.backbones.base import VLMBackbone, add_lora, freeze, require_model_dir


def _vision_tower(vision_path: str | None, vision: dict | None, load_weights: bool, attn: str) -> SiglipVisionModel:
    if vision_path is None:
        if not vision:
            raise ValueError("QwenBackbone needs backbone.vision_path (a local SigLIP directory) or a `vision` "
                             "config dict for a random-init tower (see conf/backbone/tiny_qwen.yaml)")
        return SiglipVisionModel(SiglipVisionConfig(**vision, attn_implementation=attn))
    path = require_model_dir(vision_path, "vision_path")
    if not load_weights:
        cfg = AutoConfig.from_pretrained(path, local_files_only=True)
        cfg = getattr(cfg, "vision_config", cfg)  # a full SigLIP (text + vision) directory
        cfg._attn_implementation = attn
        return SiglipVisionModel(cfg)
    return SiglipVisionModel.from_pretrained(path, local_files_only=True, dtype=torch.float32,
                                             attn_implementation=attn)


def _language_model(lm_path: str | None, text: dict | None, vocab_size: int | None, load_weights: bool,
                    attn: str) -> nn.Module:
    if lm_path is None:
        if not text or vocab_size is None:
            raise ValueError("QwenBackbone without lm_path needs a `text` config dict (see "
                             "conf/backbone/tiny_qwen.yaml) and the tokenizer's vocab_size")
        return Qwen2Model(Qwen2Config(**{**text, "vocab_size": int(vocab_size)}, attn_implementation=attn))
    path = require_model_dir(lm_path, "lm_path")
    if not load_weights:
        cfg = AutoConfig.from_pretrained(path, local_files_only=True)
        cfg._attn_implementation = attn
        # from_config builds in the directory's saved dtype (bf16 for Qwen2.5's release); the weights
        # from the checkpoint are fp32, as the load_weights path gives them.
        return AutoModel.from_config(cfg).to(torch.float32)
    # AutoModel on a *ForCausalLM directory gives the base decoder (no LM head), which is all we need.
    return AutoModel.from_pretrained(path, local_files_only=True, dtype=torch.float32, attn_implementation=attn)


class QwenBackbone(VLMBackbone):
    def __init__(self, *, proprio_dim: int, num_views: int, vocab_size: int | None = None,
                 lm_path: str | None = None, vision_path: str | None = None, text: dict | None = None,
                 vision: dict | None = None, freeze_vision: bool = False, lora: dict | None = None,
                 load_weights: bool = True, attn_implementation: str = "sdpa"):
        super().__init__(proprio_dim=proprio_dim, num_views=num_views)
        self.vision_tower = _vision_tower(vision_path, vision, load_weights, attn_implementation)
        self.lm = _language_model(lm_path, text, vocab_size, load_weights, attn_implementation)
        lc, vc = self.lm.config, self.vision_tower.config
        self.hidden_size = int(lc.hidden_size)
        self.num_layers = int(lc.num_hidden_layers)
        self.image_size = int(vc.image_size)
        self.vocab_size = int(lc.vocab_size)
        # Prismatic's "gelu-mlp" projector from vision width to LM width.
        self.projector = nn.Sequential(nn.Linear(vc.hidden_size, self.hidden_size), nn.GELU(),
                                       nn.Linear(self.hidden_size, self.hidden_size))
        if freeze_vision:
            freeze(self.vision_tower)
        if lora:
            self.lm = add_lora(self.lm, lora)
        self._init_proprio()

    def embed_images(self, pixels: Tensor) -> Tensor:
        return self.projector(self.vision_tower(pixel_values=pixels).last_hidden_state)

    def embed_text(self, ids: Tensor) -> Tensor:
        return self.lm.get_input_embeddings()(ids)

    def run_lm(self, embeds: Tensor, mask: Tensor, position_ids: Tensor, causal_from: int) -> tuple[Tensor, ...]:
        out = self.lm(inputs_embeds=embeds, attention_mask=mask.long(), position_ids=position_ids,
                      output_hidden_states=True, use_cache=False)
        return out.hidden_states
