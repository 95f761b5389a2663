# pi0.5-style action expert: flow matching, adaptive-norm time conditioning, 10 Euler steps at inference.
_target_: uvt.policy.heads.FlowMatchingHead
name: flow_matching
width: 64
depth: 4                     # expert blocks, spread evenly over the backbone's layers
heads: 4
mlp_ratio: 4
num_steps: 10
time_beta: [1.5, 1.0]        # t ~ Beta(1.5, 1) * (1 - time_min) + time_min
time_min: 0.001
optim:
  lr: 3.0e-4
  backbone_lr_scale: 1.0
  weight_decay: 1.0e-10      # openpi's AdamW
  betas: [0.9, 0.95]
  eps: 1.0e-8
  warmup_steps: 100
  total_steps: null
  min_lr_ratio: 0.1
