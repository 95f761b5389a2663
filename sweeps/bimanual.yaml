# @package _global_
# The bimanual suite (docs/bimanual.md: TwoArmLift, TwoArmHandover, TwoArmPegInHole, the simulated
# counterparts of the paper's real dual-arm tasks): action vs UVT on the VLA-Adapter-like policy, at
# the benchmark's budgets, demos and trials. One LAM and one MVAE are trained on the bimanual demos
# (mixed 14-d and 12-d actions, padded: docs/data.md). 2 targets x 1 seed (0) = 2 jobs; seed=1,2 on the
# command line adds two seeds in new run dirs (seed=0 there would name new dirs and run seed 0 again).
#   python train.py -m +sweep=bimanual
defaults:
  - override /benchmark: default
  - override /data: bimanual
  - override /backbone: tiny_qwen
  - override /head: regression
  - _self_
run_name: bimanual
data:
  # agentview frames TwoArmHandover as the robot pedestals; frontview shows both arms and the objects
  # in all three tasks (docs/bimanual.md, "Cameras")
  cameras: [frontview, robot0_eye_in_hand]
eval:
  tasks: null           # every task of the suite (the benchmark's Lift/Stack/Door are single-arm)
# what every job of this sweep stands for (uvt.sweep.check_choices refuses a job that lost one)
sweep: {name: bimanual, backbone: tiny_qwen, head: regression}
hydra:
  sweeper:
    params:
      target: action,uvt
