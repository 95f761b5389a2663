"""Lightning Trainer arguments from ``cfg.trainer``, distributed-launch checks and process ranks
(docs/scaleout.md). The stages ask here for their ``lightning.Trainer`` keyword arguments."""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping
from typing import Any

from omegaconf import DictConfig, OmegaConf

from uvt.core.config import to_plain

log = logging.getLogger(__name__)

# Keys that only make sense for a multi-process fit (dropped for the single-process upstream builds).
DISTRIBUTED_TRAINER_KEYS = ("strategy", "num_nodes", "sync_batchnorm", "use_distributed_sampler", "plugins")
# FSDPStrategy arguments that take a set of module classes; the config lists them by import path.
FSDP_CLASS_SET_KEYS = ("auto_wrap_policy", "activation_checkpointing_policy")
# Strategies whose launcher does not re-execute the script (they fork/spawn workers in-process).
IN_PROCESS_START = ("spawn", "fork", "forkserver", "notebook")


def trainer_kwargs(cfg: DictConfig, single_process: bool = False) -> dict:
    """``lightning.Trainer`` kwargs from ``cfg.trainer``.

    ``single_process=True`` is what the upstream LAM / MVAE builds ask for: they train inside a
    file-locked cache build, so they must never start a process group. Whatever the trainer config
    says (``trainer=ddp``, ``trainer=fsdp``, ``devices=N``), they get the default strategy on one
    device. Under Lightning's DDP launcher the extra ranks are started only when the *policy* fit
    begins; they re-run the pipeline, find every upstream stage in the cache and join that fit.
    (Were an upstream stage to use DDP, its children would wait for the cache lock that rank 0 holds
    while rank 0 waits for them to join the process group: a deadlock.)

    Resolved here: ``precision: auto`` (bf16-mixed on a bf16-capable CUDA device, else 32-true),
    ``deterministic: auto`` (true on CPU, false on CUDA), a ``strategy`` node with ``_target_`` (the
    strategy object; FSDP's ``auto_wrap_policy`` / ``activation_checkpointing_policy`` given as lists
    of class import paths become the class sets FSDP expects), and ``activation_checkpointing: true``
    (FSDP: checkpoint every auto-wrapped layer)."""
    t = dict(to_plain(cfg.trainer))
    ckpt_layers = bool(t.pop("activation_checkpointing", False))   # uvt's key, not a Trainer argument
    cuda = _uses_cuda(t.get("accelerator", "auto"))
    if t.get("precision") == "auto":
        t["precision"] = "bf16-mixed" if cuda and _bf16_supported() else "32-true"
    if t.get("deterministic") == "auto":
        t["deterministic"] = not cuda
    if single_process:
        for k in DISTRIBUTED_TRAINER_KEYS:
            t.pop(k, None)
        t["devices"] = _one_device(t.get("devices", "auto"))
        return t
    check_launch(t, hydra_multirun=_hydra_multirun(), environ=os.environ)
    strategy = t.get("strategy")
    if isinstance(strategy, Mapping):
        t["strategy"] = build_strategy(strategy, activation_checkpointing=ckpt_layers)
    elif ckpt_layers:
        raise ValueError("trainer.activation_checkpointing=true needs trainer=fsdp: FSDPStrategy checkpoints "
                         "the auto-wrapped layers (trainer.strategy.auto_wrap_policy)")
    _check_fsdp_eval(cfg, t)
    return t


def build_strategy(node: Mapping, activation_checkpointing: bool = False):
    """The strategy object a ``trainer.strategy`` node with ``_target_`` names (called directly, so the
    strategy's own argument errors reach the user unwrapped; nested ``_target_`` nodes such as
    ``timeout: {_target_: datetime.timedelta, minutes: 120}`` are instantiated first)."""
    from hydra.utils import get_class, instantiate

    node = dict(node)
    if "_target_" not in node:
        raise ValueError(f"trainer.strategy must be a strategy name (ddp, fsdp, ...) or a node with _target_, "
                         f"got keys {sorted(node)}")
    cls = get_class(node.pop("_target_"))
    kwargs = {k: instantiate(v) if isinstance(v, Mapping) and "_target_" in v else v for k, v in node.items()}
    from lightning.pytorch.strategies import FSDPStrategy

    fsdp = issubclass(cls, FSDPStrategy)
    if fsdp:
        if isinstance(kwargs.get("mixed_precision"), Mapping):
            kwargs["mixed_precision"] = _fsdp_mixed_precision(kwargs["mixed_precision"])
        for k in FSDP_CLASS_SET_KEYS:
            if isinstance(kwargs.get(k), (list, tuple)):
                kwargs[k] = _class_set(kwargs[k], f"trainer.strategy.{k}")
        if activation_checkpointing and kwargs.get("activation_checkpointing_policy") is None:
            if not kwargs.get("auto_wrap_policy"):
                raise ValueError("trainer.activation_checkpointing=true checkpoints the auto-wrapped layers, but "
                                 "trainer.strategy.auto_wrap_policy is empty: list the layer classes there")
            kwargs["activation_checkpointing_policy"] = set(kwargs["auto_wrap_policy"])
    elif activation_checkpointing:
        raise ValueError(f"trainer.activation_checkpointing=true needs an FSDPStrategy, got {cls.__name__}: "
                         "use trainer=fsdp")
    return cls(**kwargs)


