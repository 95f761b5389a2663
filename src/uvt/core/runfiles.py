"""The files a run directory holds that more than one layer reads (docs/architecture.md)."""

from __future__ import annotations

import json
import logging
import os
from pathlib import Path

log = logging.getLogger(__name__)

STATUS_FILE = "status.json"     # uvt.sweep: running / done / failed, config hash, machine, traceback tail
METRICS_FILE = "metrics.json"   # uvt.pipeline.run: final metrics + stage keys (rank 0, atomically, last)
CHECKPOINTS_DIR = "checkpoints"
LAST_CKPT = "last.ckpt"
FINAL_POLICY = "policy.ckpt"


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
