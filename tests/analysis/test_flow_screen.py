"""The flow-head screen's per-seed table, on job dirs written here (as a sweep or its records leave them)."""

import json

import pytest

from uvt.analysis.flow_screen import job_dirs, main
from uvt.analysis.io import RunDirError


def write_job(root, variant, seed, history, val_l1, diag=None, target=None):
    job = root / f"seed={seed},variant={variant}"
    (job / ".hydra").mkdir(parents=True)
    (job / ".hydra" / "config.yaml").write_text(
        f"seed: {seed}\nvariant: {{name: {variant}}}\ntarget: {{name: {target or variant}}}\n")
    metrics = {"policy/val/action_l1": val_l1, "policy/eval_history": history}
    (job / "metrics.json").write_text(json.dumps({"stages": {}, "metrics": metrics}))
    if diag is not None:
        (job / "analysis").mkdir()
        (job / "analysis" / "flow_diagnostics.json").write_text(json.dumps(diag))
    return job


def test_the_table_has_a_row_per_variant_with_offline_means_and_each_seeds_success(tmp_path, capsys):
    sweep = tmp_path / "flow_screen"
    for seed, (s2, s4, l1) in enumerate([(0.25, 0.5, 0.2), (0.35, 0.4, 0.4)]):
        write_job(sweep, "uvt_flow_std", seed, {"2000": s2, "4000": s4}, l1,
                  {"sample_l1/steps=10/noise=1": l1 / 2, "true_target_decoded_l1": 0.05}, target="uvt")
        write_job(sweep, "action", seed, {"4000": s4 - 0.1, "2000": s2}, l1 + 0.1,
                  {"sample_l1/steps=10/noise=1": l1})
    (sweep / "unfinished").mkdir()            # no metrics.json: not a finished job, not in the table
    table = main([f"dirs={sweep}"])
    assert list(table["variant"]) == ["action", "uvt_flow_std"]     # the baseline first
    std = table.set_index("variant").loc["uvt_flow_std"]
    assert std["seeds"] == "0, 1"
    assert std["val L1"] == pytest.approx(0.3) and std["sampled L1"] == pytest.approx(0.15)
    assert std["success @ 2000"] == "25.0 / 35.0" and std["success @ 4000"] == "50.0 / 40.0"
    act = table.set_index("variant").loc["action"]
    assert act["success @ 4000"] == "40.0 / 30.0"
    assert act.isna()["true target L1"]       # the action flow head has no u to decode
    out = capsys.readouterr().out
    assert "| action" in out and "—" in out   # markdown, with the missing cell marked


def test_no_finished_job_or_a_missing_dir_is_a_clear_error(tmp_path):
    with pytest.raises(RunDirError, match="no such directory"):
        job_dirs([str(tmp_path / "nope")])
    (tmp_path / "empty").mkdir()
    with pytest.raises(RunDirError, match="no finished job"):
        job_dirs([str(tmp_path / "empty")])
