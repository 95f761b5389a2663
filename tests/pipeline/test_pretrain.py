"""The pretrain stage and policy.init_from in the stage graph: plan, keys, start-up checks (no training;
tests/e2e/test_pretrain.py runs them)."""

from __future__ import annotations

import shutil

import pytest
import torch

from helpers import compose
from uvt.core.config import config_hash, stage_key
from uvt.pipeline.checks import check_init
from uvt.pipeline.graph import STAGES, plan, stage_artifacts

LIBERO = ["+experiment=vla_adapter", "data=libero_spatial", "benchmark=libero"]

# Computed at 451f212, the commit before the pretrain stage and policy.init_from / policy.augment existed:
# with those off, every stage key, the policy's key and the job's config hash must stay these.
BEFORE = {
    "+experiment=uvt_pi05": {
        "demos": "7c664822f5e055eb", "lam": "08d4c572475dedb7", "codes": "22706bfde63ec207",
        "mvae": "6012a42b47e9ec6c", "targets": "a7b21f9282bded6e", "policy": "54543c2de64deb2b",
        "config_hash": "7bf58440ac4112b6"},
    "+experiment=vla_adapter data=libero_spatial benchmark=libero": {
        "demos": "eee4d072d6db87a3", "policy": "d4fa8b5cd46fc283", "config_hash": "3bf4a74fc2142508"},
    "+experiment=uvt_vla_adapter data=libero_spatial benchmark=libero seed=3": {
        "demos": "eee4d072d6db87a3", "lam": "224f8f6c334bad94", "codes": "789adbabfcf2cb60",
        "mvae": "8b3839ae82fe0f00", "targets": "838cd8a9f04662e8", "policy": "d56bbb431acccb7e",
        "config_hash": "f69eba930e1d623a"},
}


def keys(overrides) -> dict:
    """Every stage key of the config (the policy's too, which stage_artifacts leaves out) and its job hash."""
    cfg = compose(list(overrides))
    out = {k: r.key for k, r in stage_artifacts(cfg).items()}
    pol = STAGES["policy"]
    out["policy"] = stage_key("policy", pol.config(cfg), {u: out[u] for u in pol.upstream if u in out}, pol.version)
    cfg.paths.run_dir = "run"       # config_hash leaves paths out; only resolving needs a value
    out["config_hash"] = config_hash(cfg)
    return out


@pytest.mark.parametrize("overrides", sorted(BEFORE))
def test_keys_without_pretrain_are_the_ones_before_it_existed(overrides):
    assert keys(overrides.split()) == BEFORE[overrides]


def test_pretrain_runs_before_the_policy_only_when_selected():
    assert "pretrain" not in plan(compose(LIBERO))
    assert plan(compose([*LIBERO, "+pretrain=libero_other"])) == ["demos", "pretrain", "policy"]
    assert plan(compose(["+experiment=uvt_pi05", "+pretrain=libero_other", "data=libero_spatial"]))[-2:] == \
        ["pretrain", "policy"]
    assert "pretrain" not in plan(compose([*LIBERO, "+pretrain=libero_other", "run_until=targets"]))


def test_one_pretraining_serves_every_target_and_seed_and_its_changes_reach_the_policy():
    base = keys([*LIBERO, "+pretrain=libero_other"])
    runs = [keys([*LIBERO, "+pretrain=libero_other", f"+variant={v}", f"seed={s}"])
            for v in ("action", "uvt", "two_head_univla") for s in (0, 1)]
    assert {r["pretrain"] for r in runs} == {base["pretrain"]}     # upstream_seed 0: shared by the seeds
    assert len({r["policy"] for r in runs}) == len(runs)
    without = BEFORE[" ".join(LIBERO)]
    assert base["demos"] == without["demos"] and base["policy"] != without["policy"]
    for change in ("pretrain.max_steps=10", "pretrain.data.libero_object.demos_per_task=50",
                   "+pretrain.optim.lr=1e-4", "backbone.text.num_hidden_layers=2"):
        other = keys([*LIBERO, "+pretrain=libero_other", change])
        assert other["pretrain"] != base["pretrain"], change
        assert other["policy"] != base["policy"], change
    # the fine-tune's own schedule is not the pretraining's
    assert keys([*LIBERO, "+pretrain=libero_other", "policy.max_steps=10"])["pretrain"] == base["pretrain"]


def test_pretraining_demos_are_the_demos_stage_of_their_data_config():
    cfg = compose([*LIBERO, "+pretrain=libero_other"])
    demos = STAGES["pretrain"].config(cfg)["pretrain"]["data"]
    for name in ("libero_object", "libero_goal"):
        alone = compose([*LIBERO, f"data={name}"])
        alone.data.tasks = cfg.pretrain.data[name].tasks   # libero_goal: the 8 tasks with an expert
        assert demos[name]["demos"] == stage_artifacts(alone)["demos"].key, name


def test_a_users_checkpoint_keys_the_policy_by_its_content(tmp_path):
    a = tmp_path / "a.ckpt"
    torch.save({"hyper_parameters": {}, "state_dict": {"w": torch.zeros(2)}}, a)
    b = tmp_path / "elsewhere" / "b.ckpt"
    b.parent.mkdir()
    shutil.copy(a, b)
    ka, kb = (keys([*LIBERO, f"policy.init_from={p}"]) for p in (a, b))
    assert ka["policy"] == kb["policy"] != BEFORE[" ".join(LIBERO)]["policy"]
    torch.save({"hyper_parameters": {}, "state_dict": {"w": torch.ones(2)}}, b)
    assert keys([*LIBERO, f"policy.init_from={b}"])["policy"] != ka["policy"]
    assert keys([*LIBERO, "policy.augment={shift: 4}"])["policy"] != ka["policy"]


def test_init_checks_fail_before_any_stage(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"policy.init_from=.*none.ckpt: no such file"):
        check_init(compose([*LIBERO, f"policy.init_from={tmp_path / 'none.ckpt'}"]))
    junk = tmp_path / "junk.ckpt"
    junk.write_text("not torch")
    with pytest.raises(ValueError, match="not a readable uvt policy checkpoint"):
        check_init(compose([*LIBERO, f"policy.init_from={junk}"]))
    with pytest.raises(ValueError, match="choose one"):
        check_init(compose([*LIBERO, f"policy.init_from={junk}", "+pretrain=libero_other"]))
    with pytest.raises(ValueError, match="pretrain.target must be the action target"):
        check_init(compose([*LIBERO, "+pretrain=libero_other", "pretrain.target.name=uvt"]))
    with pytest.raises(ValueError, match=r"policy.augment.shift=40"):
        check_init(compose([*LIBERO, "policy.augment={shift: 40}"]))
    with pytest.raises(ValueError, match=r"unknown key\(s\) \['shfit'\]"):
        check_init(compose([*LIBERO, "policy.augment={shfit: 4}"]))
    with pytest.raises(ValueError, match="pretrain.max_steps must be >= 1"):
        check_init(compose([*LIBERO, "+pretrain=libero_other", "pretrain.max_steps=0"]))


def test_libero_takes_50_demos_per_task_from_the_config():
    """Nothing caps LIBERO's demos at the benchmark's 30: data.demos_per_task is the one value."""
    cfg = compose([*LIBERO, "data.demos_per_task=50"])
    assert STAGES["demos"].config(cfg)["demos_per_task"] == 50
    assert keys([*LIBERO, "data.demos_per_task=50"])["demos"] != BEFORE[" ".join(LIBERO)]["demos"]
