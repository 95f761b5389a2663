"""Scale-out (docs/scaleout.md): 2-process DDP on CPU (gloo) for the policy (through train.py, as a
user runs it) and for the MVAE LightningModule; the ddp / fsdp / gpu trainer configs; the guards
around Lightning's DDP launcher (upstream stages single-process, no local multirun, rank-0 reports)."""

import json
import re
import subprocess
import sys
import textwrap
from datetime import timedelta
from pathlib import Path

import lightning as L
import pytest
from lightning.pytorch.strategies import DDPStrategy, FSDPStrategy

from helpers import ROOT, compose, train, train_env
from uvt.core.config import to_plain
from uvt.pipeline import trainer as S

LAYERS = {
    "paligemma": {"transformers.models.gemma.modeling_gemma.GemmaDecoderLayer",
                  "transformers.models.siglip.modeling_siglip.SiglipEncoderLayer"},
    "qwen": {"transformers.models.qwen2.modeling_qwen2.Qwen2DecoderLayer",
             "transformers.models.siglip.modeling_siglip.SiglipEncoderLayer"},
}


def _compose(*overrides):
    return compose(["+experiment=smoke", *overrides], plain=True)


def _env(tmp_path):
    return train_env(tmp_path / "cache")


def _train(tmp_path, *args, timeout=420):
    return train(tmp_path, *args, "num_threads=1", "trainer.enable_progress_bar=false", timeout=timeout, check=None)


# --- 2-process runs ---------------------------------------------------------------------------

def test_policy_trains_under_two_process_ddp_through_train_py(tmp_path):
    """The documented command from a cold cache: rank 0 builds every upstream stage single-process
    (no deadlock on the cache locks), Lightning re-runs train.py for rank 1 at the policy fit, rank 1
    hits the cache for every upstream stage and both ranks train on their own shard."""
    proc = _train(tmp_path, "+experiment=smoke", "trainer=ddp", "trainer.devices=2", "eval=none")
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-4000:]
    run_dir = tmp_path / "out" / "smoke"
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert metrics["metrics"]["policy/steps"] == 8                      # max_steps: optimiser steps, not x2
    assert "policy/val/action_l1" in metrics["metrics"]
    assert all(not metrics["stages"][s]["hit"] for s in ("demos", "lam", "codes", "mvae", "targets"))
    # both ranks joined the same fit, in the same run dir, each on a distributed sampler's shard
    fits = re.findall(r"policy fit: rank (\d) of (\d) \((\w+)\), sampler (\w+), (\d+) batches per epoch on this "
                      r"rank, run dir (\S+)", out)
    assert sorted(f[0] for f in fits) == ["0", "1"], out[-4000:]
    for _, world, strategy, sampler, _, rdir in fits:
        assert (world, strategy, sampler) == ("2", "DDPStrategy", "DistributedSamplerWrapper")
        assert Path(rdir) == run_dir
    # rank 1 (Lightning's child, logging to train_ddp_process_1.log in the same run dir) found everything cached
    child = (run_dir / "train_ddp_process_1.log").read_text()
    for stage in ("demos", "lam", "codes", "mvae", "targets"):
        assert re.search(rf"stage {stage} +\w+ cache hit", child), child
    assert re.search(r"stage lam +\w+ computed", (run_dir / "train.log").read_text())
    # rank 0 alone reports: one stage table, one metrics.json write
    assert out.count("uvt stages") == 1 and out.count(f"outputs: {run_dir}") == 1
    assert len(re.findall(r"\[uvt\.pipeline\.graph\]\[INFO\] - metrics: ", out)) == 1
    assert not list(run_dir.glob(".metrics.json.*"))
    from uvt.policy import load_policy

    policy = load_policy(run_dir / "policy.ckpt")
    assert policy.chunk == _compose().data.chunk
    assert (run_dir / "checkpoints" / "last.ckpt").is_file()


