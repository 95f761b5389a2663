# Instruction rewording (LIBERO-Plus "language"). With probability `strength` an episode's
# instruction is reworded. mode: paraphrase (the task's paraphrases) | template (held-out templates).
_target_: uvt.sim.perturb.InstructionParaphrase
strength: 1.0
mode: paraphrase
