"""What a job ran on, recorded in its ``status.json`` so that a results page can say which numbers
came from which machine (``uvt.report.results``). Light: no torch import unless torch is loaded."""

from __future__ import annotations

import os
import platform
import socket
import sys


def _cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _cores() -> int:
    try:
        return len(os.sched_getaffinity(0))   # what this process may use (a container's share)
    except AttributeError:
        return os.cpu_count() or 1


def machine_info() -> dict:
    """Host, CPU model and usable cores, Python, and (when torch is already imported) its version,
    thread count and the CUDA device's name, or ``"none"``."""
    info = {"host": socket.gethostname(), "cpu": _cpu_model(), "cores": _cores(),
            "python": platform.python_version(), "os": platform.platform(terse=True)}
    torch = sys.modules.get("torch")
    if torch is not None:
        info["torch"] = torch.__version__
        info["torch_threads"] = torch.get_num_threads()
        info["gpu"] = torch.cuda.get_device_name(0) if torch.cuda.is_available() else "none"
    return info


def describe(info: dict) -> str:
    """One line: ``2 cores of <cpu>, no GPU (host vm)``."""
    gpu = info.get("gpu")
    acc = "no GPU" if gpu in (None, "none") else f"GPU {gpu}"
    if gpu is None:
        acc = "GPU not recorded"
    threads = info.get("torch_threads")
    cores = info.get("cores")
    # fewer torch threads than cores: jobs were run side by side (num_threads=1), which a reader should see
    used = f" (torch on {threads} thread{'s' if threads != 1 else ''})" if threads and cores and threads < cores else ""
    return f"{cores or '?'} cores of {info.get('cpu', 'an unrecorded CPU')}{used}, {acc} (host {info.get('host', '?')})"
