"""The whole smoke chain (LAM, codes, MVAE, u_t, policy + rollout eval) trained on a LeRobot dataset:
real Lift demos collected at smoke size, exported with ``python -m uvt.data.export``, then
``train.py +experiment=smoke data.format=lerobot data.demos_dir=<dataset>``."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]

@pytest.mark.slow
def test_smoke_chain_trains_on_a_lerobot_dataset(tmp_path):
    from uvt.data.artifacts import load_codes
    from uvt.sim.collect import collect_task

    env = {**os.environ, "UVT_CACHE": str(tmp_path / "cache"), "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl"),
           "HF_HUB_OFFLINE": "1", "HF_DATASETS_CACHE": str(tmp_path / "hf_datasets"),
           "PYTHONPATH": str(ROOT / "src") + os.pathsep + os.environ.get("PYTHONPATH", "")}
    demos = tmp_path / "demos"
    collect_task("Lift", demos, demos_per_task=4, image_size=32, cameras=("agentview", "robot0_eye_in_hand"),
                 seed=0, workers=1, train_fraction=0.75, progress=False)
    ds = tmp_path / "lerobot_lift"
    res = subprocess.run([sys.executable, "-m", "uvt.data.export", "format=lerobot", f"demos_dir={demos}",
                          f"out_dir={ds}", "repo_id=uvt/smoke_lift"], cwd=tmp_path, env=env,
                         capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr[-3000:]
    assert f"wrote {ds}: 4 episodes" in res.stdout
    frames = json.loads((ds / "meta" / "info.json").read_text())["total_frames"]

    cmd = [sys.executable, str(ROOT / "train.py"), "+experiment=smoke", "run_name=lerobot",
           f"paths.output_dir={tmp_path / 'out'}", "trainer.enable_progress_bar=false", "num_threads=1",
           "data.format=lerobot", f"data.demos_dir={ds}"]
    res = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=1500)
    assert res.returncode == 0, res.stderr[-4000:]
    metrics = json.loads((tmp_path / "out" / "lerobot" / "metrics.json").read_text())
    assert list(metrics["stages"]) == ["demos", "lam", "codes", "mvae", "targets", "policy"]
    assert metrics["stages"]["demos"]["path"] == str(ds)
    m = metrics["metrics"]
    assert m["codes/samples"] == frames and 0 < m["codes/valid"] < frames
    assert m["targets/targets"] == m["codes/valid"]
    assert m["policy/steps"] == 8
    assert 0.0 <= m["policy/eval/single_arm/Lift/success"] <= 1.0
    # codes are keyed by (episode, frame): "Lift/demo_<episode_index>", t = frame_index
    codes = load_codes(Path(metrics["stages"]["codes"]["path"]) / "codes.npz")
    assert sorted(set(codes["demo"].tolist())) == [f"Lift/demo_{e}" for e in range(4)]
    assert len(codes["demo"]) == frames and int(codes["t"].min()) == 0
    lengths = {d: int(codes["t"][codes["demo"] == d].max()) + 1 for d in set(codes["demo"].tolist())}
    assert sum(lengths.values()) == frames
    assert np.all(np.isfinite(codes["codes"][codes["valid"]]))
