# @package _global_
# pi0.5 family: PaliGemma-architecture backbone + flow-matching action expert, target: action.
defaults:
  - override /backbone: tiny_paligemma
  - override /head: flow_matching
  - override /target: action
run_name: pi05
