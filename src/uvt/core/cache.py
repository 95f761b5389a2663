"""Content-addressed artifact store for pipeline stages.

A stage's key is the hash of (stage name, its config subtree, its upstream keys, the stage's code
version). An artifact is a directory ``<root>/<stage>/<key>/``; it is built in a temporary sibling
directory and renamed into place only once complete, so a killed run never leaves something a later
run would take for a finished artifact. ``meta.json`` inside records what made it.
"""

from __future__ import annotations

import contextlib
import json
import logging
import os
import shutil
import time
import uuid
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from filelock import FileLock, Timeout

from uvt.core.config import to_plain

log = logging.getLogger(__name__)

META = "meta.json"


@dataclass(frozen=True)
class Artifact:
    stage: str
    key: str
    path: Path

    @property
    def meta(self) -> dict:
        return json.loads((self.path / META).read_text())


class ArtifactCache:
    """Directory-backed store. ``root`` defaults to ``$UVT_CACHE`` when set."""

    def __init__(self, root: str | os.PathLike | None = None):
        env = os.environ.get("UVT_CACHE")
        self.root = Path(env if env else (root or ".cache/uvt")).expanduser().resolve()
        self.root.mkdir(parents=True, exist_ok=True)

    def path(self, stage: str, key: str) -> Path:
        return self.root / stage / key

    def get(self, stage: str, key: str) -> Artifact | None:
        """The finished artifact, or None. Only a directory with ``meta.json`` counts as finished."""
        p = self.path(stage, key)
        if (p / META).is_file():
            return Artifact(stage, key, p)
        return None

    @contextlib.contextmanager
    def build(self, stage: str, key: str, meta: Mapping[str, Any] | None = None,
              resumable: bool = False) -> Iterator[Path]:
        """Yield a work directory; on success publish it atomically (rename) as the artifact.

        Default: a fresh ``.tmp-*`` directory, removed on failure (a kill leaves it for
        ``clean_partial``). ``resumable=True``: the stable ``.work-<key>`` directory, kept on failure
        or kill so that a stage whose builder writes kill-safe pieces (demo collection) continues
        where it stopped. Neither is ever returned by ``get``.
        """
        final = self.path(stage, key)
        final.parent.mkdir(parents=True, exist_ok=True)
        if resumable:
            tmp = final.parent / f".work-{key}"
            tmp.mkdir(exist_ok=True)
            (tmp / META).unlink(missing_ok=True)
        else:
            tmp = final.parent / f".tmp-{key}-{uuid.uuid4().hex[:8]}"
            tmp.mkdir()
        t0 = time.time()
        try:
            yield tmp
            info = {"stage": stage, "key": key, "created": time.strftime("%Y-%m-%dT%H:%M:%S"),
                    "build_seconds": round(time.time() - t0, 3), **to_plain(dict(meta or {}))}
            (tmp / META).write_text(json.dumps(info, indent=2, default=str))
            if final.exists():  # another process finished the same key first: keep theirs
                shutil.rmtree(tmp, ignore_errors=True)
            else:
                os.replace(tmp, final)
        except BaseException:
            if not resumable:
                shutil.rmtree(tmp, ignore_errors=True)
            raise

    def clean_partial(self) -> int:
        """Remove temporary directories left by killed builds. Returns how many were removed.

        A build holds its artifact's lock while it runs, so a temp dir whose lock can be taken
        belongs to a dead process; one whose lock is held is another job's build in progress and
        is left alone."""
        n = 0
        for tmp in self.root.glob("*/.tmp-*"):
            key = tmp.name[len(".tmp-"):].rsplit("-", 1)[0]
            try:
                with self.lock(tmp.parent.name, key).acquire(timeout=0):
                    shutil.rmtree(tmp, ignore_errors=True)
                    n += 1
            except Timeout:
                continue
        return n

    def lock(self, stage: str, key: str) -> FileLock:
        """Inter-process lock for one artifact: parallel sweep jobs that need the same upstream stage
        build it once; the others wait and then read it."""
        d = self.root / stage
        d.mkdir(parents=True, exist_ok=True)
        return FileLock(str(d / f".{key}.lock"))


def cached_stage(cache: ArtifactCache, stage: str, key: str, build_fn, meta: Mapping[str, Any] | None = None,
                 force: bool = False, resumable: bool = False) -> tuple[Artifact, bool]:
    """Return (artifact, hit). ``build_fn(work_dir)`` writes the artifact's files on a miss."""
    with cache.lock(stage, key):
        art = None if force else cache.get(stage, key)
        if art is not None:
            log.info("cache hit: %s/%s (%s)", stage, key, art.path)
            return art, True
        if force and cache.get(stage, key) is not None:
            shutil.rmtree(cache.path(stage, key))
        with cache.build(stage, key, meta, resumable=resumable) as tmp:
            build_fn(tmp)
        return cache.get(stage, key), False
