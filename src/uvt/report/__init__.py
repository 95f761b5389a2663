"""Sweep/run report: ``python -m uvt.report <multirun or run dirs...> [--out DIR]``.

Reads what ``train.py`` leaves in each run directory (``.hydra/config.yaml``, ``metrics.json``, the
optional ``status.json``, ``eval/results_<step>.csv``) and writes ``<out>/report.md`` (tables laid out
like the paper's Tables I and III, the missing/unfinished list), tidy and aggregated CSVs and
``success_vs_step.png``. The results page is ``uvt.report.results``; docs/report.md.
"""

from uvt.report.build import Report, collect
from uvt.report.discover import discover, sweep_grid
from uvt.report.methods import assign_methods
from uvt.report.output import build_report
from uvt.report.runs import ReportError, Run, load_run
from uvt.report.stats import student_t_interval
from uvt.report.table import summarize

__all__ = ["Report", "ReportError", "Run", "assign_methods", "build_report", "collect", "discover", "load_run",
           "student_t_interval", "summarize", "sweep_grid"]
