# Lightning DDP for the POLICY: one process per device, gloo on CPU, nccl on GPUs (docs/scaleout.md).
# The upstream LAM / MVAE builds always train single-process on one device (uvt.stages.trainer_kwargs):
# the extra ranks start when the policy fit starts, re-run the pipeline and find every upstream stage
# in the cache. batch size (data.batch_size) is per device: the effective batch is devices x batch_size.
#   N GPUs:         python train.py +experiment=uvt_pi05 trainer=ddp               (every visible GPU)
#   CPU, 2 ranks:   python train.py +experiment=smoke trainer=ddp trainer.devices=2 num_threads=1
accelerator: auto          # cuda when a GPU is visible (nccl), else cpu (gloo)
devices: auto              # processes per node: all visible GPUs; on CPU "auto" is 1, set trainer.devices=N
num_nodes: 1
precision: auto            # uvt: bf16-mixed on a bf16-capable GPU, else 32-true
deterministic: auto        # uvt: true on CPU, false on GPU
enable_progress_bar: true
strategy:
  _target_: lightning.pytorch.strategies.DDPStrategy
  # The SigLIP vision tower's attention-pooling head (vision_tower.head) is built but its output is never
  # used (the policy reads the patch states), and targets may leave more unused (a frozen or detached
  # branch); plain DDP then fails on the second training step. `false` is faster once the model has none
  # (e.g. tiny backbones with +backbone.vision.vision_use_head=false).
  find_unused_parameters: true
  # Ranks > 0 wait at a barrier while rank 0 runs the rollout evaluation (uvt.eval.callback); the
  # process group's timeout (torch's default: 30 min) must outlast the longest evaluation.
  timeout:
    _target_: datetime.timedelta
    minutes: 180
