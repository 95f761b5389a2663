# VLA-Adapter's bridge-attention policy at its published size, for backbone=qwen25_0p5b (Qwen2.5-0.5B).
# From VLA-Adapter's code (github.com/OpenHelix-Team/VLA-Adapter): prismatic/vla/constants.py
# NUM_TOKENS = 64 action queries, LIBERO NUM_ACTIONS_CHUNK = 8; prismatic/models/action_heads.py
# L1RegressionActionHead(input_dim=llm_dim, hidden_dim=llm_dim) -> MLPResNet(num_blocks=24, ...): one
# block per Qwen2.5-0.5B layer at the LM's width (896), 8 heads per block (MLPResNetBlock.num_heads),
# one token per chunk step, and a feed-forward of one dim x dim linear (+ ReLU).
# uvt's BridgeBlock (uvt.policy.heads.regression) keeps the three attention sources and the tanh gate;
# its feed-forward is two linears (width -> mlp_ratio x width -> width), so mlp_ratio 1 is the closest.
_target_: uvt.policy.heads.RegressionHead
name: regression_real
num_queries: 64              # VLA-Adapter NUM_TOKENS (ActionQuery tokens appended to the LM input)
num_latents: 8               # VLA-Adapter: one head token per chunk step (NUM_ACTIONS_CHUNK = 8 on LIBERO)
width: 896                   # VLA-Adapter hidden_dim = llm_dim (Qwen2.5-0.5B hidden_size)
heads: 8                     # VLA-Adapter MLPResNetBlock.num_heads
depth: null                  # one bridge block per backbone layer (VLA-Adapter: num_blocks = 24)
mlp_ratio: 1                 # VLA-Adapter's block FFN is dim -> dim
optim:                       # as conf/head/regression.yaml
  lr: 3.0e-4
  backbone_lr_scale: 1.0
  weight_decay: 0.0
  betas: [0.9, 0.95]
  eps: 1.0e-8
  warmup_steps: 100
  total_steps: null
  min_lr_ratio: 0.1
