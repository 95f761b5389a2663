"""Sweep/run report: ``python -m uvt.report <multirun or run dirs...> [--out DIR]``.

Reads what ``train.py`` leaves in each run directory (``.hydra/config.yaml``, ``metrics.json``, the
optional ``status.json`` and the evaluation tables ``eval/results_<step>.csv``) and writes
``<out>/report.md`` (tables laid out like the paper's Tables I and III, the missing/unfinished list),
tidy and aggregated CSVs and ``success_vs_step.png``. See docs/report.md.
"""

from uvt.report.build import Report, build_report
from uvt.report.runs import ReportError, Run, discover, load_run, sweep_grid
from uvt.report.stats import assign_methods, student_t_interval, summarize

__all__ = ["Report", "ReportError", "Run", "assign_methods", "build_report", "discover", "load_run",
           "student_t_interval", "summarize", "sweep_grid"]
