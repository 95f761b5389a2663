"""The pretrain stage (``+pretrain=<name>``, conf/pretrain/; docs/pretrain.md): the run's backbone and
head trained on action targets from other demos, which the policy stage then fine-tunes.

* Its demos: each entry of ``pretrain.data`` is a ``conf/data`` node, collected (or read from its
  ``demos_dir``) exactly as the demos stage would for that data config, under that stage's key, so the
  same demos serve every run and every other use of that data config.
* Its key: the ``pretrain`` node (schedule, dataset keys, the demos keys), the run's backbone and head,
  and ``upstream_seed`` (as the LAM's and the MVAE's): never the fine-tune's target, nor its seed
  when ``upstream_seed`` is fixed (the benchmark), so every variant and seed of a sweep shares it.
* Resumable: it trains in the cache's ``.work-<key>`` dir with a checkpoint every 5 % of its steps; a
  killed build continues from the last one, exactly (``uvt.core.resume``). Nothing is published
  until it finishes (``uvt.core.cache``).

The artifact is ``pretrain.ckpt`` (a VLAModule checkpoint, weights only), which the policy stage loads
with ``uvt.policy.transfer.init_from_checkpoint`` before its first step.
"""

from __future__ import annotations

import logging
import shutil
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from uvt.core.config import to_plain
from uvt.pipeline.base import Context, Stage, StageResult, run_stage
from uvt.pipeline.stages import CACHED_STAGES, _dev_run, stage_ckpt_every, upstream_seed
from uvt.pipeline.trainer import trainer_kwargs

log = logging.getLogger(__name__)

PRETRAIN_CKPT = "pretrain.ckpt"
RESUME_DIR = "checkpoints"
# The data keys that shape the pretraining batches (DemoDataModule.from_config), besides the demos' key.
DATASET_KEYS = ("chunk", "frame_gap", "key_map", "cameras", "tasks", "seed", "train_fraction", "format",
                "feature_map")
SCHEDULE_KEYS = ("max_steps", "batch_size", "val_every", "limit_val_batches", "optim")
DEMOS_STAGE = next(s for s in CACHED_STAGES if s.name == "demos")


def _node(cfg: DictConfig) -> dict:
    p = to_plain(cfg.pretrain)
    if not isinstance(p, dict):
        raise ValueError(f"pretrain must be a conf/pretrain node (+pretrain=<name>, e.g. libero_other), got {p!r}")
    missing = [k for k in ("data", "target", *SCHEDULE_KEYS[:2]) if k not in p]
    if missing:
        raise ValueError(f"pretrain: missing key(s) {missing} (see conf/pretrain/libero_other.yaml)")
    if not isinstance(p["data"], dict) or not p["data"]:
        raise ValueError("pretrain.data must map names to conf/data nodes (e.g. libero_object: {...}); got "
                         f"{p['data']!r}")
    if (p["target"] or {}).get("name") != "action":
        raise ValueError(f"pretrain.target must be the action target (its weights start every target's "
                         f"fine-tune), got {(p['target'] or {}).get('name')!r}")
    if int(p["max_steps"]) < 1:
        raise ValueError(f"pretrain.max_steps must be >= 1, got {p['max_steps']}")
    return p


def _data_cfg(data: dict) -> DictConfig:
    """The config the demos stage reads (``data``, ``force``) for one pretraining demo set."""
    return OmegaConf.create({"data": data, "force": []})   # force=[demos] is about the run's own demos


def _demos_key(cfg: DictConfig) -> str:
    """The demos stage's key for ``cfg.data`` (a provided demos_dir: its own key), without building."""
    from uvt.core.config import stage_key

    given = DEMOS_STAGE.provided(Context(cfg, None, Path()))   # reads ctx.cfg alone
    if given is not None:
        return given.key
    return stage_key("demos", DEMOS_STAGE.config(cfg), {}, DEMOS_STAGE.version)


def pretrain_config(cfg: DictConfig) -> dict:
    p = _node(cfg)
    data = {}
    for name, d in sorted(p["data"].items()):
        data[name] = {"demos": _demos_key(_data_cfg(d)), **{k: d.get(k) for k in DATASET_KEYS}}
    return {"pretrain": {"data": data, "target": p["target"], **{k: p.get(k) for k in SCHEDULE_KEYS}},
            "backbone": to_plain(cfg.backbone), "head": to_plain(cfg.head), "seed": upstream_seed(cfg),
            **_dev_run(cfg)}


def pretrain_demos(ctx: Context) -> dict[str, StageResult]:
    """Each pretraining demo set, taken from the cache or collected there (the demos stage's builder)."""
    out = {}
    for name, d in sorted(_node(ctx.cfg)["data"].items()):
        sub = Context(_data_cfg(d), ctx.cache, ctx.run_dir)
        res = run_stage(sub, DEMOS_STAGE)
        log.info("pretrain demos %-16s %s %s", name, res.key, "cache hit" if res.hit else "computed")
        out[name] = res
    return out


