"""Every experiment composes and runs end to end under ``trainer.fast_dev_run`` (one batch per
training stage, one short evaluation episode), as one Hydra multirun over ``+experiment=glob(*)``."""

import json
import subprocess
import sys

import pytest

from helpers import ROOT, compose, train, train_env
from uvt.pipeline.graph import plan
from uvt.pipeline.stages import lam_config, mvae_config

EXPERIMENTS = sorted(p.stem for p in (ROOT / "conf" / "experiment").glob("*.yaml"))
TINY = ["+trainer.fast_dev_run=true", "data.tasks=[Lift]", "data.demos_per_task=2", "data.image_size=32",
        "eval=smoke", "num_threads=1"]


def _compose(overrides):
    return compose(overrides, plain=True)


@pytest.fixture(scope="module")
def multirun(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("experiments")
    train(tmp, "-m", "+experiment=glob(*)", *TINY)
    return tmp / "out" / "sweeps"


@pytest.mark.parametrize("experiment", EXPERIMENTS)
def test_experiment_runs_every_stage_it_needs(multirun, experiment):
    cfg = _compose([f"+experiment={experiment}"])
    found = list((multirun / cfg.run_name).glob("*/metrics.json"))
    assert len(found) == 1, f"expected one job dir for {experiment} under {multirun / cfg.run_name}: {found}"
    metrics = json.loads(found[0].read_text())
    assert list(metrics["stages"]) == plan(cfg)
    if "policy" in metrics["stages"]:
        assert metrics["metrics"]["policy/steps"] == 1          # fast_dev_run: a single batch
        assert "policy/eval/single_arm/Lift/success" in metrics["metrics"]   # the one-episode evaluation ran


def test_fast_dev_run_never_shares_a_cache_key_with_a_real_run():
    real = _compose(["+experiment=uvt_pi05"])
    dev = _compose(["+experiment=uvt_pi05", "+trainer.fast_dev_run=true"])
    assert lam_config(real) != lam_config(dev) and mvae_config(real) != mvae_config(dev)
    assert "fast_dev_run" not in lam_config(real)   # unset, the keys of existing caches are unchanged


def test_benchmark_policy_seeds_share_one_lam_and_mvae():
    from uvt.sweep.groups import register_sweeps

    register_sweeps(ROOT / "sweeps")
    bench = [_compose(["+sweep=target_ablation", "variant=uvt", f"seed={s}"]) for s in (0, 1)]
    assert lam_config(bench[0]) == lam_config(bench[1]) and mvae_config(bench[0]) == mvae_config(bench[1])
    plain = [_compose(["+experiment=uvt_pi05", f"seed={s}"]) for s in (0, 1)]   # upstream_seed: null
    assert mvae_config(plain[0]) != mvae_config(plain[1])


def test_multirun_with_default_paths_lands_under_the_working_directory(tmp_path):
    cmd = [sys.executable, str(ROOT / "train.py"), "-m", "+sweep=gamma", "dry_run=true"]   # default paths
    proc = subprocess.run(cmd, cwd=tmp_path, env=train_env(tmp_path / "cache"), capture_output=True, text=True,
                          timeout=300)
    assert proc.returncode == 0, proc.stdout[-2000:] + proc.stderr[-2000:]
    assert str(tmp_path / "outputs" / "sweeps" / "gamma") in proc.stdout
