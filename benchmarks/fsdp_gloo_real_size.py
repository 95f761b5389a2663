"""FSDP over 2 CPU ranks (gloo) on the real-width policies at reduced depth (docs/scaleout.md#real-size).

Lightning's FSDPStrategy refuses a CPU accelerator ("The strategy `fsdp` requires a GPU
accelerator"), so ``trainer=fsdp`` itself cannot run here. This runs what that strategy sets up, with
torch's own FSDP, which does run on CPU: ``FullyShardedDataParallel`` with a ``ModuleWrapPolicy`` of
the classes in conf/trainer/fsdp.yaml, FULL_SHARD, use_orig_params, fp32 MixedPrecision, one AdamW
step (uvt's optimiser) on one sample per rank. Then:

* vla_adapter (regression head, uvt target: a deterministic loss): the consolidated weights after
  the step equal those of one process that took the same step on both samples as one batch;
* both: the consolidated full state dict (rank 0) saves as a policy checkpoint that load_policy reads.

    python scripts/make_real_size_dirs.py --out /tmp/models_l1 --layers 1
    python benchmarks/fsdp_gloo_real_size.py --dirs /tmp/models_l1 --families vla_adapter pi05
"""

from __future__ import annotations

import argparse
import json
import os
import socket
import sys
import tempfile
import time
from pathlib import Path

import torch
import torch.distributed as dist
import torch.multiprocessing as mp

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_real_size import build_uvt, conf, uvt_batch  # noqa: E402


def one_step(model, batch: dict) -> float:
    from uvt.policy.optim import build_optimizer

    opt = build_optimizer(model.backbone, [model.head, model.target], {**model.optim_cfg, "warmup_steps": 0},
                          total_steps=1)["optimizer"]
    model.train()
    torch.manual_seed(0)
    loss = model._step(batch)[2]["loss"]
    loss.backward()
    opt.step()
    return float(loss.detach())


def split(batch: dict, i: int) -> dict:
    return {k: v[i:i + 1] for k, v in batch.items()}


def rank_main(rank: int, family: str, dirs: str, port: int, out: str) -> None:
    import faulthandler

    from hydra.utils import get_class
    from torch.distributed.fsdp import FullStateDictConfig, MixedPrecision, ShardingStrategy, StateDictType
    from torch.distributed.fsdp import FullyShardedDataParallel as FSDP
    from torch.distributed.fsdp.wrap import ModuleWrapPolicy

    faulthandler.enable()   # a crash inside a collective prints where it happened
    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    torch.set_num_threads(1)
    dist.init_process_group("gloo", rank=rank, world_size=2)
    model = build_uvt(family, Path(dirs))        # same seed on both ranks: the same initial weights
    classes = {get_class(p) for p in conf("trainer", "fsdp")["strategy"]["auto_wrap_policy"]}
    fp32 = MixedPrecision(param_dtype=torch.float32, reduce_dtype=torch.float32, buffer_dtype=torch.float32)
    t = time.perf_counter()
    wrapped = FSDP(LossOf(model), auto_wrap_policy=ModuleWrapPolicy(classes), mixed_precision=fp32,
                   sharding_strategy=ShardingStrategy.FULL_SHARD, use_orig_params=True, device_id=torch.device("cpu"))
    n_units = sum(1 for m in wrapped.modules() if isinstance(m, FSDP))
    local = sum(p.numel() for p in wrapped.parameters())   # this rank's shard (use_orig_params views)
    batch = split(uvt_batch(2), rank)
    from uvt.policy.optim import build_optimizer

    # use_orig_params: the original parameters (now views of this rank's shard) go to uvt's optimiser.
    opt = build_optimizer(model.backbone, [model.head, model.target], {**model.optim_cfg, "warmup_steps": 0},
                          total_steps=1)["optimizer"]
    wrapped.train()
    torch.manual_seed(0)
    loss = wrapped(batch)
    print(f"rank {rank}: forward done", flush=True)
    loss.backward()
    print(f"rank {rank}: backward done", flush=True)
    opt.step()
    step_s = time.perf_counter() - t
    # offload_to_cpu=False: the parameters are on the CPU already (True segfaults in torch 2.13 on CPU ranks).
    cfg = FullStateDictConfig(offload_to_cpu=False, rank0_only=True)
    with FSDP.state_dict_type(wrapped, StateDictType.FULL_STATE_DICT, cfg):
        full = {k.removeprefix("model."): v for k, v in wrapped.state_dict().items()}
    losses = [None, None]
    dist.all_gather_object(losses, float(loss.detach()))
    if rank == 0:
        Path(out).write_text(json.dumps({"units": n_units, "rank0_shard_params": local, "losses": losses,
                                         "wrap_and_step_s": step_s}))
        torch.save({"hyper_parameters": dict(model.hparams), "state_dict": full}, Path(out).with_suffix(".ckpt"))
    dist.barrier()
    dist.destroy_process_group()


class LossOf(torch.nn.Module):
    """uvt's training loss as a forward, so the FSDP root's forward (which all-gathers the root unit)
    runs it: Lightning's strategies redirect training_step through the wrapped module the same way."""

    def __init__(self, model):
        super().__init__()
        self.model = model

    def forward(self, batch: dict):
        return self.model._step(batch)[2]["loss"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def check(family: str, dirs: Path) -> dict:
    from uvt.policy import load_policy

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "rank0.json"
        mp.spawn(rank_main, args=(family, str(dirs), free_port(), str(out)), nprocs=2, join=True)
        res = json.loads(out.read_text())
        sharded = torch.load(out.with_suffix(".ckpt"), weights_only=True)["state_dict"]
        policy = load_policy(out.with_suffix(".ckpt"))
        res["load_policy"] = "ok"
        if family == "vla_adapter":   # deterministic loss: one process, both samples as one batch
            ref = build_uvt(family, dirs)
            res["single_process_loss"] = one_step(ref, uvt_batch(2))
            res["mean_rank_loss"] = sum(res["losses"]) / 2
            # AdamW's first step moves every element by about +-lr whatever its gradient's size, so an
            # element whose gradient is ~0 can go either way: count those apart from the maximum.
            floats = {k: v for k, v in ref.state_dict().items() if v.is_floating_point()}
            diffs = {k: (sharded[k].float() - v.float()).abs() for k, v in floats.items()}
            res["max_weight_diff_vs_single_process"] = max(d.max().item() for d in diffs.values())
            res["elements_differing_over_1e-6"] = sum(int((d > 1e-6).sum()) for d in diffs.values())
            res["elements"] = sum(d.numel() for d in diffs.values())
        del policy
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dirs", type=Path, required=True, help="reduced-depth dirs (make_real_size_dirs.py --layers 1)")
    ap.add_argument("--families", nargs="+", default=["vla_adapter"], choices=["vla_adapter", "pi05"])
    args = ap.parse_args()
    torch.set_num_threads(1)
    for family in args.families:
        print(family, json.dumps(check(family, args.dirs)), flush=True)


if __name__ == "__main__":
    main()
