# @package _global_
# The whole chain at toy size (what the tests run): a few Lift demos at 32 px, a few steps per stage.
defaults:
  - override /backbone: tiny_paligemma
  - override /head: flow_matching
  - override /target: uvt
  - override /eval: smoke
run_name: smoke
data:
  tasks: [Lift]
  demos_per_task: 4
  image_size: 32
  batch_size: 8
  train_fraction: 0.75
lam:
  max_steps: 30
  batch_size: 16
  metrics:
    max_samples: 256
    probe_folds: 2
mvae:
  max_steps: 60
  val_every: 30
  batch_size: 64
  loss:
    kl_ramp_steps: 20
eval:
  every_steps: []       # the 8-step policy is evaluated at the end only
policy:
  max_steps: 8
  val_every: 4
  ckpt_every: 4
  limit_val_batches: 2
  optim:
    warmup_steps: 2
