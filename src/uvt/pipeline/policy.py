"""The policy stage: train the VLA on the cached upstream artifacts, inside the run directory.

Unlike the upstream stages it is not content-cached: it is the job itself. It resumes from
``<run dir>/checkpoints/last.ckpt`` (optimizer, schedule, step, callback state, RNG streams and the
loader's position in its epoch: ``uvt.core.resume``) when ``resume`` allows, exactly where it
stopped, and leaves ``<run dir>/policy.ckpt``, the final weights that ``uvt.policy.load_policy`` and
the evaluation command read.
"""

from __future__ import annotations

import json
import logging
import shutil

import lightning as L
import numpy as np
from omegaconf import DictConfig

from uvt.core.config import drop_null_options, to_plain
from uvt.core.fileio import write_json_atomic
from uvt.core.progress import progress_bar
from uvt.core.resume import TrainingStreams, with_atomic_checkpoints
from uvt.core.runfiles import CHECKPOINTS_DIR, FINAL_POLICY, LAST_CKPT, forget_resumes
from uvt.pipeline import loggers as LG
from uvt.pipeline import trainer as T
from uvt.pipeline.base import STAGE_ORDER, Stage
from uvt.pipeline.stages import datamodule

log = logging.getLogger(__name__)

FINAL = FINAL_POLICY
INIT_REPORT = "init_from.json"   # which tensors the initial weights gave, and which were skipped and why


def policy_config(cfg: DictConfig) -> dict:
    keys = ("backbone", "head", "target", "policy", "seed")
    out = drop_null_options({k: to_plain(cfg[k]) for k in keys if k in cfg})   # off options: the keys they had
    init = out.get("policy", {}).get("init_from")
    if init is not None:   # a user's checkpoint: its content keys the policy, not its path
        from uvt.policy.transfer import checkpoint_digest

        out["policy"] = {**out["policy"], "init_from": None, "init_from_sha": checkpoint_digest(init)}
    return out


def init_source(cfg: DictConfig, ctx) -> tuple[str, str] | None:
    """(what, checkpoint) the policy starts from: the pretrain stage's artifact or ``policy.init_from``."""
    init = cfg.policy.get("init_from")
    if cfg.get("pretrain") is not None:
        if init is not None:
            raise ValueError(f"policy.init_from={init} and +pretrain={cfg.pretrain.get('name')} both give the "
                             "policy's initial weights: choose one")
        return "pretrain", str(ctx.path_of("pretrain"))
    return ("policy.init_from", str(init)) if init is not None else None


def build_module(cfg: DictConfig, dm, ctx):
    """A fresh VLAModule for this config and datamodule."""
    from uvt.policy.build import build_policy

    target = cfg.target.name
    mvae_artifact = lam_meta = None
    if target == "uvt":
        mvae_artifact = ctx.path_of("mvae")
    if target == "two_head":
        codes = json.loads((ctx.path_of("codes") / "stage_metrics.json").read_text())
        lam_meta = {"num_tokens": codes["num_tokens"], "codebook_size": codes["codebook_size"]}
    # The tokenizer must know every word the augmentation can produce.
    instructions = sorted({*dm.instructions, *(p for ps in dm.paraphrases.values() for p in ps)})
    return build_policy(cfg.backbone, cfg.head, cfg.target, action_stats=dm.norm_stats["action"],
                        proprio_stats=dm.norm_stats["proprio"], chunk=int(cfg.data.chunk), action_dim=dm.action_dim,
                        proprio_dim=dm.proprio_dim, num_views=len(cfg.data.cameras),
                        image_size=int(cfg.data.image_size), instructions=instructions,
                        mvae_artifact=mvae_artifact, lam_meta=lam_meta,
                        optim_cfg=to_plain(cfg.policy.get("optim")) or None, seed=int(cfg.seed),
                        u_train=_u_train(cfg, dm, ctx), augment=to_plain(cfg.policy.get("augment")))


def _u_train(cfg: DictConfig, dm, ctx):
    """The valid rows of targets.npz that belong to training demos (target.standardize's statistics)."""
    if cfg.target.name != "uvt" or cfg.target.get("standardize", "none") == "none":
        return None
    from uvt.data.artifacts import load_targets

    targets = load_targets(ctx.path_of("targets") / "targets.npz")
    train = {d.key for d in dm.demo_set.splits["train"]}
    rows = targets["valid"] & np.isin(targets["demo"], sorted(train))
    return targets["u"][rows]


def policy_datamodule(cfg: DictConfig, ctx):
    kw = {}
    if cfg.target.name == "two_head":
        kw["codes_file"] = ctx.codes_file()
    if cfg.target.name == "uvt":
        kw["targets_file"] = ctx.path_of("targets") / "targets.npz"
    return datamodule(cfg, ctx.path_of("demos"), **kw)


