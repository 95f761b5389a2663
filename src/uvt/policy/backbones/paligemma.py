"""PaliGemma (SigLIP vision + linear projector + Gemma LM), the VLM of pi0 / pi0.5.

``pretrained_path`` null: a random-init model at the widths in ``vision`` / ``text`` (tiny_paligemma).
Otherwise ``PaliGemmaForConditionalGeneration.from_pretrained(pretrained_path)`` from a local directory.
The prefix (images, proprio, prompt) attends bidirectionally, the head's queries causally, as in
PaliGemma's prefix-LM and pi0.
"""

from __future__ import annotations

import torch
from torch import Tensor
from transformers import AutoConfig, PaliGemmaConfig, PaliGemmaForConditionalGeneration, PaliGemmaModel

from uvt.policy.backbones.base import VLMBackbone, add_lora, freeze, require_model_dir


class PaliGemmaBackbone(VLMBackbone):
    def __init__(self, *, proprio_dim: int, num_views: int, vocab_size: int | None = None,
                 pretrained_path: str | None = None, vision: dict | None = None, text: dict | None = None,
                 freeze_vision: bool = False, lora: dict | None = None, load_weights: bool = True,
                 attn_implementation: str = "sdpa"):
        super().__init__(proprio_dim=proprio_dim, num_views=num_views)
        if pretrained_path is None:
            if not vision or not text or vocab_size is None:
                raise ValueError("PaliGemmaBackbone without pretrained_path needs `vision` and `text` config dicts "
                                 "(see conf/backbone/tiny_paligemma.yaml) and the tokenizer's vocab_size")
            text = {"model_type": "gemma", **text, "vocab_size": int(vocab_size)}
            vision = {"model_type": "siglip_vision_model", **vision}
            cfg = PaliGemmaConfig(vision_config=vision, text_config=text, projection_dim=text["hidden_size"])
            cfg._attn_implementation = attn_implementation
            self.model = PaliGemmaModel(cfg)
        else:
            path = require_model_dir(pretrained_path, "pretrained_path")
            cfg = AutoConfig.from_pretrained(path, local_files_only=True)
            if cfg.model_type != "paligemma":
                raise ValueError(f"backbone.pretrained_path={pretrained_path} holds a {cfg.model_type!r} model, "
                                 f"not 'paligemma'; use conf/backbone/qwen25_0p5b.yaml for a Qwen LM")
            if load_weights:
                full = PaliGemmaForConditionalGeneration.from_pretrained(
                    path, local_files_only=True, dtype=torch.float32, attn_implementation=attn_implementation)
                self.model = full.model  # the LM head (tied to the embeddings) is not needed
            else:  # load_policy: the checkpoint's state dict supplies every weight
                cfg._attn_implementation = attn_implementation
                self.model = PaliGemmaModel(cfg)
        tc, vc = self.model.config.text_config, self.model.config.vision_config
        self.hidden_size = int(tc.hidden_size)
        self.num_layers = int(tc.num_hidden_layers)
        self.image_size = int(vc.image_size)
        self.vocab_size = int(tc.vocab_size)
        if freeze_vision:
            freeze(self.model.vision_tower)
        if lora:
            self.model.language_model = add_lora(self.model.language_model, lora)
        self._init_proprio()

    def embed_images(self, pixels: Tensor) -> Tensor:
        return self.model.get_image_features(pixels).pooler_output

    def embed_text(self, ids: Tensor) -> Tensor:
        return self.model.get_input_embeddings()(ids)

    def run_lm(self, embeds: Tensor, mask: Tensor, position_ids: Tensor, causal_from: int) -> tuple[Tensor, ...]:
        token_type = torch.zeros_like(position_ids)
        token_type[:, causal_from:] = 1  # 0 = bidirectional prefix, 1 = causal suffix
        out = self.model(inputs_embeds=embeds, attention_mask=mask.long(), position_ids=position_ids + 1,
                         token_type_ids=token_type, output_hidden_states=True, use_cache=False)
        return out.hidden_states
