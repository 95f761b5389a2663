"""The smoke chain end to end through train.py: every stage, cache reuse, external codes."""

import json
from pathlib import Path

import numpy as np
import pytest

from helpers import ROOT, train


def _train(tmp_path, *overrides, run_name="smoke"):
    res = train(tmp_path, "+experiment=smoke", f"run_name={run_name}", "trainer.enable_progress_bar=false",
                "num_threads=1", *overrides)
    return json.loads((tmp_path / "out" / run_name / "metrics.json").read_text()), res


@pytest.fixture(scope="module")
def smoke(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("smoke")
    metrics, res = _train(tmp)
    (tmp / "train_output.txt").write_text(res.stdout + res.stderr)
    return tmp, metrics


def test_smoke_chain_prints_none_of_lightnings_three_avoidable_warnings(smoke):
    out = (smoke[0] / "train_output.txt").read_text()
    for msg in ("but have no `val_dataloader`", "module(s) in eval mode", "`weights_only` was not set"):
        assert msg not in out, msg


def test_smoke_chain_runs_every_stage(smoke):
    tmp, metrics = smoke
    assert list(metrics["stages"]) == ["demos", "lam", "codes", "mvae", "targets", "policy"]
    assert not any(s["hit"] for s in metrics["stages"].values())
    m = metrics["metrics"]
    assert m["demos/demos"] == 4 and m["codes/samples"] == m["demos/samples"]
    # codes past the episode end are masked, and the targets inherit exactly that mask
    assert 0 < m["codes/valid"] < m["codes/samples"]
    assert m["targets/targets"] == m["codes/valid"]
    assert m["policy/steps"] == 8
    # the rollout evaluation ran at the end of training and left its table
    assert 0.0 <= m["policy/eval/single_arm/Lift/success"] <= 1.0
    assert m["policy/eval/single_arm/success_ci_low"] <= m["policy/eval/single_arm/success_ci_high"]
    assert list(m["policy/eval_history"]) == ["8"]
    table = Path(m["policy/eval_table"]).read_text()
    assert "| none | single_arm | Lift | 2 |" in table

    from uvt.policy.build import load_policy

    policy = load_policy(tmp / "out" / "smoke" / "policy.ckpt")
    obs = {"images": np.zeros((2, 2, 3, 32, 32), np.uint8), "proprio": np.zeros((2, 9), np.float32),
           "instruction": ["lift the cube", "lift the cube"]}
    import torch

    obs_t = {k: torch.as_tensor(v) if k != "instruction" else v for k, v in obs.items()}
    assert policy.predict_action(obs_t).shape == (2, 8, 7)


def test_second_run_reuses_every_upstream_stage(smoke):
    tmp, first = smoke
    again, res = _train(tmp, "resume=false", "eval=none")
    for name in ("demos", "lam", "codes", "mvae", "targets"):
        assert again["stages"][name]["hit"], name
        assert again["stages"][name]["key"] == first["stages"][name]["key"]
    assert res.stdout.count("cache hit") + res.stderr.count("cache hit") >= 5


def test_external_codes_file_replaces_the_lam_stages(smoke):
    tmp, first = smoke
    codes = Path(first["stages"]["codes"]["path"]) / "codes.npz"
    metrics, _ = _train(tmp, f"mvae.codes_file={codes}", "run_until=targets", run_name="ext_codes")
    assert list(metrics["stages"]) == ["demos", "mvae", "targets"]
    assert metrics["stages"]["demos"]["hit"]
    assert metrics["metrics"]["targets/targets"] == first["metrics"]["targets/targets"]


def test_ema_option_trains_and_saves(smoke):
    tmp, _ = smoke
    metrics, _ = _train(tmp, "policy.ema_decay=0.9", "eval=none", "resume=false", run_name="ema")
    assert metrics["metrics"]["policy/steps"] == 8
    from uvt.policy.build import load_policy

    load_policy(tmp / "out" / "ema" / "policy.ckpt")


@pytest.mark.parametrize("notebook", ["tsne.ipynb", "smoothness.ipynb"])
def test_notebooks_execute_against_the_smoke_run(smoke, notebook, monkeypatch):
    import nbformat
    from nbclient import NotebookClient

    tmp, _ = smoke
    monkeypatch.setenv("UVT_RUN_DIR", str(tmp / "out" / "smoke"))
    nb = nbformat.read(ROOT / "notebooks" / notebook, as_version=4)
    NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(ROOT)}}).execute()
    assert any(o.get("output_type") == "display_data" for c in nb.cells if c.cell_type == "code"
               for o in c.get("outputs", [])), "the notebook drew no figure"


def test_flow_diagnostics_of_the_smoke_run_finished_and_mid_training(smoke, monkeypatch, tmp_path):
    from uvt.analysis import flow

    tmp, _ = smoke
    run = tmp / "out" / "smoke"
    monkeypatch.setenv("UVT_CACHE", str(tmp / "cache"))
    done = flow.main([f"run_dir={run}", "batches=1"])
    assert done["target"] == "uvt" and done["u_spread"]["rows"] > 0
    assert (run / "analysis" / "flow_diagnostics.json").is_file()   # kept with the run's record
    # A run still training has no metrics.json: its upstream artifacts are found in the cache by key.
    live = tmp_path / "live"
    (live / ".hydra").mkdir(parents=True)
    for f in ("config.yaml", "hydra.yaml"):
        (live / ".hydra" / f).write_bytes((run / ".hydra" / f).read_bytes())
    mid = flow.main([f"run_dir={live}", "batches=1", f"ckpt={run / 'policy.ckpt'}"])
    assert mid["true_target_decoded_l1"] == done["true_target_decoded_l1"]
    assert (live / "analysis" / "flow_diagnostics_policy.json").is_file()
