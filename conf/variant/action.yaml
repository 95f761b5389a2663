# @package _global_
# Table III, row 1: the action-only baseline (the VLA predicts a_t).
# Variants are the non-cartesian points of a sweep: each one stands for several group choices at once
# (sweeps/target_ablation.yaml sweeps `variant=...`). `variant:` names them; uvt.sweep.check_choices
# fails a job whose composed config lost one of them to a config composed later.
defaults:
  - override /target: action
variant:
  name: action
  target: action
