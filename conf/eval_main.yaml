# Primary config of the standalone evaluation:
#   python eval.py ckpt_path=PATH eval=standard|perturbed|smoke [eval.trials_per_task=...]
# Writes results.md, results.csv, results_episodes.csv and videos/ under output_dir.
defaults:
  - eval: standard
  - _self_

ckpt_path: ???
device: auto               # auto = cuda when available, else cpu
output_dir: ${hydra:runtime.cwd}/outputs/eval/${eval.name}_${now:%Y-%m-%d_%H-%M-%S}

hydra:
  run:
    dir: ${output_dir}
  job:
    chdir: false