def _fsdp_mixed_precision(node: Mapping):
    """torch's FSDP ``MixedPrecision`` from a node whose ``*_dtype`` entries name torch dtypes."""
    import torch
    from torch.distributed.fsdp import MixedPrecision

    kw = dict(node)
    for k, v in kw.items():
        if k.endswith("_dtype") and isinstance(v, str):
            dtype = getattr(torch, v, None)
            if not isinstance(dtype, torch.dtype):
                raise ValueError(f"trainer.strategy.mixed_precision.{k}={v!r} is not a torch dtype "
                                 "(float32, bfloat16, float16)")
            kw[k] = dtype
    return MixedPrecision(**kw)


def _class_set(paths, what: str) -> set:
    from hydra.utils import get_class

    out = set()
    for p in paths:
        try:
            out.add(get_class(p) if isinstance(p, str) else p)
        except Exception as e:  # hydra wraps the ImportError; name the key and the path
            raise ValueError(f"{what}: cannot import the layer class {p!r} ({e}); give the full import path, "
                             f"e.g. transformers.models.gemma.modeling_gemma.GemmaDecoderLayer") from None
    return out


def _uses_cuda(accelerator: Any) -> bool:
    import torch

    if isinstance(accelerator, str) and accelerator in ("gpu", "cuda"):
        return True
    return accelerator == "auto" and torch.cuda.is_available()


def _bf16_supported() -> bool:
    import torch

    return torch.cuda.is_available() and torch.cuda.is_bf16_supported()


def _one_device(devices: Any) -> Any:
    """The single device of an upstream build: the first listed one ([2, 3] or "2,3" -> [2]), else 1."""
    if isinstance(devices, (list, tuple)) and devices:
        return [int(devices[0])]
    if isinstance(devices, str) and "," in devices:
        return [int(devices.split(",")[0])]
    return 1


def devices_per_node(t: Mapping) -> int:
    """How many processes per node a trainer config starts (Lightning's meaning of ``devices``)."""
    import torch

    d = t.get("devices", "auto")
    cpu = not _uses_cuda(t.get("accelerator", "auto"))
    if isinstance(d, (list, tuple)):
        return len(d)
    if isinstance(d, str) and "," in d:
        return len([x for x in d.split(",") if x.strip()])
    if d in ("auto", -1, "-1"):
        return 1 if cpu else max(1, torch.cuda.device_count())
    try:
        return int(d)
    except (TypeError, ValueError):
        raise ValueError(f"trainer.devices={d!r}: expected a count (2), a list of device ids ([0, 1]), "
                         f"'0,1', -1 or auto") from None


def _strategy_relaunches(strategy: Any) -> bool:
    """Whether a multi-device fit with this strategy re-executes the script (Lightning's subprocess
    launcher: ddp, fsdp, deepspeed, auto) rather than forking/spawning in-process workers."""
    if strategy is None:
        return True
    if isinstance(strategy, str):
        return not any(s in strategy for s in IN_PROCESS_START)
    if isinstance(strategy, Mapping):
        return str(strategy.get("start_method", "popen")) not in IN_PROCESS_START
    return getattr(strategy, "_start_method", "popen") not in IN_PROCESS_START


def external_launcher(environ: Mapping[str, str]) -> str | None:
    """'SLURM' or 'torchrun' when the ranks are started by the cluster (one task per rank, Lightning
    launches nothing), else None."""
    if "TORCHELASTIC_RUN_ID" in environ and "RANK" in environ:
        return "torchrun"
    if "SLURM_NTASKS" in environ and environ.get("SLURM_JOB_NAME") not in ("bash", "interactive"):
        return "SLURM"
    return None


