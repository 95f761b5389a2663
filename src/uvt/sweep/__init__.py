"""Hydra multirun sweeps: per-job status, skip / resume decisions, dry runs, the end-of-sweep summary.

``python train.py -m +sweep=<name>`` (see docs/sweeps.md). Every job (one point of the sweep) runs
``uvt.sweep.job.run_job(cfg)``, which wraps ``uvt.pipeline.graph.run``:

* ``<run dir>/status.json`` (``uvt.sweep.status``) records the job: ``state`` (running / done / failed),
  the hash of its composed config, timestamps, and for a failure the error and the tail of its traceback.
* Relaunching the same sweep skips a job whose status is ``done`` with the same config hash
  (``decide``); a ``failed`` or killed (``running``, no live process) job runs again and its policy
  resumes from ``checkpoints/last.ckpt`` (``resume=auto``). ``rerun=true`` runs finished jobs again,
  from scratch. A job that finished with another config is left alone (``changed``: its results are
  not replaced) unless ``rerun=true``.
* In a multirun a failing job is recorded and the sweep goes on with the next one; the
  ``SweepCallback`` (``uvt.sweep.summary``, in ``hydra.callbacks``) prints a table of every job at the
  end, writes ``<sweep dir>/summary.json`` and makes the command exit with status 1 when a job failed.
* ``dry_run=true`` prints each job's state (done / partial / failed / todo, or changed / running /
  invalid) and trains nothing.

Sweep configs live in ``sweeps/<name>.yaml`` (``uvt.sweep.groups``). Everything here imports only light
modules: a dry run of a 12-job sweep takes seconds.
"""

from uvt.sweep.groups import check_sweep_plugins, register_sweeps
from uvt.sweep.job import run_job
from uvt.sweep.summary import SweepCallback

__all__ = ["SweepCallback", "check_sweep_plugins", "register_sweeps", "run_job"]
