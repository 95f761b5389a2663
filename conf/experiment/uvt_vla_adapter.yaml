# @package _global_
# VLA-Adapter family: Qwen2-architecture backbone + bridge-attention regression head, target: uvt.
defaults:
  - override /backbone: tiny_qwen
  - override /head: regression
  - override /target: uvt
run_name: uvt_vla_adapter
