# @package _global_
# The UVT policy loss as the paper writes it (L2 on u, gamma = 0.5) vs as the authors' release
# trains it (L1 on u, decode weight 1.0): 2 jobs (conf/variant/uvt_l2_paper, uvt_l1_release). The
# align loss is a regression-head setting, hence the VLA-Adapter family (the release is a VLA-Adapter fork).
#   python train.py -m +sweep=uvt_loss                   (append seed=0,1,2 for 6 jobs)
defaults:
  - /variant: uvt_l2_paper
  - override /benchmark: default
  - override /backbone: tiny_qwen
  - override /head: regression
  - override /target: uvt
  - _self_
run_name: uvt_loss
# what every job of this sweep stands for (uvt.sweep.check_choices refuses a job that lost one)
sweep: {name: uvt_loss, backbone: tiny_qwen, head: regression, target: uvt}
hydra:
  sweeper:
    params:
      variant: uvt_l2_paper,uvt_l1_release
