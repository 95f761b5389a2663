# Stable run directories: the same run_name (or the same sweep point) always lands in the same
# folder, which is what lets a killed run or sweep be resumed.
run:
  dir: ${paths.output_dir}/${run_name}
sweep:
  dir: ${paths.output_dir}/sweeps/${run_name}
  subdir: ${hydra.job.override_dirname}
# A dry run leaves the saved config of a started job alone (uvt._dry_run_subdir).
output_subdir: ${uvt.dry_run_subdir:${dry_run},${hydra.runtime.output_dir}}
job:
  chdir: false
  config:
    override_dirname:
      kv_sep: "="
      item_sep: ","
      # Keys that do not change a job's result stay out of its directory name (a path value would
      # even nest directories), so a relaunch with other threads/paths still finds and resumes the job.
      exclude_keys: [run_name, +experiment, experiment, +sweep, sweep, force, resume, num_threads,
                     paths.output_dir, paths.cache_dir, paths.root_dir, dry_run, rerun,
                     trainer.enable_progress_bar, eval.progress, eval.workers, data.workers]
# Multirun bookkeeping (uvt.sweep, docs/sweeps.md): the table of every job at the end of a sweep,
# <sweep dir>/summary.json, and exit status 1 when a job failed (after all of them ran).
callbacks:
  uvt_sweep:
    _target_: uvt.sweep.summary.SweepCallback
