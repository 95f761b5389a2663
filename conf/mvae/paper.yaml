# The paper's objective (§III-C): L_ACT + L_DYN + L_KL, unweighted, with the norms summed.
defaults:
  - release
  - _self_
name: paper
loss:
  action_weight: 1.0
  code_weight: 1.0
  kl_weight: 1.0
  kl_ramp_steps: 0
  reduction: sum
