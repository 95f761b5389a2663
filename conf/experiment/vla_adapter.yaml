# @package _global_
# VLA-Adapter family: Qwen2-architecture backbone + bridge-attention regression head, target: action.
defaults:
  - override /backbone: tiny_qwen
  - override /head: regression
  - override /target: action
run_name: vla_adapter
