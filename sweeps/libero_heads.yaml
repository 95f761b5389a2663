# @package _global_
# Table I's other head on LIBERO's scenes: the pi0.5-like policy (tiny PaliGemma, flow-matching head)
# on actions and on u_t, at the early and the late budget of conf/benchmark/libero.yaml. (The
# regression-head pair is libero_table3's action and uvt points.)
#   python train.py -m +sweep=libero_heads
defaults:
  - override /benchmark: libero
  - override /data: libero_spatial
  - override /backbone: tiny_paligemma
  - override /head: flow_matching
  - _self_
run_name: libero_heads
sweep: {name: libero_heads, backbone: tiny_paligemma, head: flow_matching}
hydra:
  sweeper:
    params:
      target: action,uvt
      seed: 0,1,2
