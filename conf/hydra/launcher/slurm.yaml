# One single-GPU SLURM job per sweep point, submitted as one job array (hydra-submitit-launcher):
#   python train.py -m +sweep=target_ablation hydra/launcher=slurm trainer=gpu hydra.launcher.partition=<p>
# The plain plugin config (`hydra/launcher=submitit_slurm`) asks for no GPU and 60 minutes; this one
# extends it. Composes anywhere (`--cfg hydra`); submitting needs `sbatch` (docs/sweeps.md).
defaults:
  - submitit_slurm
  - _self_

gpus_per_node: 1          # one GPU per job ...
tasks_per_node: 1         # ... and one process: Lightning runs single-device, nothing is re-launched
nodes: 1
cpus_per_task: 8          # data loading + the rollout evaluation's env workers (eval.workers)
mem_gb: 64
timeout_min: 720          # per job; see max_num_timeout
array_parallelism: 16     # jobs of the array running at once
max_num_timeout: 3        # requeue a job that hits the timeout up to 3 times: it resumes from last.ckpt
signal_delay_s: 120       # submitit's USR1 before the time limit (it requeues the job)
partition: null
account: null
submitit_folder: ${hydra.sweep.dir}/.submitit/%j
