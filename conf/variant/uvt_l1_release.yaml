# @package _global_
# UVT loss as the authors' release trains it: L1 between predicted and target u_t, decode weight 1.0.
defaults:
  - override /target: uvt
target:
  align_loss: l1
  decode_weight: 1.0
variant:
  name: uvt_l1_release
  target: uvt
  head: regression
