"""`train.py` end to end through a subprocess, as a user runs it."""

import json

from helpers import train


def _train(tmp_path, *overrides, check=True):
    return train(tmp_path, "trainer.enable_progress_bar=false", *overrides, timeout=300, check=0 if check else None)


def test_mvae_synthetic_runs_writes_metrics_and_reuses_cache(tmp_path):
    args = ("+experiment=mvae_synthetic", "mvae.max_steps=60", "mvae.val_every=30",
            "mvae.synthetic.num_demos=12", "mvae.synthetic.steps=20")
    first = _train(tmp_path, *args)
    metrics = json.loads((tmp_path / "out" / "mvae_synthetic" / "metrics.json").read_text())
    assert set(metrics["stages"]) == {"mvae", "targets"}
    assert not metrics["stages"]["mvae"]["hit"]
    assert 0 <= metrics["metrics"]["mvae/val_action_l1"] < 2
    assert "computed" in first.stdout
    second = _train(tmp_path, *args)
    again = json.loads((tmp_path / "out" / "mvae_synthetic" / "metrics.json").read_text())
    assert again["stages"]["mvae"]["hit"] and again["stages"]["targets"]["hit"]
    assert again["stages"]["mvae"]["key"] == metrics["stages"]["mvae"]["key"]
    assert "cache hit" in second.stdout + second.stderr


def test_bad_override_fails_with_hydra_message(tmp_path):
    res = _train(tmp_path, "+experiment=mvae_synthetic", "mvae.not_a_key=3", check=False)
    assert res.returncode != 0
    assert "Could not override 'mvae.not_a_key'" in res.stderr
    assert "Traceback" not in res.stderr
