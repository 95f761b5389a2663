# @package _global_
# Decode-loss weight gamma of the UVT objective (target.decode_weight; paper 0.5, release 1.0):
# 5 jobs. One LAM and one MVAE for all of them: gamma is a policy setting, outside their cache keys.
#   python train.py -m +sweep=gamma
defaults:
  - override /benchmark: default
  - override /backbone: tiny_qwen
  - override /head: regression
  - override /target: uvt
  - _self_
run_name: gamma
# what every job of this sweep stands for (uvt.sweep.check_choices refuses a job that lost one)
sweep: {name: gamma, backbone: tiny_qwen, head: regression, target: uvt}
hydra:
  sweeper:
    params:
      target.decode_weight: 0,0.25,0.5,1,2
