# MVAE as in the authors' release (DESIGN.md, reference facts).
name: release
source: dataset            # dataset (demos + codes) | synthetic (generated in code, see synthetic:)
codes_file: null           # optional .npz of precomputed codes (docs/mvae.md); else the codes stage
model:
  latent_dim: 32           # d_u
  hidden: 256
  depth: 2
  logvar_bias_action: -2.0
  logvar_bias_code: 1.0
  learn_alpha: true
  init_log_alpha: 0.0
loss:
  action_weight: 1.0       # L1 on the normalised chunk
  code_weight: 0.5         # cross-entropy per code token
  kl_weight: 0.01          # beta, reached after the ramp
  kl_ramp_steps: 2000
  reduction: mean          # mean over features (release) | sum (the paper's norms)
  sample_latent: true      # decoders see a reparameterised sample during training
optim:
  lr: 1.0e-3
  min_lr: 1.0e-5
  weight_decay: 0.0
batch_size: 256
max_steps: 10000
val_every: 500
val_fraction: 0.1          # held-out demos (whole demos) for best-checkpoint selection
synthetic:                 # used when source == synthetic
  num_demos: 128
  steps: 60
  chunk: 8
  action_dim: 7
  num_tokens: 4
  codebook_size: 16
  code_noise: 0.05
