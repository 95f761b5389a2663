# @package _global_
# Flow-head screen (sweeps/flow_screen.yaml): UVT with the decode term only on flow times t < 0.5, where the
# one-step estimate x_t - t * v_hat is more signal than noise.
defaults:
  - override /target: uvt
  - override /lam: univla_like
target:
  decode_time: below
  decode_t_max: 0.5
variant:
  name: uvt_flow_decode_low_t
  target: uvt
  lam: univla_like