def check_launch(t: Mapping, hydra_multirun: bool, environ: Mapping[str, str]) -> None:
    """Refuse a local Hydra multirun (``-m``) whose trainer starts several processes per node.

    Lightning's DDP launcher starts ranks > 0 by re-executing ``sys.argv`` (Hydra-aware: it appends
    ``hydra.run.dir=...``); under ``-m`` that argv is the whole sweep, so every child launches its
    own sweep instead of joining the job (Lightning-AI/pytorch-lightning#11300). Under SLURM or
    torchrun the cluster starts one task per rank and nothing is re-executed, which is fine."""
    if not hydra_multirun or devices_per_node(t) <= 1 or not _strategy_relaunches(t.get("strategy")):
        return
    if external_launcher(environ):
        return
    raise RuntimeError(
        f"a Hydra multirun (-m) with trainer.devices={t.get('devices')!r} ({devices_per_node(t)} processes per "
        "job) is not supported on a local machine: Lightning's DDP launcher starts the extra ranks by "
        "re-running the command line, which under -m re-runs the whole sweep "
        "(Lightning-AI/pytorch-lightning#11300). Fix: sweep on SLURM with one task per device "
        "(-m hydra/launcher=slurm hydra.launcher.tasks_per_node=N hydra.launcher.gpus_per_node=N "
        "trainer.devices=N; hydra/launcher=submitit_slurm takes the same keys), or run each sweep point as "
        "its own command without -m, or sweep with trainer.devices=1. See docs/scaleout.md.")


def _hydra_multirun() -> bool:
    """Whether this process runs a Hydra multirun job. Read from Hydra's global state on purpose:
    Lightning's launcher reads the same state to rewrite the children's command line."""
    try:
        from hydra.core.hydra_config import HydraConfig
        from hydra.types import RunMode
    except ImportError:  # pragma: no cover - hydra is a hard dependency
        return False
    return HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN


def _check_fsdp_eval(cfg: DictConfig, t: Mapping) -> None:
    from lightning.pytorch.strategies import FSDPStrategy

    s = t.get("strategy")
    fsdp = isinstance(s, FSDPStrategy) or (isinstance(s, str) and s.startswith("fsdp"))
    ev = cfg.get("eval")
    if fsdp and ev is not None and ev.get("enabled", True) and devices_per_node(t) * int(t.get("num_nodes", 1)) > 1:
        raise ValueError("rollout evaluation during an FSDP fit would hang: rank 0 runs the rollouts alone, but "
                         "every forward pass of a sharded model needs all ranks. Set eval=none and evaluate "
                         "the final policy.ckpt afterwards (python eval.py ckpt_path=<run dir>/policy.ckpt)")


def global_rank(environ: Mapping[str, str] | None = None) -> int:
    """This process's rank in a distributed job (0 when there is none): the process group's once it
    exists; before that what the launcher put in the environment (torchrun: RANK; SLURM:
    SLURM_PROCID; Lightning's DDP launcher: LOCAL_RANK of the children it starts on node 0, and on
    the other nodes of a manual multi-node launch, whose global rank is not known yet, -1)."""
    import torch.distributed as dist

    if environ is None:
        if dist.is_available() and dist.is_initialized():
            return int(dist.get_rank())
        environ = os.environ
    launcher = external_launcher(environ)
    if launcher == "torchrun":
        return int(environ["RANK"])
    if launcher == "SLURM":
        return int(environ.get("SLURM_PROCID", 0))
    if "LOCAL_RANK" in environ:
        return int(environ["LOCAL_RANK"]) if int(environ.get("NODE_RANK", 0)) == 0 else -1
    return 0


def is_global_zero(environ: Mapping[str, str] | None = None) -> bool:
    """True in the process that reports (stage table, metrics.json): rank 0, or a single process."""
    return global_rank(environ) == 0


def rank_config(cfg: DictConfig, environ: Mapping[str, str] | None = None) -> DictConfig:
    """The config this process runs the pipeline with (called first by ``uvt.pipeline.run``).

    Checks a multirun against the trainer (``check_launch``) before any stage runs. A rank > 0 that
    Lightning's DDP launcher started re-runs the pipeline only to join the policy fit: rank 0 has
    already built (and, with ``force``, rebuilt) every upstream stage, so this rank drops ``force``
    and reads them from the cache. Ranks started together by SLURM / torchrun cannot order a forced
    rebuild among themselves (one might read the old artifact while another replaces it): refused."""
    environ = os.environ if environ is None else environ
    check_launch(to_plain(cfg.trainer) if "trainer" in cfg else {}, hydra_multirun=_hydra_multirun(), environ=environ)
    force = list(cfg.get("force") or [])
    if not force:
        return cfg
    launcher = external_launcher(environ)
    world = int(environ.get("WORLD_SIZE") or environ.get("SLURM_NTASKS") or 1)
    if launcher and world > 1:
        raise ValueError(f"force={force} with {world} ranks started by {launcher}: the ranks would race on the "
                         "rebuilt artifacts. Rebuild them first in a single-task run (python train.py ... "
                         f"run_until=targets force={force}), then start the distributed job without force")
    rank = global_rank(environ)
    if rank == 0:
        return cfg
    log.info("rank %d: force=%s was applied by rank 0 before this rank started; reading those stages "
             "from the cache", rank, force)
    return OmegaConf.merge(cfg, {"force": []})
