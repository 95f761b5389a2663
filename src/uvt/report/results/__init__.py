"""The results page (docs/results.md) from its spec (docs/results.yaml): ``python -m uvt.report.results``."""

from uvt.report.results.page import build_results, main
from uvt.report.results.spec import load_spec
from uvt.report.results.times import job_intervals, job_statuses, job_times, machine_time

__all__ = ["build_results", "job_intervals", "job_statuses", "job_times", "load_spec", "machine_time", "main"]
