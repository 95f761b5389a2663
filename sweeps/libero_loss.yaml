# @package _global_
# The UVT policy loss as the authors' release trains it (L1 on u_t, decode weight 1.0) on LIBERO's scenes;
# the paper's loss (L2, gamma 0.5) is libero_table3's uvt point, same policy, data and seeds.
#   python train.py -m +sweep=libero_loss
defaults:
  - /variant: uvt_l1_release
  - override /benchmark: libero
  - override /data: libero_spatial
  - override /backbone: tiny_qwen
  - override /head: regression
  - override /target: uvt
  - _self_
run_name: libero_loss
sweep: {name: libero_loss, backbone: tiny_qwen, head: regression, target: uvt}
hydra:
  sweeper:
    params:
      seed: 0,1,2
