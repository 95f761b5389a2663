# @package _global_
# The paper's Table III on LIBERO's scenes (libero_spatial, the suite of its ablation and its largest
# Table I gain): the VLA-Adapter-like policy (tiny Qwen2, regression head) trained on the action chunk,
# on the action chunk plus a head for each LAM's code (two-head, UniVLA-like and Villa-X-like), and on
# u_t; six seeds each, every job evaluated with LIBERO's protocol at the early and the late budget
# (conf/benchmark/libero.yaml). The action and uvt points are also the paper's main claim (Table I).
#   python train.py -m +sweep=libero_table3 variant=action,uvt     (the main claim first: 12 jobs)
#   python train.py -m +sweep=libero_table3                        (all 24 jobs; dry_run=true lists them)
defaults:
  - /variant: uvt
  - override /benchmark: libero
  - override /data: libero_spatial
  - override /backbone: tiny_qwen
  - override /head: regression
  - _self_
run_name: libero_table3
sweep: {name: libero_table3, backbone: tiny_qwen, head: regression}
hydra:
  sweeper:
    params:
      variant: action,two_head_univla,two_head_villax,uvt
      seed: 0,1,2,3,4,5
