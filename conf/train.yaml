# Primary config: `python train.py +experiment=<name>` (see conf/experiment/).
# `experiment` is deliberately NOT in the defaults list, so `+experiment=X` appends it.
defaults:
  - paths: default
  - mvae: release
  - trainer: cpu
  - hydra: default
  - _self_

run_name: default          # run dir = ${paths.output_dir}/${run_name}; the same name resumes
seed: 0
run_until: targets         # last stage to run: mvae | targets (later: demos, lam, codes, policy)
force: []                  # stage names to recompute even when cached
num_threads: null          # torch CPU threads (null: torch's default, one per core)
