# @package _global_
# pi0.5 family: PaliGemma-architecture backbone + flow-matching action expert, target: uvt.
defaults:
  - override /backbone: tiny_paligemma
  - override /head: flow_matching
  - override /target: uvt
run_name: uvt_pi05
