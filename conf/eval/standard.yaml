# Rollout evaluation (uvt.eval): the policy in robosuite, scored as in the paper,
# success = (#full + 0.5 * #half) / #trials, with a 95 % Wilson interval. See docs/evaluation.md.
enabled: true
name: standard
suite: single_arm          # uvt.sim.tasks suite
tasks: null                # null = every task of the suite; or a list of its task names
trials_per_task: 20
seed: 1000                 # trial i of a task uses episode_seed(seed, task, i); distinct from collection seeds
env_seed: 0                # env construction seed: the collection's data.seed, so the scene models match
workers: null              # env worker processes; null = one per core
max_steps: null            # null = each task's horizon
execute_steps: null        # actions run per predicted chunk; null = the whole chunk (VLA-Adapter style)
temporal_ensemble: false   # ACT temporal ensembling (queries every execute_steps, default 1)
ensemble_decay: 0.01       # ACT's m in exp(-m * i), i = 0 for the oldest prediction
image_size: null           # rendered H = W; null = the policy's (a mismatch fails)
cameras: [agentview, robot0_eye_in_hand]   # the policy's view order
controller: OSC_POSE
render_mode: standard      # standard | lite (LIBERO only; a training run takes data.render_mode)
perturbations: null        # null = unperturbed; see perturbed.yaml
video: true                # mp4 of trial 0 of every task (agentview)
episode_timeout_s: 600     # worker time per episode before a hung worker is killed (worker_timeout)
progress: true
# Lightning callback (training runs)
every_steps: []            # global steps to evaluate at, e.g. [10000, 100000] (the early and late budgets)
at_end: true               # also evaluate after the last training step
fast_dev_max_steps: 5      # under fast_dev_run: one episode of this many steps
