"""Sweep/run report: ``python -m uvt.report <run or sweep dirs...> [--out DIR]`` writes report.md (the paper's
Table I / III layouts, the missing and unfinished runs), CSVs and plots; the results page is
``uvt.report.results`` (docs/report.md)."""

from uvt.report.build import Report, build_report, collect
from uvt.report.discover import discover, sweep_grid
from uvt.report.methods import assign_methods
from uvt.report.runs import ReportError, Run, load_run
from uvt.report.stats import student_t_interval
from uvt.report.table import summarize

__all__ = ["Report", "ReportError", "Run", "assign_methods", "build_report", "collect", "discover", "load_run",
           "student_t_interval", "summarize", "sweep_grid"]
