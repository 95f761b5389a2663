# @package _global_
# Table III, "w/ Villa-X head": the action head plus a duplicated head predicting the Villa-X-like LAM's code z_t.
defaults:
  - override /target: two_head
  - override /lam: villax_like
variant:
  name: two_head_villax
  target: two_head
  lam: villax_like
