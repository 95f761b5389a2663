# Lightning Trainer kwargs shared by the training stages (each stage sets its own max_steps).
accelerator: cpu
devices: 1
precision: 32-true
deterministic: true
enable_progress_bar: true
