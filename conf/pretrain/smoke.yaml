# A toy pretraining (what the tests run): 2 Door demos at the run's frame size, a few steps.
defaults:
  - /data@data.single_arm: single_arm
  - /target@target: action
  - _self_

name: smoke
data:
  single_arm:
    tasks: [Door]
    demos_per_task: 2
    image_size: ${data.image_size}
    cameras: ${data.cameras}
    chunk: ${data.chunk}
    render_mode: ${data.render_mode}
    batch_size: 8
    train_fraction: 0.5
max_steps: 6
batch_size: 8
val_every: 3
limit_val_batches: 2
optim:
  warmup_steps: 2
