# pi0.5's action expert at its published size, for backbone=paligemma (PaliGemma-3B, 18 layers).
# openpi (src/openpi/models/gemma.py, get_config("gemma_300m"), "311M params"): width 1024, depth 18,
# mlp_dim 4096, num_heads 8, num_kv_heads 1, head_dim 256; one expert layer per Gemma-2B layer.
# uvt's expert blocks (uvt.policy.heads.flow_matching) differ from Gemma's in three ways, so this is the
# same width, depth, MLP width and head count, not the same block: head_dim = width / heads = 128 with
# full K/V per source (openpi: 256, one shared K/V head), a GELU MLP (openpi: gated GeLU, a third
# matrix), and adaLN-Zero on both norms (pi0.5: adaRMSNorm). Parameter count: docs/scaleout.md.
_target_: uvt.policy.heads.FlowMatchingHead
name: flow_matching_real
width: 1024                  # gemma_300m width
depth: 18                    # gemma_300m depth = PaliGemma-3B's Gemma layers: one expert block per layer
heads: 8                     # gemma_300m num_heads
mlp_ratio: 4                 # 4 x 1024 = gemma_300m mlp_dim 4096
num_steps: 10                # openpi's pi0 / pi0.5 sample_actions(num_steps=10)
time_beta: [1.5, 1.0]
time_min: 0.001
optim:                       # as conf/head/flow_matching.yaml (openpi's AdamW settings)
  lr: 3.0e-4
  backbone_lr_scale: 1.0
  weight_decay: 1.0e-10
  betas: [0.9, 0.95]
  eps: 1.0e-8
  warmup_steps: 100
  total_steps: null
  min_lr_ratio: 0.1
