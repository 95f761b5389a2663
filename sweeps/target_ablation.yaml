# @package _global_
# Paper Table III (LAM regularisation ablation, VLA-Adapter on LIBERO-Spatial): action-only baseline,
# two-head with each LAM, UVT; three seeds. 4 variants x 3 seeds = 12 jobs, each evaluated at the
# early and the late budget (conf/benchmark/default.yaml).
#   python train.py -m +sweep=target_ablation            (dry_run=true lists the jobs and their state)
# The variant group holds the non-cartesian points (target + LAM together): conf/variant/.
defaults:
  - /variant: uvt
  - override /benchmark: default
  - override /backbone: tiny_qwen      # the VLA-Adapter family, as in the paper's ablation
  - override /head: regression
  - _self_
run_name: target_ablation
# what every job of this sweep stands for (uvt.sweep.check_choices refuses a job that lost one)
sweep: {name: target_ablation, backbone: tiny_qwen, head: regression}
hydra:
  sweeper:
    params:
      variant: action,two_head_univla,two_head_villax,uvt
      seed: 0,1,2
