# @package _global_
# UVT loss as the paper writes it (§III-D): L2 between predicted and target u_t, decode weight gamma = 0.5.
# The align loss is a regression-head choice (a flow head's loss is flow matching over u).
defaults:
  - override /target: uvt
target:
  align_loss: l2
  decode_weight: 0.5
variant:
  name: uvt_l2_paper
  target: uvt
  head: regression
