# Qwen2-architecture LM + small SigLIP tower + MLP projector (VLA-Adapter's Prismatic family), toy width, random init.
_target_: uvt.policy.backbones.QwenBackbone
name: tiny_qwen
lm_path: null
vision_path: null
tokenizer:
  kind: word
  max_length: 48
  lowercase: true
vision:                      # SiglipVisionConfig kwargs
  hidden_size: 64
  intermediate_size: 128
  num_hidden_layers: 2
  num_attention_heads: 2
  image_size: 64
  patch_size: 16
text:                        # Qwen2Config kwargs (vocab_size comes from the tokenizer)
  hidden_size: 96
  intermediate_size: 192
  num_hidden_layers: 4
  num_attention_heads: 3
  num_key_value_heads: 1
  max_position_embeddings: 512
freeze_vision: false
lora: null
attn_implementation: sdpa
