# @package _global_
# Optional: search gamma (target.decode_weight) with Optuna instead of a grid. Needs the extra:
#   pip install -e ".[optuna]"        (hydra-optuna-sweeper 1.3.0, optuna < 3, sqlalchemy < 2)
#   python train.py -m +sweep=optuna_gamma
# Each trial is a job like any other (status.json, skip when done); it returns `objective`, a key of
# the run's metrics (the suite success at the end of training), which the study maximises. A failed
# trial is reported to Optuna as failed (hydra.sweeper.max_failure_rate: how many it tolerates).
defaults:
  - override /benchmark: default
  - override /backbone: tiny_qwen
  - override /head: regression
  - override /target: uvt
  - override /hydra/sweeper: optuna
  - _self_
run_name: optuna_gamma
# what every job of this sweep stands for (uvt.sweep.check_choices refuses a job that lost one)
sweep: {name: optuna_gamma, backbone: tiny_qwen, head: regression, target: uvt}
objective: policy/eval/single_arm/success
hydra:
  sweeper:
    direction: maximize
    study_name: uvt_gamma
    storage: null             # e.g. sqlite:///outputs/sweeps/optuna_gamma/study.db to continue a study
    n_trials: 12
    n_jobs: 1                 # trials launched at once (with hydra/launcher=joblib: in parallel)
    max_failure_rate: 1.0     # like the grid sweeps: a failed trial is reported, the study goes on
    sampler:
      seed: 0
    params:
      target.decode_weight: interval(0.0, 2.0)
