# @package _global_
# Flow-head screen (sweeps/flow_screen.yaml): UVT with u standardised per dimension (training mean / std).
defaults:
  - override /target: uvt
  - override /lam: univla_like
target:
  standardize: per_dim
variant:
  name: uvt_flow_std
  target: uvt
  lam: univla_like
