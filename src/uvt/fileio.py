"""Small file helpers shared by the stages, the sweep bookkeeping and the loggers."""

from __future__ import annotations

import os
from pathlib import Path


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to ``path`` through a temp file and a rename: a reader (or a killed writer)
    never leaves half a file. The temp name is per process, so concurrent writers do not collide,
    and ends in ``.tmp`` (what the demo collection sweeps up after a kill)."""
    path = Path(path)
    tmp = path.with_name(f"{path.name}.{os.getpid()}.tmp")
    with open(tmp, "w") as fh:
        fh.write(text)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