def train_policy(ctx, run_dir, key: str) -> dict:
    """Train (or resume) the policy of ``ctx.cfg`` in ``run_dir``; its metrics (eval history included)."""
    cfg = ctx.cfg
    ckpt_dir = run_dir / CHECKPOINTS_DIR
    last = ckpt_dir / LAST_CKPT
    resume = cfg.get("resume", "auto")
    if resume not in ("auto", True, False):
        raise ValueError(f"resume={resume!r}; valid: auto | true | false")
    key_file = ckpt_dir / "policy_key"
    stale = key_file.is_file() and key_file.read_text().strip() != key
    if stale and resume is True:
        raise ValueError(f"resume=true but {ckpt_dir} belongs to another policy config (key "
                         f"{key_file.read_text().strip()} != {key}); use another run_name or resume=auto")
    # Under DDP only rank 0 clears and claims the checkpoint dir: other ranks read the same files.
    if T.is_global_zero():
        if (resume is False or stale) and ckpt_dir.exists():
            if stale:
                log.warning("%s holds checkpoints of another config: starting the policy over", ckpt_dir)
            shutil.rmtree(ckpt_dir)
        ckpt_dir.mkdir(parents=True, exist_ok=True)
        key_file.write_text(key)
    ckpt_path = str(last) if resume in ("auto", True) and last.is_file() else None
    if resume is True and ckpt_path is None:
        raise FileNotFoundError(f"resume=true but there is no {last}; run without resume to start fresh")

    if ckpt_path is None and T.is_global_zero():
        forget_resumes(run_dir, "policy")     # earlier resumes of checkpoints just thrown away
    L.seed_everything(int(cfg.seed), workers=True, verbose=False)
    dm = policy_datamodule(cfg, ctx)
    module = build_module(cfg, dm, ctx)
    init = init_source(cfg, ctx)
    init_report = None
    if init is not None and ckpt_path is None:
        from uvt.policy.transfer import init_from_checkpoint

        init_report = init_from_checkpoint(module, init[1], what=init[0])
        if T.is_global_zero():
            write_json_atomic(run_dir / INIT_REPORT, init_report)
    elif init is not None:   # last.ckpt holds the fine-tuned weights: loading the initial ones would undo them
        log.info("resuming from %s: the %s weights are not loaded again", ckpt_path, init[0])
    elif ckpt_path is None and T.is_global_zero():   # a fresh start from random init: no earlier run's report
        (run_dir / INIT_REPORT).unlink(missing_ok=True)
    p = cfg.policy
    checkpoint = L.pytorch.callbacks.ModelCheckpoint(dirpath=ckpt_dir, save_last=True, save_top_k=0,
                                                     every_n_train_steps=int(p.ckpt_every))
    from uvt.eval.callback import RolloutEvalCallback

    rollout = RolloutEvalCallback.from_config(to_plain(cfg.get("eval")), output_dir=run_dir / "eval")
    extra = [rollout] if rollout else []
    if p.get("ema_decay"):
        # Lightning's EMA of the weights; use_buffers=False keeps the normalisation statistics exact.
        extra.append(L.pytorch.callbacks.EMAWeightAveraging(decay=float(p.ema_decay), use_buffers=False))
    # First in the list: it captures the RNG streams at each batch end before any other callback runs.
    streams = TrainingStreams(record_to=(run_dir, "policy"))
    kw = with_atomic_checkpoints(T.trainer_kwargs(cfg))
    # Logging (uvt.loggers, docs/logging.md): CSV in <run dir>/logs always, wandb with logger=wandb;
    # a resumed run continues both. The progress display replaces Lightning's default bar.
    lcfg = LG.logger_config(cfg)
    kw.setdefault("log_every_n_steps", int(lcfg["log_every_n_steps"]))
    if kw.get("enable_progress_bar", True):
        extra.append(progress_bar(lcfg, int(p.max_steps)))
    logging_ = LG.policy_loggers(cfg, run_dir, lcfg, resuming=ckpt_path is not None, meta=LG.run_meta(ctx, key))
    ok = False
    metrics: dict = {}
    try:
        trainer = L.Trainer(**kw, max_steps=int(p.max_steps), val_check_interval=int(p.val_every),
                            check_val_every_n_epoch=None, limit_val_batches=p.get("limit_val_batches"),
                            callbacks=[streams, checkpoint, *extra, *logging_.callbacks], default_root_dir=str(run_dir),
                            logger=logging_.loggers, num_sanity_val_steps=0, enable_model_summary=False)
        if ckpt_path:
            log.info("resuming the policy from %s", ckpt_path)
        trainer.fit(module, datamodule=dm, ckpt_path=ckpt_path)
        # weights_only=False: the full state, as before (explicit, or Lightning logs that it chose the default)
        trainer.save_checkpoint(run_dir / FINAL, weights_only=False)
        metrics = {k: float(v) for k, v in trainer.callback_metrics.items() if k.startswith(("val/", "eval/"))}
        metrics["steps"] = int(trainer.global_step)
        if init_report is not None:
            metrics.update({f"init/{k}": init_report[k] for k in ("loaded_tensors", "loaded_params", "policy_tensors")})
            metrics["init/skipped"] = len(init_report["skipped"])
        if streams.resumed_from is not None:
            metrics["resumed_from_step"] = streams.resumed_from
        if rollout is not None and rollout.last_eval_step is not None:
            metrics["eval_history"] = {str(k): v for k, v in sorted(rollout.history.items())}
            table = run_dir / "eval" / f"results_{rollout.last_eval_step}.md"
            metrics["eval_table"] = str(table)
        ok = True
    finally:
        logging_.finish(metrics, ok=ok)
    return metrics


POLICY_STAGE = Stage("policy", STAGE_ORDER[:-1], policy_config, train_policy, cached=False, artifact=FINAL)
