# Table, arena and object colours / textures (LIBERO-Plus "background" and "object" appearance).
_target_: uvt.sim.perturb.Colors
strength: 0.5
