# @package _global_
# Paper Table I (training efficiency): VLA-Adapter vs UVT at the early and the late step budget, on
# the plain benchmark (LIBERO) and under perturbations (LIBERO-Plus): eval=perturbed reports both, the
# unperturbed baseline is its "none" column. 2 targets x 3 seeds = 6 jobs.
# Both budgets come from ONE run per point: it trains to benchmark.late_steps and evaluates at
# benchmark.early_steps on the way (eval.every_steps) and at the end. The early number is therefore
# taken mid-schedule (the cosine learning rate has not annealed yet): a conservative stand-in for a
# run whose schedule ends at the early budget (docs/sweeps.md).
#   python train.py -m +sweep=step_budget                (eval=standard drops the perturbed half)
defaults:
  - override /benchmark: default
  - override /backbone: tiny_qwen
  - override /head: regression
  - override /eval: perturbed
  - _self_
run_name: step_budget
# The perturbed evaluation is 7 conditions (none + 6 perturbations) x 3 tasks: 4 trials each keep it at 84
# episodes per budget (x 3 seeds = 12 per cell). The plain numbers at the benchmark's 10 trials come from
# target_ablation, whose action and uvt points are this sweep's policies.
eval:
  trials_per_task: 4
# what every job of this sweep stands for (uvt.sweep.check_choices refuses a job that lost one)
sweep: {name: step_budget, backbone: tiny_qwen, head: regression, eval: perturbed}
hydra:
  sweeper:
    params:
      target: action,uvt
      seed: 0,1,2
