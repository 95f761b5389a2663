"""Atomic writes: a reader (or a killed writer) never leaves half a file or half a directory.

Every temp name is per process (concurrent writers do not collide) and ends in ``.tmp``, the suffix
the demo collection and the cache sweep up after a kill.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
from collections.abc import Iterator
from pathlib import Path
from typing import Any


def _fsync(path: Path) -> None:
    with open(path, "rb+") as fh:
        os.fsync(fh.fileno())


def fsync_tree(root: str | os.PathLike) -> None:
    """fsync every file under ``root`` (before a ``swap_dir`` publishes a directory written by a library)."""
    for p in Path(root).rglob("*"):
        if p.is_file() and not p.is_symlink():
            with open(p, "rb") as fh:
                os.fsync(fh.fileno())


def temp_name(path: str | os.PathLike) -> Path:
    """The per-process temp sibling of ``path`` (``<name>.<pid>.tmp``)."""
    path = Path(path)
    return path.with_name(f"{path.name}.{os.getpid()}.tmp")


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temp path to write ``path``'s content to (with any library: torch.save, h5py, np.savez
    on an open file); on success it is fsynced and renamed onto ``path``, on failure removed."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = temp_name(path)
    try:
        yield tmp
        _fsync(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_bytes_atomic(path: str | os.PathLike, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_json_atomic(path: str | os.PathLike, obj: Any, indent: int | None = 2) -> None:
    """JSON with ``default=str`` (paths, numpy scalars), written atomically."""
    write_text_atomic(path, json.dumps(obj, indent=indent, default=str))


def swap_dir(new: str | os.PathLike, dst: str | os.PathLike) -> None:
    """Put the finished directory ``new`` at ``dst`` by renames: a kill leaves either the old ``dst``
    or the new one (and at worst a ``.<name>.<pid>.old`` folder to sweep up), never a mix."""
    new, dst = Path(new), Path(dst)
    old = dst.with_name(f".{dst.name}.{os.getpid()}.old")
    if dst.exists():
        os.replace(dst, old)
    os.replace(new, dst)
    shutil.rmtree(old, ignore_errors=True)


def temp_dir_for(dst: str | os.PathLike) -> Path:
    """An empty per-process directory beside ``dst`` to build its replacement in (see ``swap_dir``)."""
    dst = Path(dst)
    tmp = dst.with_name(f".{dst.name}.{os.getpid()}.tmp")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    return tmp


def replace_symlink(link: str | os.PathLike, target: str | os.PathLike, *, target_is_directory: bool = False) -> None:
    """Point the symlink ``link`` at ``target`` by a rename: a concurrent reader sees the old link or the
    new one, never none."""
    link = Path(link)
    tmp = link.with_name(f".{link.name}.{os.getpid()}.tmp")
    if tmp.is_symlink() or tmp.exists():
        tmp.unlink()
    try:
        os.symlink(target, tmp, target_is_directory=target_is_directory)
        os.replace(tmp, link)
    except BaseException:
        if tmp.is_symlink():
            tmp.unlink()
        raise
