# @package _global_
# pi0.5 family: PaliGemma-architecture backbone + flow-matching action expert, target: two_head.
defaults:
  - override /backbone: tiny_paligemma
  - override /head: flow_matching
  - override /target: two_head
run_name: two_head_pi05
