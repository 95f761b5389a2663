# Primary config: `python train.py +experiment=<name>` (see conf/experiment/).
# `experiment` is deliberately NOT in the defaults list, so `+experiment=X` appends it.
defaults:
  - paths: default
  - data: single_arm
  - lam: univla_like
  - mvae: release
  - backbone: tiny_paligemma
  - head: flow_matching
  - target: uvt
  - eval: standard
  - trainer: cpu
  - logger: csv
  - hydra: default
  - _self_
  - benchmark: null         # sweeps select benchmark/default (the benchmark scale); after _self_ to override it

run_name: default          # run dir = ${paths.output_dir}/${run_name}; the same name resumes
seed: 0
upstream_seed: null        # seed of the LAM and MVAE stages (null: seed); the benchmark fixes it to 0 so policy seeds share them
run_until: policy          # last stage to run: demos | lam | codes | mvae | targets | pretrain | policy
force: []                  # stage names to recompute even when cached
num_threads: null          # torch CPU threads (null: torch's default, one per core)
resume: auto               # auto: continue <run dir>/checkpoints/last.ckpt if present | true: require it | false: start over
dry_run: false             # print the job's state (done | partial | failed | todo) and stop; with -m: every job's (docs/sweeps.md)
rerun: false               # -m: run jobs again that finished with the same config (they are skipped otherwise)
objective: null            # a metrics key the job returns to an optimising sweeper (Optuna), e.g. policy/eval/single_arm/success

policy:
  max_steps: 4000
  val_every: 500           # optimiser steps between validation passes
  ckpt_every: 250          # steps between last.ckpt writes (what a killed run resumes from)
  limit_val_batches: 20
  optim: {}                # overrides of the head's optim block (lr, warmup_steps, ...)
  ema_decay: null          # e.g. 0.999: evaluate and save an EMA of the weights (Lightning's EMAWeightAveraging)
  init_from: null          # a policy.ckpt to start from (matching tensors); +pretrain=<name> builds one (docs/pretrain.md)
  augment: null            # image augmentation of training batches, e.g. {shift: 4} or {crop: 0.9} (docs/pretrain.md)

eval:                      # evaluation scenes match the collected data
  env_seed: ${data.seed}
  suite: ${data.suite}
  tasks: ${data.tasks}
  cameras: ${data.cameras}
  render_mode: ${data.render_mode}
  every_steps: [1000, 2000]  # evaluated on the way too, so the printed result shows the policy learning
