# @package _global_
# Does UVT help both action heads? VLA-Adapter-like regression vs pi0.5-like flow matching, each
# trained on actions and on u_t: 2 x 2 = 4 jobs. The backbone stays the default (tiny PaliGemma) so
# the head is the only change (the paper's two families differ in the backbone too: +experiment=...).
#   python train.py -m +sweep=heads
defaults:
  - override /benchmark: default
  - override /backbone: tiny_paligemma   # the default, named so that it wins over an earlier +experiment
  - _self_
run_name: heads
# what every job of this sweep stands for (uvt.sweep.check_choices refuses a job that lost one)
sweep: {name: heads, backbone: tiny_paligemma}
hydra:
  sweeper:
    params:
      head: regression,flow_matching
      target: action,uvt