MVAE_SCRIPT = textwrap.dedent('''
    """MVAEModule on synthetic pairs under strategy='ddp', devices=2, accelerator='cpu' (gloo)."""
    import json, sys
    from pathlib import Path

    import lightning as L
    import torch
    from omegaconf import OmegaConf

    from uvt.core.config import to_plain
    from uvt.data.normalize import quantile_stats
    from uvt.mvae.data import PairedDataModule, synthetic_pairs
    from uvt.mvae.module import MVAEModule

    torch.set_num_threads(1)
    out, root = Path(sys.argv[1]), Path(sys.argv[2])
    conf = to_plain(OmegaConf.load(root / "conf" / "mvae" / "release.yaml"), resolve=False)
    pairs = synthetic_pairs(num_demos=16, steps=20, seed=0)
    train, val = pairs.split_by_demo(0.25, 0)
    stats = {k: v.tolist() for k, v in quantile_stats(train.actions).items()}
    model = {**conf["model"], "chunk": 8, "action_dim": 7, "num_tokens": pairs.num_tokens,
             "codebook_size": pairs.codebook_size}
    L.seed_everything(0, workers=True, verbose=False)
    module = MVAEModule(model, stats, conf["loss"], {**conf["optim"], "max_steps": 12})
    dm = PairedDataModule(train, val, batch_size=32, seed=0)
    ckpt = L.pytorch.callbacks.ModelCheckpoint(dirpath=out / "ckpt", monitor="val/action_l1", mode="min",
                                               save_top_k=1, filename="best")
    trainer = L.Trainer(strategy="ddp", devices=2, accelerator="cpu", max_steps=12, val_check_interval=6,
                        check_val_every_n_epoch=None, logger=False, enable_progress_bar=False,
                        enable_model_summary=False, deterministic=True, callbacks=[ckpt])
    trainer.fit(module, datamodule=dm)
    params = torch.cat([p.detach().flatten() for p in module.parameters()])
    loader = trainer.train_dataloader
    (out / f"rank{trainer.global_rank}.json").write_text(json.dumps({
        "world_size": trainer.world_size, "global_step": trainer.global_step,
        "sampler": type(loader.sampler).__name__, "batches": len(loader),
        "single_process_batches": len(dm.train_dataloader()),
        "val_action_l1": float(trainer.callback_metrics["val/action_l1"]),
        "param_sum": float(params.double().sum()), "param_abs": float(params.double().abs().sum()),
        "best": Path(ckpt.best_model_path).name}))
''')


