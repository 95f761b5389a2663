"""The files a run directory holds that more than one layer reads (docs/architecture.md)."""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path
from typing import Any

from uvt.core.fileio import write_text_atomic

log = logging.getLogger(__name__)

STATUS_FILE = "status.json"     # uvt.sweep: running / done / failed, config hash, machine, traceback tail
METRICS_FILE = "metrics.json"   # uvt.pipeline.run: final metrics + stage keys (rank 0, atomically, last)
CHECKPOINTS_DIR = "checkpoints"
LAST_CKPT = "last.ckpt"
FINAL_POLICY = "policy.ckpt"
RESUMES_FILE = "resumes.json"   # [{"stage", "from_step"}, ...]: one entry per resume of a training stage


def read_json(path: str | os.PathLike) -> dict | None:
    """A JSON file's content, or None when it is missing or not valid JSON (with a warning)."""
    p = Path(path)
    if not p.is_file():
        return None
    try:
        return json.loads(p.read_text())
    except json.JSONDecodeError as e:
        log.warning("%s is not valid JSON (%s): ignoring it", p, e)
        return None


def read_status(run_dir: str | os.PathLike) -> dict | None:
    return read_json(Path(run_dir) / STATUS_FILE)


def record_resume(run_dir: str | os.PathLike, stage: str, from_step: int) -> None:
    """Append one resume to ``<run dir>/resumes.json`` (atomically: a kill keeps the old list)."""
    entries = [*read_resumes(run_dir), {"stage": str(stage), "from_step": int(from_step)}]
    write_text_atomic(Path(run_dir) / RESUMES_FILE, json.dumps(entries, indent=2) + "\n")


def read_resumes(run_dir: str | os.PathLike) -> list[dict[str, Any]]:
    """The resumes recorded for the job in ``run_dir`` (empty when none)."""
    p = Path(run_dir) / RESUMES_FILE
    if not p.is_file():
        return []
    try:
        entries = json.loads(p.read_text())
    except json.JSONDecodeError:
        log.warning("%s is not valid JSON: ignoring it", p)
        return []
    return [{"stage": str(e["stage"]), "from_step": int(e["from_step"])} for e in entries]


def forget_resumes(run_dir: str | os.PathLike, stage: str | None = None) -> None:
    """Drop the recorded resumes of ``stage`` (all of them with None): its work starts over."""
    p = Path(run_dir) / RESUMES_FILE
    if not p.is_file():
        return
    keep = [e for e in read_resumes(run_dir) if stage is not None and e["stage"] != stage]
    if keep:
        write_text_atomic(p, json.dumps(keep, indent=2) + "\n")
    else:
        p.unlink()
