"""The published configurations of the real backbones, as transformers config objects.

* PaliGemma-3B-pt-224 (pi0 / pi0.5's VLM): ``PaliGemmaConfig`` with the three values of the model's
  config.json that its defaults do not have (SigLIP So400m MLP width 4304, not 4096; 257 216 tokens,
  not 257 152; the image token 257 152). The rest are the defaults: SigLIP So400m/14 at 224 px (27
  layers, width 1152, 256 image tokens), Gemma-2B (18 layers, width 2048, MLP 16 384, 8 heads, 1 KV head).
* Qwen2.5-0.5B (VLA-Adapter's LM): ``Qwen2Config`` with the values of the model's own config.json on
  the Hugging Face hub (Qwen2Config's defaults are a 7B model).
* SigLIP-B/16-224 (the Qwen backbone's vision tower): ``SiglipVisionConfig()``, whose defaults are
  that model (width 768, 12 layers, 16 px patches at 224 px).

``layers`` replaces the depth (``num_hidden_layers``) and nothing else, so a test can build every
real width, vocabulary and tokenizer in seconds; None keeps the published depth.
"""

from __future__ import annotations

from transformers import PaliGemmaConfig, Qwen2Config, SiglipVisionConfig

# Qwen/Qwen2.5-0.5B config.json (the architecture keys; dtype and token ids left to transformers).
QWEN25_0P5B = dict(hidden_size=896, intermediate_size=4864, num_hidden_layers=24, num_attention_heads=14,
                   num_key_value_heads=2, vocab_size=151936, max_position_embeddings=32768, rope_theta=1000000.0,
                   rms_norm_eps=1e-6, tie_word_embeddings=True, use_sliding_window=False, sliding_window=32768,
                   max_window_layers=24, hidden_act="silu", bos_token_id=151643, eos_token_id=151643)

# google/paligemma-3b-pt-224 config.json, where it differs from PaliGemmaConfig()'s defaults.
PALIGEMMA_3B_PT_224 = dict(vision_intermediate_size=4304, vocab_size=257216, image_token_id=257152)

MODELS = ("paligemma-3b-pt-224", "qwen2.5-0.5b", "siglip-base-patch16-224")


def _depth(layers: int | None) -> dict:
    if layers is None:
        return {}
    if int(layers) < 1:
        raise ValueError(f"layers must be >= 1 (or None for the published depth), got {layers}")
    return {"num_hidden_layers": int(layers)}


def paligemma_3b_pt_224(layers: int | None = None, vision_layers: int | None = None) -> PaliGemmaConfig:
    # PaliGemmaConfig's own sub-configs, edited: a vision/text dict would start from SigLIP's and
    # Gemma's generic defaults instead.
    cfg = PaliGemmaConfig(image_token_id=PALIGEMMA_3B_PT_224["image_token_id"])
    cfg.vision_config.intermediate_size = PALIGEMMA_3B_PT_224["vision_intermediate_size"]
    cfg.text_config.vocab_size = PALIGEMMA_3B_PT_224["vocab_size"]
    for key, value in _depth(layers).items():
        setattr(cfg.text_config, key, value)
    for key, value in _depth(vision_layers).items():
        setattr(cfg.vision_config, key, value)
    return cfg


def qwen25_0p5b(layers: int | None = None) -> Qwen2Config:
    kw = {**QWEN25_0P5B, **_depth(layers)}
    if layers is not None:
        kw["max_window_layers"] = kw["num_hidden_layers"]
    return Qwen2Config(**kw)


def siglip_base_patch16_224(layers: int | None = None) -> SiglipVisionConfig:
    return SiglipVisionConfig(**_depth(layers))


def published_config(name: str, layers: int | None = None):
    """The config of one of ``MODELS`` (PaliGemma: ``layers`` applies to both towers)."""
    if name == "paligemma-3b-pt-224":
        return paligemma_3b_pt_224(layers, layers)
    if name == "qwen2.5-0.5b":
        return qwen25_0p5b(layers)
    if name == "siglip-base-patch16-224":
        return siglip_base_patch16_224(layers)
    raise ValueError(f"unknown model {name!r}; known: {', '.join(MODELS)}")
