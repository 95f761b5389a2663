paths:
  root_dir: ${uvt.cwd:}
  output_dir: ${paths.root_dir}/outputs
  cache_dir: ${oc.env:UVT_CACHE,${paths.root_dir}/.cache/uvt}
  run_dir: ${hydra:runtime.output_dir}
data:
  suite: single_arm
  format: hdf5
  demos_dir: null
  tasks:
  - Lift
  - Door
  demos_per_task: 50
  image_size: 64
  cameras:
  - agentview
  - robot0_eye_in_hand
  chunk: 8
  frame_gap: 8
  seed: 0
  workers: null
  train_fraction: 0.9
  batch_size: 32
  num_workers: 0
  key_map: null
  feature_map: null
  render_mode: standard
lam:
  name: univla_like
  frame_gap: ${oc.select:data.frame_gap,8}
  max_steps: 5000
  batch_size: 32
  extract_batch_size: 256
  view_index: 0
  model:
    _target_: uvt.lam.models.FeatureLAM
    image_size: ${oc.select:data.image_size,64}
    num_tokens: 4
    codebook_size: 16
    code_dim: 32
    width: 32
    feat_dim: 64
    cond_channels: 16
    ema_decay: 0.99
    anchor_weight: 1.0
    language_stage: false
    language_tokens: 1
    language_codebook_size: 4
    text_dim: 64
    quantizer:
      kind: fsq
      levels:
      - 4
      - 4
  optim:
    lr: 0.001
    weight_decay: 0.01
    betas:
    - 0.9
    - 0.99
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
mvae:
  name: release
  source: dataset
  codes_file: null
  model:
    latent_dim: 32
    hidden: 256
    depth: 2
    logvar_bias_action: -2.0
    logvar_bias_code: 1.0
    learn_alpha: true
    init_log_alpha: 0.0
  loss:
    action_weight: 1.0
    code_weight: 0.5
    kl_weight: 0.01
    kl_ramp_steps: 2000
    reduction: mean
    sample_latent: true
  optim:
    lr: 0.001
    min_lr: 1.0e-05
    weight_decay: 0.0
  batch_size: 256
  max_steps: 10000
  val_every: 500
  val_fraction: 0.1
  synthetic:
    num_demos: 128
    steps: 60
    chunk: 8
    action_dim: 7
    num_tokens: 4
    codebook_size: 16
    code_noise: 0.05
backbone:
  _target_: uvt.policy.backbones.PaliGemmaBackbone
  name: tiny_paligemma
  pretrained_path: null
  tokenizer:
    kind: word
    max_length: 48
    lowercase: true
  vision:
    hidden_size: 64
    intermediate_size: 128
    num_hidden_layers: 2
    num_attention_heads: 2
    image_size: 64
    patch_size: 16
  text:
    hidden_size: 96
    intermediate_size: 192
    num_hidden_layers: 4
    num_attention_heads: 3
    num_key_value_heads: 1
    head_dim: 32
  freeze_vision: false
  lora: null
  attn_implementation: sdpa
head:
  _target_: uvt.policy.heads.FlowMatchingHead
  name: flow_matching
  width: 64
  depth: 4
  heads: 4
  mlp_ratio: 4
  num_steps: 10
  time_beta:
  - 1.5
  - 1.0
  time_min: 0.001
  optim:
    lr: 0.0003
    backbone_lr_scale: 1.0
    weight_decay: 1.0e-10
    betas:
    - 0.9
    - 0.95
    eps: 1.0e-08
    warmup_steps: 100
    total_steps: null
    min_lr_ratio: 0.1
target:
  _target_: uvt.policy.targets.UVTTarget
  name: uvt
  align_loss: null
  decode_weight: 0.5
  decode_loss: l1
  decode_grad_to_policy: true
  tokens: 1
  standardize: none
  decode_time: all
  decode_t_max: 0.5
eval:
  enabled: true
  name: standard
  suite: ${data.suite}
  tasks: ${data.tasks}
  trials_per_task: 20
  seed: 1000
  env_seed: ${data.seed}
  workers: null
  max_steps: null
  execute_steps: null
  temporal_ensemble: false
  ensemble_decay: 0.01
  image_size: null
  cameras: ${data.cameras}
  controller: OSC_POSE
  render_mode: ${data.render_mode}
  perturbations: null
  video: true
  episode_timeout_s: 600
  progress: true
  every_steps:
  - 2000
  at_end: true
  fast_dev_max_steps: 5
trainer:
  accelerator: cpu
  devices: 1
  precision: 32-true
  deterministic: true
  enable_progress_bar: true
logger:
  name: csv
  log_every_n_steps: 10
  flush_every_n_steps: 100
  lr_monitor: true
  progress: auto
  progress_every_n_steps: null
  wandb: null
run_name: flow_screen
seed: 0
upstream_seed: 0
run_until: policy
force: []
num_threads: 1
resume: auto
dry_run: false
rerun: false
objective: null
policy:
  max_steps: 4000
  val_every: 500
  ckpt_every: 250
  limit_val_batches: 20
  optim: {}
  ema_decay: null
  init_from: null
  augment: null
variant:
  name: uvt
  target: uvt
  lam: univla_like
sweep:
  name: flow_screen
  backbone: tiny_paligemma
  head: flow_matching
