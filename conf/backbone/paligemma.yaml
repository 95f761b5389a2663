# A real PaliGemma (pi0 / pi0.5 use paligemma-3b-pt-224) from a LOCAL directory (no hub access):
#   backbone.pretrained_path=/models/paligemma-3b-pt-224   (saved with save_pretrained / a downloaded snapshot)
_target_: uvt.policy.backbones.PaliGemmaBackbone
name: paligemma
pretrained_path: null        # required
tokenizer:
  kind: pretrained           # AutoTokenizer from pretrained_path (or tokenizer.path)
  path: null
  max_length: 48
freeze_vision: false         # openpi fine-tunes everything
lora: null                   # e.g. {r: 16, alpha: 16, dropout: 0.0, target_modules: all-linear} on the Gemma LM
attn_implementation: sdpa
