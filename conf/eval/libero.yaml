# LIBERO's standard evaluation protocol (docs/libero.md), as VLA-Adapter's and openpi's scripts run it:
# trial i of a task starts from the benchmark's fixed init state i (50 per task), 10 no-op steps first,
# then at most the suite's step limit (spatial 220, object 280, goal 300, libero_10 520, libero_90 400),
# success = the BDDL goal. Those rules come with the tasks (uvt.sim.tasks_libero); this file sets the
# published trial count. In a training run eval.suite follows data.suite.
defaults:
  - standard
  - _self_

name: libero
suite: libero_spatial
trials_per_task: 50        # the published protocol: every init state of every task
