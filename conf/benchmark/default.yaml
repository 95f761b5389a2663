# @package _global_
# The benchmark scale every sweep runs at (sweeps/*.yaml select it with `override /benchmark: default`).
# This is the ONE place to change it. Calibrated in docs/results.md ("Calibration"): the action-only
# VLA-Adapter-like policy, trained on all five single-arm tasks (50 demos each, 64 px, two cameras),
# lands inside 20-80 % on Lift+Stack+Door at the early budget and clearly higher at the late one, as
# the paper's baseline does on LIBERO (79.7 % at 10k, 94.6 % at 100k). PickPlaceCan and
# NutAssemblyRound stay in the training data but are not evaluated: the calibration run scored 0 on
# them at every budget, and their long horizons cost half of the evaluation time.
#
# Composed after conf/train.yaml's own keys and before any +experiment / +sweep, so an experiment
# written before +sweep (e.g. +experiment=smoke) keeps its own, smaller scale.
benchmark:
  early_steps: 1000     # early budget (paper: 10k): evaluated mid-schedule, see docs/sweeps.md
  late_steps: 4000      # late budget (paper: 100k): where every sweep's policy training ends
upstream_seed: 0        # one LAM and one MVAE per config, shared by the policy seeds (as the paper trains the MVAE once)
data:
  tasks: null           # train on every task of the suite (single_arm: 5)
  demos_per_task: 50
policy:
  max_steps: ${benchmark.late_steps}
eval:
  tasks: [Lift, Stack, Door]
  trials_per_task: 10   # x 3 seeds = 30 episodes per task and method
  every_steps: ["${benchmark.early_steps}"]   # plus the evaluation at the end (eval.at_end) = late budget
