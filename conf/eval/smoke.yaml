# A seconds-long evaluation that exercises the whole path: 1 task, 2 short trials.
defaults:
  - standard
  - _self_

name: smoke
tasks: [Lift]
trials_per_task: 2
max_steps: 20
workers: 1
