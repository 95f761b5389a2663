# VLA-Adapter-style head: learnable action queries + bridge attention over every backbone layer, L1 on actions.
_target_: uvt.policy.heads.RegressionHead
name: regression
num_queries: 8               # VLA-Adapter uses 64 with a 0.5B LM
num_latents: 8               # head tokens; their states are flattened into one output vector
width: 64
heads: 4
depth: null                  # null: one bridge block per backbone layer (as VLA-Adapter)
mlp_ratio: 4
optim:                       # AdamW, linear warm-up then cosine to lr * min_lr_ratio
  lr: 3.0e-4
  backbone_lr_scale: 1.0
  weight_decay: 0.0
  betas: [0.9, 0.95]
  eps: 1.0e-8
  warmup_steps: 100
  total_steps: null          # null: the trainer's max_steps
  min_lr_ratio: 0.1
