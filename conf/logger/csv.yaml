# Policy-stage logging (docs/logging.md). The CSV log <run dir>/logs/metrics.csv is always written;
# logger=wandb adds a wandb run on top of it. The MVAE/LAM stages log CSV into their artifact dirs.
name: csv
log_every_n_steps: 10        # training-metric rows every n optimiser steps (Trainer.log_every_n_steps)
flush_every_n_steps: 100     # buffered CSV rows reach the file at least this often, and at every checkpoint
lr_monitor: true             # lr-<optimizer>[/pg<i>] columns (Lightning's LearningRateMonitor)
progress: auto               # auto: rich bar on a terminal, log lines otherwise | rich | tqdm | log
progress_every_n_steps: null # log-line interval (null: max_steps / 20)
wandb: null
