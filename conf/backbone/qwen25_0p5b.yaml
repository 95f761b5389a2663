# Qwen2.5-0.5B LM (VLA-Adapter's) from a LOCAL directory + a SigLIP vision tower:
#   backbone.lm_path=/models/Qwen2.5-0.5B backbone.vision_path=/models/siglip-base-patch16-224
_target_: uvt.policy.backbones.QwenBackbone
name: qwen25_0p5b
lm_path: null                # required
vision_path: null            # a local SigLIP directory; null builds a random-init tower from `vision`
tokenizer:
  kind: pretrained           # AutoTokenizer from lm_path (or tokenizer.path)
  path: null
  max_length: 48
vision:                      # used only when vision_path is null (SigLIP-B/16-224 shape)
  hidden_size: 768
  intermediate_size: 3072
  num_hidden_layers: 12
  num_attention_heads: 12
  image_size: 224
  patch_size: 16
freeze_vision: false
lora:                        # VLA-Adapter trains the LM with LoRA rank 64
  r: 64
  alpha: 64
  dropout: 0.0
  target_modules: all-linear
attn_implementation: sdpa
