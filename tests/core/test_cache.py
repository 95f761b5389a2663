import multiprocessing as mp
import os
import signal
import time

import pytest

from uvt.core.cache import ArtifactCache, cached_stage
from uvt.core.config import stage_key


def test_key_depends_on_config_upstream_and_version():
    base = stage_key("mvae", {"a": 1, "b": [1, 2]}, {"codes": "k1"}, "1")
    assert base == stage_key("mvae", {"b": [1, 2], "a": 1}, {"codes": "k1"}, "1")  # order-free
    assert base != stage_key("mvae", {"a": 2, "b": [1, 2]}, {"codes": "k1"}, "1")
    assert base != stage_key("mvae", {"a": 1, "b": [1, 2]}, {"codes": "k2"}, "1")
    assert base != stage_key("mvae", {"a": 1, "b": [1, 2]}, {"codes": "k1"}, "2")
    assert base != stage_key("lam", {"a": 1, "b": [1, 2]}, {"codes": "k1"}, "1")


def test_build_publishes_and_hits(tmp_path, caplog):
    cache = ArtifactCache(tmp_path)
    calls = []

    def build(d):
        calls.append(d)
        (d / "x.txt").write_text("hello")

    art, hit = cached_stage(cache, "s", "k", build)
    assert not hit and (art.path / "x.txt").read_text() == "hello" and art.meta["key"] == "k"
    with caplog.at_level("INFO", logger="uvt.core.cache"):
        art2, hit2 = cached_stage(cache, "s", "k", build)
    assert hit2 and art2.path == art.path and len(calls) == 1
    assert sum("cache hit" in r.message for r in caplog.records) == 1


def test_failed_build_leaves_nothing(tmp_path):
    cache = ArtifactCache(tmp_path)

    def build(d):
        (d / "half.bin").write_bytes(b"x" * 10)
        raise RuntimeError("boom")

    with pytest.raises(RuntimeError):
        cached_stage(cache, "s", "k", build)
    assert cache.get("s", "k") is None
    assert [p for p in (tmp_path / "s").iterdir() if not p.name.endswith(".lock")] == []


def _slow_build(root):
    cache = ArtifactCache(root)

    def build(d):
        (d / "part.bin").write_bytes(b"x")
        time.sleep(60)

    cached_stage(cache, "s", "k", build)


def test_killed_build_is_never_read_and_is_cleaned(tmp_path):
    p = mp.get_context("spawn").Process(target=_slow_build, args=(str(tmp_path),))
    p.start()
    deadline = time.time() + 30
    while time.time() < deadline and not list(tmp_path.glob("s/.tmp-*/part.bin")):
        time.sleep(0.05)
    os.kill(p.pid, signal.SIGKILL)
    p.join()
    cache = ArtifactCache(tmp_path)
    assert list(tmp_path.glob("s/.tmp-*")), "the killed build should have left its temp dir"
    assert cache.get("s", "k") is None
    assert cache.clean_partial() == 1
    art, hit = cached_stage(cache, "s", "k", lambda d: (d / "ok").write_text("1"))
    assert not hit and (art.path / "ok").exists()


def test_env_overrides_root(tmp_path, monkeypatch):
    monkeypatch.setenv("UVT_CACHE", str(tmp_path / "env"))
    assert ArtifactCache(tmp_path / "cfg").root == (tmp_path / "env").resolve()


def test_resumable_build_keeps_work_after_failure(tmp_path):
    cache = ArtifactCache(tmp_path)

    def first(d):
        (d / "piece_0").write_text("done")
        raise KeyboardInterrupt  # e.g. the user stops a long collection

    with pytest.raises(KeyboardInterrupt):
        cached_stage(cache, "demos", "k", first, resumable=True)
    assert cache.get("demos", "k") is None
    seen = []

    def second(d):
        seen.append(sorted(p.name for p in d.iterdir()))
        (d / "piece_1").write_text("done")

    art, hit = cached_stage(cache, "demos", "k", second, resumable=True)
    assert not hit and seen == [["piece_0"]]
    assert sorted(p.name for p in art.path.iterdir()) == ["meta.json", "piece_0", "piece_1"]
    assert cache.clean_partial() == 0


def _hold_lock_and_build(root, started):
    cache = ArtifactCache(root)

    def build(d):
        (d / "part.bin").write_bytes(b"x")
        started.set()
        time.sleep(60)

    cached_stage(cache, "s", "k", build)


def test_clean_partial_spares_a_build_in_progress(tmp_path):
    """A second run (another sweep job) must not delete a build another process is still writing."""
    ctx = mp.get_context("spawn")
    started = ctx.Event()
    p = ctx.Process(target=_hold_lock_and_build, args=(str(tmp_path), started))
    p.start()
    try:
        assert started.wait(60)
        cache = ArtifactCache(tmp_path)
        assert cache.clean_partial() == 0
        assert list(tmp_path.glob("s/.tmp-*/part.bin"))
    finally:
        os.kill(p.pid, signal.SIGKILL)
        p.join()
    assert ArtifactCache(tmp_path).clean_partial() == 1
