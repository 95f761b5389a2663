# Pretraining on other LIBERO suites (docs/pretrain.md): the run's backbone and head trained on action
# targets from our scripted experts' demos of libero_object (10 tasks) and libero_goal (the 8 tasks with an
# expert), before the policy stage fine-tunes them on the run's own data (e.g. data=libero_spatial).
# Cached once per config and shared by every target and seed of a sweep (seeded by upstream_seed).
defaults:
  - /data@data.libero_object: libero_object
  - /data@data.libero_goal: libero_goal
  - /target@target: action      # always action targets: a UVT fine-tune keeps its own output layers
  - _self_

name: libero_other
data:                  # one entry per demo set (a conf/data/*.yaml node): collected and cached as the demos stage
  libero_object:
    demos_per_task: 30
    image_size: ${data.image_size}     # the fine-tune's frames, cameras, chunk and render mode
    cameras: ${data.cameras}
    chunk: ${data.chunk}
    render_mode: ${data.render_mode}
  libero_goal:
    tasks: [open_the_middle_drawer_of_the_cabinet, put_the_bowl_on_the_stove, put_the_wine_bottle_on_top_of_the_cabinet,
            put_the_bowl_on_top_of_the_cabinet, push_the_plate_to_the_front_of_the_stove, put_the_cream_cheese_in_the_bowl,
            turn_on_the_stove, put_the_bowl_on_the_plate]
    demos_per_task: 30
    image_size: ${data.image_size}
    cameras: ${data.cameras}
    chunk: ${data.chunk}
    render_mode: ${data.render_mode}
max_steps: 4000
batch_size: 32
val_every: 500         # optimiser steps between validation passes
limit_val_batches: 20
optim: {}              # overrides of the head's optim block (lr, warmup_steps, ...), as policy.optim
