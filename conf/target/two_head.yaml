# Baseline + a duplicated head predicting the LAM code z_t (N x K) with cross-entropy (needs the codes artifact).
_target_: uvt.policy.targets.TwoHeadTarget
name: two_head
code_weight: 1.0
