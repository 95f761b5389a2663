# Unperturbed evaluation.
_target_: uvt.sim.perturb.NoPerturbation
strength: 0.0