def test_mvae_module_trains_under_two_process_ddp(tmp_path):
    script = tmp_path / "mvae_ddp.py"
    script.write_text(MVAE_SCRIPT)
    proc = subprocess.run([sys.executable, str(script), str(tmp_path), str(ROOT)], cwd=tmp_path,
                          env={**_env(tmp_path), "OMP_NUM_THREADS": "1"}, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, (proc.stdout + proc.stderr)[-4000:]
    r0, r1 = (json.loads((tmp_path / f"rank{r}.json").read_text()) for r in (0, 1))
    for r in (r0, r1):
        assert r["world_size"] == 2 and r["global_step"] == 12
        assert r["sampler"] == "DistributedSamplerWrapper"          # its BatchSampler, sharded by batch
        assert r["batches"] == -(-r["single_process_batches"] // 2)  # each rank: half of the batches
        assert r["best"] == "best.ckpt"
    # DDP keeps the replicas identical; sync_dist makes the monitored epoch metric the same on both ranks
    assert r0["param_sum"] == pytest.approx(r1["param_sum"], rel=1e-6)
    assert r0["param_abs"] == pytest.approx(r1["param_abs"], rel=1e-6)
    assert r0["val_action_l1"] == pytest.approx(r1["val_action_l1"], rel=1e-6)
    assert (tmp_path / "ckpt" / "best.ckpt").is_file()


def test_local_multirun_with_ddp_is_refused_before_any_stage_runs(tmp_path):
    proc = _train(tmp_path, "-m", "+experiment=smoke", "trainer=ddp", "trainer.devices=2", timeout=120)
    assert proc.returncode != 0
    out = proc.stdout + proc.stderr
    assert "hydra/launcher=submitit_slurm" in out and "pytorch-lightning#11300" in out, out[-3000:]
    assert not (tmp_path / "cache" / "demos").exists()                # refused before collecting anything
    assert "Initializing distributed" not in out                      # nothing was launched


# --- trainer configs ---------------------------------------------------------------------------

def test_ddp_config_gives_a_ddp_strategy_for_the_policy_and_one_process_upstream():
    cfg = _compose("trainer=ddp", "trainer.devices=2")
    kw = S.trainer_kwargs(cfg)
    s = kw["strategy"]
    assert isinstance(s, DDPStrategy) and not isinstance(s, FSDPStrategy)
    assert s._ddp_kwargs["find_unused_parameters"] is True
    assert s._timeout == timedelta(minutes=180)
    assert kw["devices"] == 2 and kw["accelerator"] == "auto"
    assert kw["precision"] == "32-true" and kw["deterministic"] is True      # "auto" on a CPU-only machine
    up = S.trainer_kwargs(cfg, single_process=True)
    assert "strategy" not in up and "num_nodes" not in up and up["devices"] == 1
    # Lightning takes the kwargs as they are; nothing is launched before fit
    trainer = L.Trainer(**kw, logger=False, enable_checkpointing=False)
    assert isinstance(trainer.strategy, DDPStrategy) and trainer.world_size == 2
    assert trainer.strategy.root_device.type == "cpu"
    assert trainer.strategy._get_process_group_backend() == "gloo"
    assert isinstance(L.Trainer(**up, logger=False).strategy, L.pytorch.strategies.SingleDeviceStrategy)


def test_gpu_config_is_one_device_bf16():
    kw = S.trainer_kwargs(_compose("trainer=gpu"))
    assert kw == {"accelerator": "gpu", "devices": 1, "precision": "bf16-mixed", "deterministic": False,
                  "enable_progress_bar": True}
    assert S.trainer_kwargs(_compose("trainer=gpu", "trainer.devices=[2,3]"), single_process=True)["devices"] == [2]


def test_cpu_config_is_unchanged():
    assert S.trainer_kwargs(_compose()) == {"accelerator": "cpu", "devices": 1, "precision": "32-true",
                                            "deterministic": True, "enable_progress_bar": True}


def test_fsdp_config_instantiates_the_strategy_with_layer_wrapping_bf16_and_checkpointing():
    from torch.distributed.fsdp import ShardingStrategy
    from torch.distributed.fsdp.wrap import ModuleWrapPolicy

    cfg = _compose("trainer=fsdp", "eval=none")
    kw = S.trainer_kwargs(cfg)
    s = kw["strategy"]
    assert isinstance(s, FSDPStrategy)
    policy = s.kwargs["auto_wrap_policy"]
    assert isinstance(policy, ModuleWrapPolicy)
    names = {f"{c.__module__}.{c.__qualname__}" for c in policy._module_classes}
    assert LAYERS["paligemma"] | LAYERS["qwen"] <= names
    assert s.sharding_strategy == ShardingStrategy.FULL_SHARD and s._state_dict_type == "full"
    assert s.kwargs["use_orig_params"] is True           # frozen towers and per-group learning rates need it
    assert kw["precision"] == "bf16-mixed" and kw["accelerator"] == "gpu" and "activation_checkpointing" not in kw
    assert not s._activation_checkpointing_kwargs
    # bf16 mixed precision as FSDP sees it (constructible without a GPU)
    import torch
    from lightning.pytorch.plugins.precision import FSDPPrecision

    assert FSDPPrecision(kw["precision"]).mixed_precision_config.param_dtype == torch.bfloat16  # Lightning's default
    mp = s.mixed_precision_config            # what fsdp.yaml sets instead: FSDP casts nothing, autocast runs bf16
    assert (mp.param_dtype, mp.reduce_dtype, mp.buffer_dtype) == (torch.float32,) * 3
    bf16 = S.trainer_kwargs(_compose("trainer=fsdp", "eval=none",
                                     "trainer.strategy.mixed_precision.param_dtype=bfloat16"))
    assert bf16["strategy"].mixed_precision_config.param_dtype == torch.bfloat16
    with pytest.raises(ValueError, match="is not a torch dtype"):
        S.trainer_kwargs(_compose("trainer=fsdp", "eval=none", "trainer.strategy.mixed_precision.param_dtype=bf16"))
    # the activation checkpointing option: every auto-wrapped layer
    ck = S.trainer_kwargs(_compose("trainer=fsdp", "eval=none", "trainer.activation_checkpointing=true"))["strategy"]
    assert set(ck._activation_checkpointing_kwargs["auto_wrap_policy"]._module_classes) == set(policy._module_classes)
    # upstream stages under trainer=fsdp: one device, no strategy
    up = S.trainer_kwargs(cfg, single_process=True)
    assert "strategy" not in up and up["devices"] == 1 and up["accelerator"] == "gpu"


@pytest.mark.parametrize("backbone,family", [("tiny_paligemma", "paligemma"), ("tiny_qwen", "qwen")])
def test_fsdp_wrap_classes_are_the_layers_the_backbones_are_made_of(backbone, family):
    """The class paths in fsdp.yaml match what the (architecture-identical) backbones contain."""
    from hydra.utils import get_class

    from uvt.policy.module import BACKBONE_EXTRA, _build

    cfg = _compose(f"backbone={backbone}")
    model = _build(to_plain(cfg.backbone), BACKBONE_EXTRA, proprio_dim=9, num_views=2, vocab_size=64,
                   load_weights=False)
    types = {type(m) for m in model.modules()}
    for path in LAYERS[family]:
        assert get_class(path) in types, f"{backbone} has no {path}"


def test_trainer_config_errors_name_the_fix():
    with pytest.raises(ValueError, match="evaluate the final policy.ckpt"):
        S.trainer_kwargs(_compose("trainer=fsdp", "eval=smoke", "trainer.devices=2"))
    with pytest.raises(ValueError, match="needs trainer=fsdp|use trainer=fsdp"):
        S.trainer_kwargs(_compose("trainer=ddp", "+trainer.activation_checkpointing=true"))
    with pytest.raises(ValueError, match="cannot import the layer class 'transformers.NoSuchLayer'"):
        S.trainer_kwargs(_compose("trainer=fsdp", "eval=none",
                                  "trainer.strategy.auto_wrap_policy=[transformers.NoSuchLayer]"))
    with pytest.raises(ValueError, match="trainer.devices='two'"):
        S.devices_per_node({"devices": "two"})
    # a strategy name instead of the node passes through to Lightning
    assert S.trainer_kwargs(_compose("trainer=ddp", "trainer.strategy=ddp_spawn"))["strategy"] == "ddp_spawn"


# --- launcher guards ----------------------------------------------------------------------------

DDP2 = {"accelerator": "cpu", "devices": 2, "strategy": {"_target_": "lightning.pytorch.strategies.DDPStrategy"}}
SLURM = {"SLURM_NTASKS": "2", "SLURM_NTASKS_PER_NODE": "2", "SLURM_PROCID": "1", "SLURM_JOB_NAME": "uvt"}
TORCHRUN = {"TORCHELASTIC_RUN_ID": "x", "RANK": "1", "LOCAL_RANK": "1", "WORLD_SIZE": "2"}


def test_check_launch_refuses_only_a_local_multirun_that_would_relaunch():
    with pytest.raises(RuntimeError, match="submitit_slurm"):
        S.check_launch(DDP2, hydra_multirun=True, environ={})
    with pytest.raises(RuntimeError, match="submitit_slurm"):   # devices>1 with the default strategy is DDP too
        S.check_launch({"accelerator": "cpu", "devices": 2}, hydra_multirun=True, environ={})
    S.check_launch(DDP2, hydra_multirun=False, environ={})                       # a plain run
    S.check_launch(DDP2, hydra_multirun=True, environ=SLURM)                     # one SLURM task per rank
    S.check_launch(DDP2, hydra_multirun=True, environ=TORCHRUN)                  # torchrun starts the ranks
    S.check_launch({**DDP2, "devices": 1}, hydra_multirun=True, environ={})      # nothing to relaunch
    S.check_launch({**DDP2, "strategy": "ddp_spawn"}, hydra_multirun=True, environ={})  # spawns, no re-exec
    for name in ("bash", "interactive"):   # an interactive SLURM shell is no SLURM launch (Lightning's rule)
        with pytest.raises(RuntimeError):
            S.check_launch(DDP2, hydra_multirun=True, environ={**SLURM, "SLURM_JOB_NAME": name})


def test_ranks_and_force_under_each_launcher():
    assert S.global_rank({}) == 0 and S.is_global_zero({})
    assert S.global_rank({"LOCAL_RANK": "1", "NODE_RANK": "0", "WORLD_SIZE": "2"}) == 1   # Lightning's child
    assert S.global_rank({"LOCAL_RANK": "0", "NODE_RANK": "0", "WORLD_SIZE": "2"}) == 0   # rank 0 after launch
    assert S.global_rank(SLURM) == 1 and S.global_rank(TORCHRUN) == 1
    assert not S.is_global_zero({"LOCAL_RANK": "0", "NODE_RANK": "1"})
    cfg = _compose("trainer=ddp", "trainer.devices=2", "force=[mvae]")
    assert list(S.rank_config(cfg, {}).force) == ["mvae"]                   # rank 0 rebuilds
    child = S.rank_config(cfg, {"LOCAL_RANK": "1", "NODE_RANK": "0", "WORLD_SIZE": "2"})
    assert list(child.force) == [] and list(cfg.force) == ["mvae"]           # the child reads rank 0's rebuild
    with pytest.raises(ValueError, match="run_until=targets"):
        S.rank_config(cfg, SLURM)
    assert S.rank_config(_compose("trainer=ddp"), SLURM).force == []        # without force: fine


# --- slow: the other launch shapes ---------------------------------------------------------------

def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stage_lines(out: str, stage: str) -> list[str]:
    return re.findall(rf"stage {stage} +\w+ (cache hit|computed)", out)


@pytest.mark.slow
def test_rollout_eval_runs_on_rank_zero_while_the_other_rank_waits(tmp_path):
    proc = _train(tmp_path, "+experiment=smoke", "trainer=ddp", "trainer.devices=2", "eval=smoke")
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-4000:]
    run_dir = tmp_path / "out" / "smoke"
    assert (run_dir / "eval" / "results_8.md").is_file()
    assert out.count("rollout eval at step 8") == 1                       # rank 0 only
    metrics = json.loads((run_dir / "metrics.json").read_text())["metrics"]
    assert "policy/eval/single_arm/Lift/success" in metrics and metrics["policy/steps"] == 8


@pytest.mark.slow
def test_torchrun_ranks_started_together_build_each_upstream_stage_once(tmp_path):
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc_per_node=2", str(ROOT / "train.py"),
           "+experiment=smoke", "trainer=ddp", "trainer.devices=2", "eval=none", "num_threads=1",
           f"paths.output_dir={tmp_path / 'out'}", "trainer.enable_progress_bar=false"]
    proc = subprocess.run(cmd, cwd=tmp_path, env={**_env(tmp_path), "OMP_NUM_THREADS": "1"}, capture_output=True,
                          text=True, timeout=600)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 0, out[-4000:]
    for stage in ("demos", "lam", "codes", "mvae", "targets"):
        assert sorted(_stage_lines(out, stage)) == ["cache hit", "computed"], stage   # one builds, one waits
    assert sorted(re.findall(r"policy fit: rank (\d) of 2 \(DDPStrategy\)", out)) == ["0", "1"]
    assert out.count("uvt stages") == 1
    assert json.loads((tmp_path / "out" / "smoke" / "metrics.json").read_text())["metrics"]["policy/steps"] == 8


