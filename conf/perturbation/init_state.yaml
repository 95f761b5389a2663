# Initial-state noise after reset (LIBERO-Plus "robot initial state" and "layout").
# At strength 1: objects +-max_xy m and +-max_yaw rad, arm joints +-max_joint rad.
_target_: uvt.sim.perturb.InitStateNoise
strength: 0.5
max_xy: 0.05
max_yaw: 0.5
max_joint: 0.1
