# @package _global_
# VLA-Adapter family: Qwen2-architecture backbone + bridge-attention regression head, target: two_head.
defaults:
  - override /backbone: tiny_qwen
  - override /head: regression
  - override /target: two_head
run_name: two_head_vla_adapter
