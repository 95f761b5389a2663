# @package _global_
# Table III, "w/ UniVLA head": the action head plus a duplicated head predicting the UniVLA-like LAM's code z_t.
defaults:
  - override /target: two_head
  - override /lam: univla_like
variant:
  name: two_head_univla
  target: two_head
  lam: univla_like
