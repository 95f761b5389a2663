# @package _global_
# The scale of the LIBERO sweeps (sweeps/libero_*.yaml select it with `override /benchmark: libero`,
# together with `override /data: libero_spatial`): what this 2-core CPU affords on LIBERO's scenes.
# Budgets from the calibration in docs/results.md (section "LIBERO-Spatial"): the action-only
# VLA-Adapter-like policy was at 0 % on libero_spatial after 1000 and 2000 steps and 3 % after 4000, so
# the 20-80 % band the robosuite benchmark was calibrated to is out of reach on this CPU. Early = 2000
# (where UVT first separated from the baseline), late = 4000; the page says the baseline sits at the floor.
# * demos: our scripted experts (uvt.sim.libero.experts, 98-100 % on every libero_spatial task), 30 per
#   task from freshly sampled scenes (never the evaluation init states), 64 px, agentview + wrist;
# * render_mode=lite (decimated visual meshes, docs/libero.md: identical physics, 2.5-4x faster frames):
#   every number these sweeps produce is a lite-render number, which the results page says;
# * evaluation: LIBERO's protocol (init state i for trial i, 10 wait steps, 220 steps), every task, the
#   trials per task the power calculation asks for (docs/results.md, "Statistics").
benchmark:
  early_steps: 2000
  late_steps: 4000
upstream_seed: 0        # one LAM and one MVAE per config, shared by the policy seeds
data:
  tasks: null
  demos_per_task: 30    # LIBERO releases 50 per task: data.demos_per_task=50 collects 50 (no other cap)
  render_mode: lite
policy:
  max_steps: ${benchmark.late_steps}
eval:
  tasks: null           # all ten tasks of the suite
  trials_per_task: 10
  every_steps: ["${benchmark.early_steps}"]
