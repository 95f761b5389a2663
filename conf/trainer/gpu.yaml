# One GPU, bf16 autocast (Lightning's bf16-mixed: fp32 weights and optimizer, bf16 matmuls).
# Pre-Ampere GPUs (no bf16): trainer.precision=16-mixed. Several GPUs: trainer=ddp / trainer=fsdp
# (docs/scaleout.md); devices > 1 here would pick Lightning's default DDP without the settings ddp.yaml makes.
accelerator: gpu
devices: 1
precision: bf16-mixed
deterministic: false
enable_progress_bar: true
