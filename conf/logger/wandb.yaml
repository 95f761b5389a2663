# CSV (as logger=csv) plus a wandb run: offline unless WANDB_MODE (or logger.wandb.mode) says otherwise.
# One wandb run per job; a resumed job continues its run (id in <run dir>/wandb_run_id). docs/logging.md.
defaults:
  - csv
  - _self_

name: wandb
wandb:
  project: uvt
  entity: null
  mode: null                 # null: $WANDB_MODE when set, else offline (online | offline | disabled)
  name: null                 # null: run_name, or a sweep point's directory (Hydra's override dirname)
  group: null                # null: run_name for sweep points, none for a single run
  tags: []
  sweep_dir: ${hydra:sweep.dir}   # run dirs below it are sweep points
