# Villa-X-like latent action model: an inverse-dynamics head over conv features of (v_t, v_{t+k})
# emits N=4 tokens from a K=32 codebook; the decoder predicts the *pixels* of v_{t+k} from v_t and
# the codes (residual). Code: uvt.lam (docs/lam.md).
name: villax_like
frame_gap: ${oc.select:data.frame_gap,8}
max_steps: 5000                   # 9.5-10.5 min at 64 px on 1 thread of this CPU, 7-9 on 2 (docs/lam.md)
batch_size: 32
extract_batch_size: 256           # codes stage
view_index: 0                     # 0 = agentview, 1 = eye_in_hand
model:
  _target_: uvt.lam.models.PixelLAM
  image_size: ${oc.select:data.image_size,64}   # 32 * 2^m: 32, 64, 128, 256
  num_tokens: 4                   # N
  codebook_size: 32               # K
  code_dim: 32
  width: 32
  feat_dim: 64
  cond_channels: 16
  idm_input: features             # features (of the decoder's frame encoder) | pixels (stacked pair + difference)
  quantizer:
    kind: fsq                     # fsq (no codebook to collapse; best on the toy data, docs/lam.md) | vq
    levels: [8, 4]                # product = codebook_size
    # kind: vq takes instead: kmeans_init (true), kmeans_iters (10), decay (0.8),
    #   commitment_weight (0.25), dead_code_threshold_ratio (0.1: restart codes used < 10 % of the mean)
optim:
  lr: 1.0e-3
  weight_decay: 0.01
  betas: [0.9, 0.99]
  warmup_steps: 200
  min_lr_ratio: 0.1
  grad_clip: 1.0
train:
  language_stage_fraction: 0.0
  log_every_n_steps: 50
metrics:
  max_samples: 4096
  batch_size: 256
  probe_folds: 5
  ridge_alpha: 1.0
  action_clusters: 16
  min_usage: 0.5
