# @package _global_
# Table III, last row: UVT, u_t fused from a_t and the UniVLA-like LAM's code (the release's LAM).
defaults:
  - override /target: uvt
  - override /lam: univla_like
variant:
  name: uvt
  target: uvt
  lam: univla_like
