# Light intensity, tint, direction and position (LIBERO-Plus "light").
_target_: uvt.sim.perturb.Lighting
strength: 0.5
max_gain: 3.0
max_tint: 0.3
max_angle: 0.6
max_shift: 0.5
