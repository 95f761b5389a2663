# @package _global_
# The benchmark scale every sweep runs at (sweeps/*.yaml select it with `override /benchmark: default`).
# This is the ONE place to change it: the number of tasks and demos, the two step budgets of the
# paper's tables (10k / 100k on LIBERO, scaled here 1:10 to the policy's default 3000 steps) and the
# evaluation trials. For now it equals the defaults of a plain run, plus the early-budget evaluation.
#
# Composed after conf/train.yaml's own keys and before any +experiment / +sweep, so an experiment
# written before +sweep (e.g. +experiment=smoke) keeps its own, smaller scale.
benchmark:
  early_steps: 300      # early budget (paper: 10k): evaluated mid-schedule, see docs/sweeps.md
  late_steps: 3000      # late budget (paper: 100k): where every sweep's policy training ends
upstream_seed: 0        # one LAM and one MVAE per config, shared by the policy seeds (as the paper trains the MVAE once)
data:
  tasks: null           # null = every task of the suite (single_arm: 5)
  demos_per_task: 50
policy:
  max_steps: ${benchmark.late_steps}
eval:
  trials_per_task: 20
  every_steps: ["${benchmark.early_steps}"]   # plus the evaluation at the end (eval.at_end) = late budget
