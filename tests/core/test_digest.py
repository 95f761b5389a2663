"""One digest (uvt.core.config.digest) for every key: the stage keys of user-supplied demos keep the
exact values the hand-rolled hashes gave them, so their cached demos stages are still found."""

from __future__ import annotations

import hashlib
import json
import os

import pytest

from uvt.core.config import digest, stage_key


def old_signature_key(sig) -> str:          # what stages.external_demos_key and lerobot_demos_key computed
    return hashlib.sha256(json.dumps(sig).encode()).hexdigest()[:16]


@pytest.mark.parametrize("sig", [
    [("Lift.hdf5", 1234, 1700000000), ("Door.hdf5", 99, 1700000001)],
    [("meta/info.json", 10, 5), ("data/chunk-000/file-000.parquet", 7, 6),
     {"cameras": ["observation.images.agentview"], "state": "observation.state", "b": 1, "a": [1, 2]}],
    [],
])
def test_plain_rendering_gives_the_old_signature_keys(sig):
    assert digest(sig, stable=False) == old_signature_key(sig)


def test_external_demos_key_is_unchanged(tmp_path):
    from uvt.pipeline.stages import external_demos_key

    for i, name in enumerate(["b.hdf5", "a.hdf5"]):
        (tmp_path / name).write_bytes(b"x" * (10 + i))
        os.utime(tmp_path / name, (1_700_000_000 + i, 1_700_000_000 + i))
    (tmp_path / "notes.txt").write_text("not a demo file")
    sig = [(f.name, f.stat().st_size, int(f.stat().st_mtime)) for f in sorted(tmp_path.glob("*.hdf5"))]
    assert external_demos_key(str(tmp_path)) == old_signature_key(sig)


def test_stable_rendering_is_order_free_and_stage_keys_use_it():
    assert digest({"a": 1, "b": [1, 2]}) == digest({"b": [1, 2], "a": 1})
    payload = {"stage": "lam", "config": {"x": 1}, "upstream": {"demos": "k"}, "version": "1"}
    assert stage_key("lam", {"x": 1}, {"demos": "k"}, "1") == digest(payload)
