# Demo collection: `python -m uvt.sim.collect data=single_arm data.demos_per_task=50 [out_dir=...]`.
# The data group (conf/data/*.yaml) says what to collect: suite, tasks, demos_per_task, image_size,
# cameras, seed, workers, train_fraction. Files land in <out_dir>/<Task>.hdf5 (outputs/ is git-ignored);
# a rerun resumes.
defaults:
  - data: single_arm
  - _self_

out_dir: outputs/demos/${data.suite}_${data.image_size}px_seed${data.seed}
progress: true          # tqdm bar (demos, demos/s, attempts, failures)
