# @package _global_
# Flow-head screen (sweeps/flow_screen.yaml): UVT with u laid out as 8 tokens x 4 for the expert (default 1 x 32;
# the action target gives it k = 8 tokens).
defaults:
  - override /target: uvt
  - override /lam: univla_like
target:
  tokens: 8
variant:
  name: uvt_flow_tokens8
  target: uvt
  lam: univla_like
