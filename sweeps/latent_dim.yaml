# @package _global_
# Dimension d_u of the unified target u_t (mvae.model.latent_dim; the paper's 32 matches pi0.5's
# 32-d action padding): 4 jobs, 4 MVAEs (one per dimension), one LAM.
#   python train.py -m +sweep=latent_dim
defaults:
  - override /benchmark: default
  - override /backbone: tiny_qwen
  - override /head: regression
  - override /target: uvt
  - _self_
run_name: latent_dim
# what every job of this sweep stands for (uvt.sweep.check_choices refuses a job that lost one)
sweep: {name: latent_dim, backbone: tiny_qwen, head: regression, target: uvt}
hydra:
  sweeper:
    params:
      mvae.model.latent_dim: 8,16,32,64
