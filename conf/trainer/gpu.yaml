accelerator: gpu
devices: 1
precision: bf16-mixed
deterministic: false
enable_progress_bar: true