def pretrain_datamodule(cfg: DictConfig, demos: dict[str, StageResult], **kwargs):
    """One DemoDataModule over every pretraining demo set (their HDF5 files side by side)."""
    from uvt.data.datamodule import DemoDataModule
    from uvt.data.dataset import find_demo_files
    from uvt.sim.tasks import get_task

    p = _node(cfg)
    entries = [p["data"][n] for n in sorted(p["data"])]
    for k in ("format", "key_map", "cameras", "chunk", "image_size"):
        values = {repr(e.get(k)) for e in entries}
        if len(values) > 1:
            raise ValueError(f"pretrain.data: every demo set needs the same {k} (one batch layout), "
                             f"got {sorted(values)}")
    if entries[0].get("format", "hdf5") != "hdf5":
        raise ValueError("pretrain.data: HDF5 demo sets only (format: hdf5)")
    files, paraphrases = [], {}
    for n, e in zip(sorted(p["data"]), entries):
        wanted = e.get("tasks")
        for f in find_demo_files(demos[n].path):
            task = f.name.split(".")[0].removesuffix("_demo")
            if wanted is not None and task not in wanted:
                continue
            files.append(f)
            try:
                paraphrases[task] = list(get_task(task).paraphrases)
            except KeyError:   # a user's task we do not know: no instruction augmentation
                pass
    first = entries[0]
    dm = DemoDataModule.from_config({**first, "tasks": None, "batch_size": int(p["batch_size"])}, files,
                                    paraphrases=paraphrases, **kwargs)
    dm.setup()
    return dm


def build_pretrain(ctx: Context, out: Path, key: str) -> dict:
    """Train the run's backbone and head on the pretraining demos in the build's work dir ``out``,
    continuing a killed build's last checkpoint there; leave ``pretrain.ckpt``."""
    import lightning as L

    from uvt.core.progress import progress_bar
    from uvt.core.resume import TrainingStreams, with_atomic_checkpoints
    from uvt.pipeline.loggers import CSVCheckpointSync, ResumableCSVLogger
    from uvt.policy.build import build_policy

    cfg = ctx.cfg
    p = _node(cfg)
    demos = pretrain_demos(ctx)
    seed = upstream_seed(cfg)
    L.seed_everything(seed, workers=True, verbose=False)
    dm = pretrain_datamodule(cfg, demos)
    instructions = sorted({*dm.instructions, *(q for qs in dm.paraphrases.values() for q in qs)})
    first = p["data"][sorted(p["data"])[0]]   # every demo set has its chunk, cameras and frame size
    module = build_policy(cfg.backbone, cfg.head, p["target"], action_stats=dm.norm_stats["action"],
                          proprio_stats=dm.norm_stats["proprio"], chunk=int(first["chunk"]), action_dim=dm.action_dim,
                          proprio_dim=dm.proprio_dim, num_views=len(first["cameras"]),
                          image_size=int(first["image_size"]), instructions=instructions,
                          optim_cfg=p.get("optim") or None, seed=seed)
    max_steps = int(p["max_steps"])
    last = out / RESUME_DIR / "last.ckpt"
    ckpt_path = str(last) if last.is_file() else None
    if ckpt_path is None:   # files of a build killed before its first checkpoint
        shutil.rmtree(out / RESUME_DIR, ignore_errors=True)
    csv = ResumableCSVLogger(out, name="logs/version_0", fresh=ckpt_path is None)
    streams = TrainingStreams(record_to=(ctx.run_dir, "pretrain"))
    checkpoint = L.pytorch.callbacks.ModelCheckpoint(dirpath=out / RESUME_DIR, save_last=True, save_top_k=0,
                                                     every_n_train_steps=stage_ckpt_every(max_steps))
    kw = with_atomic_checkpoints(trainer_kwargs(cfg, single_process=True))
    callbacks = [streams, checkpoint, CSVCheckpointSync(csv)]   # streams first: it captures the RNG at batch end
    if kw.get("enable_progress_bar", True):
        callbacks.append(progress_bar({}, max_steps))
    trainer = L.Trainer(**kw, max_steps=max_steps, val_check_interval=int(p.get("val_every") or max_steps),
                        check_val_every_n_epoch=None, limit_val_batches=p.get("limit_val_batches"),
                        callbacks=callbacks, logger=csv, num_sanity_val_steps=0, enable_model_summary=False,
                        default_root_dir=str(out))
    if ckpt_path:
        log.info("resuming the pretraining from %s", ckpt_path)
    trainer.fit(module, datamodule=dm, ckpt_path=ckpt_path)
    trainer.save_checkpoint(out / PRETRAIN_CKPT, weights_only=True)
    metrics = {k: float(v) for k, v in trainer.callback_metrics.items() if k.startswith("val/")}
    metrics.update(steps=int(trainer.global_step), tasks=len(dm.tasks),
                   demos={n: r.key for n, r in demos.items()},
                   train_demos=len(dm.demo_set.splits["train"]))
    if streams.resumed_from is not None:
        metrics["resumed_from_step"] = streams.resumed_from
    shutil.rmtree(out / RESUME_DIR, ignore_errors=True)   # only needed while training
    return metrics


PRETRAIN_STAGE = Stage("pretrain", (), pretrain_config, build_pretrain, resumable=True, artifact=PRETRAIN_CKPT)
