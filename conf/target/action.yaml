# Baseline: the head predicts the normalised action chunk (k x d).
_target_: uvt.policy.targets.ActionTarget
name: action
