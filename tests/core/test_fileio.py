"""uvt.core.fileio: every atomic write of the project goes through it."""

from __future__ import annotations

import json
import os

import pytest

from uvt.core import fileio


def siblings(path) -> list[str]:
    return sorted(p.name for p in path.parent.iterdir())


def test_atomic_path_replaces_the_file_whole_and_leaves_no_temp(tmp_path):
    path = tmp_path / "sub" / "a.bin"             # the parent is made
    fileio.write_bytes_atomic(path, b"old")
    with fileio.atomic_path(path) as tmp:
        assert tmp.name.endswith(".tmp") and str(os.getpid()) in tmp.name
        tmp.write_bytes(b"new content")
        assert path.read_bytes() == b"old"        # readers see the old file until the rename
    assert path.read_bytes() == b"new content"
    assert siblings(path) == ["a.bin"]


@pytest.mark.parametrize("existing", [True, False])
def test_an_exception_leaves_no_partial_file(tmp_path, existing):
    path = tmp_path / "a.json"
    if existing:
        fileio.write_json_atomic(path, {"v": 1})
    with pytest.raises(RuntimeError, match="writer failed"):
        with fileio.atomic_path(path) as tmp:
            tmp.write_text('{"v": 2, "half')
            raise RuntimeError("writer failed")
    if existing:
        assert json.loads(path.read_text()) == {"v": 1}
        assert siblings(path) == ["a.json"]
    else:
        assert siblings(path) == []


def test_text_and_json_writers(tmp_path):
    fileio.write_text_atomic(tmp_path / "t.txt", "hello")
    fileio.write_json_atomic(tmp_path / "j.json", {"p": tmp_path, "n": 1}, indent=None)
    assert (tmp_path / "t.txt").read_text() == "hello"
    assert json.loads((tmp_path / "j.json").read_text()) == {"p": str(tmp_path), "n": 1}


@pytest.mark.parametrize("existing", [True, False])
def test_swap_dir_puts_the_new_directory_in_place(tmp_path, existing):
    dst = tmp_path / "dataset"
    if existing:
        dst.mkdir()
        (dst / "old.txt").write_text("old")
    new = fileio.temp_dir_for(dst)
    assert new.is_dir() and not any(new.iterdir()) and new.name.endswith(".tmp")
    (new / "data").mkdir()
    (new / "data" / "x.txt").write_text("new")
    fileio.fsync_tree(new)
    fileio.swap_dir(new, dst)
    assert sorted(p.relative_to(dst).as_posix() for p in dst.rglob("*")) == ["data", "data/x.txt"]
    assert siblings(dst) == ["dataset"]           # neither the temp dir nor the old one is left


def test_temp_dir_for_starts_empty_after_a_killed_build(tmp_path):
    dst = tmp_path / "out"
    first = fileio.temp_dir_for(dst)
    (first / "leftover").write_text("x")
    assert not any(fileio.temp_dir_for(dst).iterdir())


def test_replace_symlink_repoints_a_link(tmp_path):
    a, b = tmp_path / "a", tmp_path / "b"
    a.mkdir()
    b.mkdir()
    link = tmp_path / "link"
    fileio.replace_symlink(link, a, target_is_directory=True)
    assert link.resolve() == a
    fileio.replace_symlink(link, b, target_is_directory=True)
    assert link.is_symlink() and link.resolve() == b
    assert siblings(link) == ["a", "b", "link"]
