"""The pretrain stage and policy.init_from through train.py on the toy configs (conf/pretrain/smoke.yaml:
2 Door demos, 6 steps; the fine-tune: the smoke chain on Lift). docs/pretrain.md."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import torch

from helpers import train

SMOKE = ("+experiment=smoke", "trainer.enable_progress_bar=false", "num_threads=1", "eval=none")
PRE = (*SMOKE, "+pretrain=smoke")


def _run(tmp: Path, *overrides, run_name: str, check: int | None = 0):
    res = train(tmp, *overrides, f"run_name={run_name}", check=check)
    path = tmp / "out" / run_name / "metrics.json"
    return (json.loads(path.read_text()) if path.is_file() else None), res


def _state(path: Path) -> dict:
    return torch.load(path, map_location="cpu", weights_only=True)["state_dict"]


@pytest.fixture(scope="module")
def pre(tmp_path_factory):
    """An action fine-tune from the pretraining with lr 0: its final weights are its initial ones."""
    tmp = tmp_path_factory.mktemp("pretrain")
    metrics, _ = _run(tmp, *PRE, "target=action", "+policy.optim.lr=0.0", run_name="pre")
    return tmp, metrics


def test_pretraining_is_a_cached_stage_the_fine_tune_starts_from(pre):
    tmp, metrics = pre
    assert list(metrics["stages"]) == ["demos", "pretrain", "policy"]
    st = metrics["stages"]["pretrain"]
    assert not st["hit"] and Path(st["path"]).name == "pretrain.ckpt"
    art = Path(st["path"]).parent
    assert (art / "meta.json").is_file() and not (art / "checkpoints").exists()   # resume files removed once done
    m = metrics["metrics"]
    assert m["pretrain/steps"] == 6 and m["pretrain/tasks"] == 1 and "pretrain/val/loss" in m
    # its own demos (Door), cached as the demos stage of its data config, beside the run's own (Lift)
    assert (tmp / "cache" / "demos" / m["pretrain/demos"]["single_arm"] / "Door.hdf5").is_file()

    # before the first step (lr 0: the weights never move) every matched tensor is the artifact's
    pre_sd, fine_sd = _state(Path(st["path"])), _state(tmp / "out" / "pre" / "policy.ckpt")
    report = json.loads((tmp / "out" / "pre" / "init_from.json").read_text())
    assert m["policy/init/loaded_tensors"] == report["loaded_tensors"] > 100
    assert m["policy/init/skipped"] == len(report["skipped"]) >= 4
    emb = report["embedding"]["name"]
    for k, v in fine_sd.items():
        if k in report["skipped"] or k == emb:
            continue
        assert torch.equal(v, pre_sd[k]), k
    # the fine-tune normalises with its own data's statistics (Lift's, not Door's)
    assert "normalisation" in report["skipped"]["action_norm.q01"]
    assert not torch.equal(fine_sd["action_norm.q99"], pre_sd["action_norm.q99"])
    # Door's and Lift's instructions share few words: the embedding is matched row by row
    assert 0 < report["embedding"]["rows_matched"] < report["embedding"]["rows"]


def test_every_target_reuses_the_pretraining_and_a_resume_keeps_its_own_weights(pre):
    tmp, first = pre
    metrics, _ = _run(tmp, *PRE, "target=two_head", run_name="two_head")
    st = metrics["stages"]
    assert st["pretrain"]["hit"] and st["pretrain"]["key"] == first["stages"]["pretrain"]["key"]
    assert st["demos"]["hit"] and st["policy"]["key"] != first["stages"]["policy"]["key"]
    skipped = json.loads((tmp / "out" / "two_head" / "init_from.json").read_text())["skipped"]
    assert any(why.startswith("missing") for why in skipped.values())   # the code head: its own init
    before = _state(tmp / "out" / "two_head" / "policy.ckpt")

    # the same command again resumes from last.ckpt: the pretrain weights are not loaded over it
    again, res = _run(tmp, *PRE, "target=two_head", run_name="two_head")
    assert "the pretrain weights are not loaded again" in res.stdout + res.stderr
    assert "policy/init/loaded_tensors" not in again["metrics"]
    after = _state(tmp / "out" / "two_head" / "policy.ckpt")
    assert all(torch.equal(before[k], after[k]) for k in before)


def test_a_users_checkpoint_starts_the_policy_and_augmentation_trains(pre):
    tmp, _ = pre
    ckpt = tmp / "out" / "pre" / "policy.ckpt"
    metrics, _ = _run(tmp, *SMOKE, "target=action", f"policy.init_from={ckpt}", "policy.augment={shift: 2}",
                      run_name="user")
    assert list(metrics["stages"]) == ["demos", "policy"]
    m = metrics["metrics"]
    assert m["policy/steps"] == 8 and m["policy/init/loaded_tensors"] > 100
    report = json.loads((tmp / "out" / "user" / "init_from.json").read_text())
    assert report["source"] == str(ckpt) and report["embedding"] is None   # the same data: the same vocabulary
    _, res = _run(tmp, *SMOKE, "target=action", f"policy.init_from={tmp / 'none.ckpt'}", run_name="missing",
                  check=None)
    assert res.returncode != 0 and "policy.init_from=" in res.stderr and "no such file" in res.stderr


def test_a_failed_pretraining_publishes_nothing(pre):
    tmp, first = pre
    _, res = _run(tmp, *PRE, "target=action", "+pretrain.optim.bogus=1", run_name="bad", check=None)
    assert res.returncode != 0 and "unknown optim keys ['bogus']" in res.stderr
    published = [p.name for p in (tmp / "cache" / "pretrain").iterdir() if not p.name.startswith(".")]
    assert published == [first["stages"]["pretrain"]["key"]]
    assert list((tmp / "cache" / "pretrain").glob(".work-*"))     # kept for a resume, never read as an artifact
