# UniVLA-like latent action model (the default LAM for UVT). z_t = LAM(v_t, v_{t+k}): an inverse-
# dynamics head over features of both frames emits N=4 tokens from a K=16 codebook; the decoder
# predicts the *features* of v_{t+k} (EMA target encoder, stop-gradient) from v_t and the codes.
# Optional first stage: instruction-conditioned, task-irrelevant codes (frozen afterwards), as UniVLA.
# Code: uvt.lam (docs/lam.md). Frames t and t+k with k = data.frame_gap (default 8 = the chunk length).
name: univla_like
frame_gap: ${oc.select:data.frame_gap,8}
max_steps: 5000                   # 10-11.5 min at 64 px on 1 thread of this CPU, 8-9.5 on 2 (docs/lam.md)
batch_size: 32
extract_batch_size: 256           # codes stage
view_index: 0                     # camera in the batch's view order: 0 = agentview, 1 = eye_in_hand
model:
  _target_: uvt.lam.models.FeatureLAM
  image_size: ${oc.select:data.image_size,64}   # 32 * 2^m: 32, 64, 128, 256
  num_tokens: 4                   # N (the MVAE's code encoder reads N and K from the codes file)
  codebook_size: 16               # K
  code_dim: 32                    # C, width of a quantised token
  width: 32                       # conv width (first stage; later stages 2x)
  feat_dim: 64                    # feature space the decoder predicts in
  cond_channels: 16               # codes -> 8x8 conditioning map channels
  ema_decay: 0.99                 # target encoder = EMA of the online one; 0 = plain stop-gradient
  anchor_weight: 1.0              # pixel reconstruction of v_t from its features (keeps them informative)
  language_stage: false           # build the instruction-conditioned first stage
  language_tokens: 1
  language_codebook_size: 4
  text_dim: 64
  quantizer:
    kind: fsq                     # fsq (no codebook to collapse; best on the toy data, docs/lam.md) | vq
    levels: [4, 4]                # product = codebook_size
    # kind: vq takes instead: kmeans_init (true), kmeans_iters (10), decay (0.8),
    #   commitment_weight (0.25), dead_code_threshold_ratio (0.1: restart codes used < 10 % of the mean)
optim:
  lr: 1.0e-3
  weight_decay: 0.01
  betas: [0.9, 0.99]
  warmup_steps: 200
  min_lr_ratio: 0.1               # cosine decay to lr * min_lr_ratio at max_steps
  grad_clip: 1.0
train:
  language_stage_fraction: 0.0    # > 0 (with model.language_stage) = steps spent in the first stage
  log_every_n_steps: 50
metrics:                          # uvt.lam.metrics.lam_quality_metrics, run on the val split after training
  max_samples: 4096
  batch_size: 256
  probe_folds: 5
  ridge_alpha: 1.0
  action_clusters: 16
  min_usage: 0.5                  # codebook_usage below this fraction of K logs a collapse warning
