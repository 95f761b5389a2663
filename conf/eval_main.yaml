# Primary config of the standalone evaluation:
#   python eval.py ckpt_path=PATH eval=standard|perturbed|smoke [eval.trials_per_task=...]
#   python eval.py policy=remote host=HOST port=PORT eval=...      (a served policy, docs/serving.md)
# Writes results.md, results.csv, results_episodes.csv and videos/ under output_dir.
defaults:
  - eval: standard
  - _self_

policy: checkpoint         # checkpoint: load ckpt_path here | remote: a `python -m uvt.serve` server (docs/serving.md)
ckpt_path: ???             # policy=checkpoint only
host: 127.0.0.1            # policy=remote only
port: 8000
device: auto               # auto = cuda when available, else cpu
output_dir: ${hydra:runtime.cwd}/outputs/eval/${eval.name}_${now:%Y-%m-%d_%H-%M-%S}

hydra:
  run:
    dir: ${output_dir}
  job:
    chdir: false
