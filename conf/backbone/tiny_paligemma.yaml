# PaliGemma architecture (SigLIP vision + linear projector + Gemma LM) at toy width, random init, CPU-trainable.
_target_: uvt.policy.backbones.PaliGemmaBackbone
name: tiny_paligemma
pretrained_path: null        # null: build from the widths below
tokenizer:
  kind: word                 # word-level vocabulary trained on the dataset's instructions (saved in the checkpoint)
  max_length: 48
  lowercase: true
vision:                      # transformers SiglipVisionConfig kwargs
  hidden_size: 64
  intermediate_size: 128
  num_hidden_layers: 2
  num_attention_heads: 2
  image_size: 64             # camera frames are resized to this on the device
  patch_size: 16
text:                        # transformers GemmaConfig kwargs (vocab_size comes from the tokenizer)
  hidden_size: 96
  intermediate_size: 192
  num_hidden_layers: 4
  num_attention_heads: 3
  num_key_value_heads: 1
  head_dim: 32
freeze_vision: false
lora: null
attn_implementation: sdpa