@pytest.mark.slow
@pytest.mark.parametrize("multirun", [False, True])
def test_slurm_tasks_form_one_process_group_without_relaunch(tmp_path, multirun):
    """Two processes with the environment srun gives two tasks of one job (as submitit's launcher
    runs each sweep job): Lightning picks SLURMEnvironment and launches nothing; the multirun guard
    lets a SLURM job through."""
    port = str(_free_port())
    args = [sys.executable, str(ROOT / "train.py"), *(["-m"] if multirun else []), "+experiment=smoke",
            "trainer=ddp", "trainer.devices=2", "eval=none", "num_threads=1", f"paths.output_dir={tmp_path / 'out'}",
            "trainer.enable_progress_bar=false", "run_name=slurm"]
    procs = []
    for rank in (0, 1):
        env = {**_env(tmp_path), "SLURM_NTASKS": "2", "SLURM_NTASKS_PER_NODE": "2", "SLURM_PROCID": str(rank),
               "SLURM_LOCALID": str(rank), "SLURM_NODEID": "0", "SLURM_NNODES": "1", "SLURM_NODELIST": "127.0.0.1",
               "SLURM_JOB_ID": "4242", "SLURM_JOB_NAME": "uvt", "MASTER_PORT": port, "OMP_NUM_THREADS": "1"}
        procs.append(subprocess.Popen(args, cwd=tmp_path, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                      text=True))
    outs = [p.communicate(timeout=600)[0] for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs[0][-3000:] + outs[1][-3000:]
    out = "".join(outs)
    assert "train_ddp_process" not in out                               # nothing re-launched
    fits = re.findall(r"policy fit: rank (\d) of 2 \(DDPStrategy\), sampler \w+, \d+ batches per epoch on this "
                      r"rank, run dir (\S+)", out)
    assert sorted(f[0] for f in fits) == ["0", "1"] and fits[0][1] == fits[1][1]
    assert json.loads((Path(fits[0][1]) / "metrics.json").read_text())["metrics"]["policy/steps"] == 8
