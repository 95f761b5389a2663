# @package _global_
# Why UVT does not help the flow-matching head (docs/policy.md#uvt-on-the-flow-matching-head): one change
# at a time on the main job's data and schedule (+experiment=uvt_pi05: Lift + Door, 50 demos each, tiny
# PaliGemma, 4000 steps; evaluated at 2000 and 4000 steps, 20 trials per task), against the action flow head
# and UVT's default. The design (variants, seeds 0 and 1, trials, budgets) is fixed here before any run.
#   python train.py -m +sweep=flow_screen                          (all points, 2 seeds)
#   python train.py -m +sweep=flow_screen variant=action,uvt seed=0  (a subset; the same dirs)
defaults:
  - /variant: uvt
  - override /data: single_arm   # the main job's tasks (Lift, Door) and demos
  - override /backbone: tiny_paligemma
  - override /head: flow_matching
  - _self_
run_name: flow_screen
upstream_seed: 0        # the policy seeds share one LAM and one MVAE (the main job's, seed 0)
eval:
  every_steps: [2000]   # plus the evaluation at the end (4000)
sweep: {name: flow_screen, backbone: tiny_paligemma, head: flow_matching}
hydra:
  sweeper:
    params:
      variant: action,uvt,uvt_flow_std,uvt_flow_tokens8,uvt_flow_decode_low_t
      seed: 0,1
