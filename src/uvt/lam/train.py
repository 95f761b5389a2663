"""train_lam: check the config and first batch, fit with Lightning, measure quality, save.

Writes ``<out_dir>/lam.pt`` (plain checkpoint, see ``build.save_lam``) and
``<out_dir>/lam_metrics.json``; Lightning's own logs go to ``<out_dir>/logs`` (CSV) unless
``trainer_kwargs`` names a logger. With ``ckpt_every`` it also keeps ``<out_dir>/checkpoints/last.ckpt``
(the full training state, ``uvt.core.resume``) and a call on the same ``out_dir`` continues from it.
"""

from __future__ import annotations

import inspect
import json
import logging
import os
import shutil
import time
from pathlib import Path

import lightning as L

from uvt.core.config import plain_mapping
from uvt.core.progress import progress_bar
from uvt.core.resume import TrainingStreams, with_atomic_checkpoints

from .batch import lam_inputs
from .build import save_lam
from .metrics import lam_quality_metrics
from .module import LAMModule, ValidatedLAMModule
from .protocol import check_frames

log = logging.getLogger(__name__)

CHECKPOINT_FILE = "lam.pt"
METRICS_FILE = "lam_metrics.json"
RESUME_DIR = "checkpoints"        # last.ckpt while training; the caller removes it once the LAM is saved


def check_first_batch(lam, loader, name: str = "train_loader") -> None:
    """Fail before training on a batch the LAM cannot use (keys, view, resolution, dtype)."""
    try:
        batch = next(iter(loader))
    except StopIteration:
        raise ValueError(f"{name} is empty") from None
    inp = lam_inputs(batch, lam.view_index)
    check_frames(inp.v_t, lam.image_size, f"{name} images[:, {lam.view_index}]")
    check_frames(inp.v_tk, lam.image_size, f"{name} future_images[:, {lam.view_index}]")
    if getattr(lam, "language_stage", False) and inp.instruction is None:
        raise KeyError(f"{name}: model.language_stage needs batch['instruction']")


def resume_checkpoint(out_dir: str | os.PathLike) -> Path | None:
    """The checkpoint a ``train_lam`` on ``out_dir`` continues from, or None (it starts at step 0)."""
    last = Path(out_dir) / RESUME_DIR / "last.ckpt"
    return last if last.is_file() else None


def train_lam(lam_cfg, train_loader, val_loader, *, max_steps: int, out_dir: str | os.PathLike,
              seed: int, trainer_kwargs: dict | None = None, ckpt_every: int | None = None,
              record_resume_to: tuple | None = None):
    """Train the LAM described by ``lam_cfg`` (the ``lam`` config group as a dict) for ``max_steps``.
    Returns (lam in eval mode, metrics dict); metrics come from ``val_loader`` (train_loader if None).
    ``ckpt_every``: write ``<out_dir>/checkpoints/last.ckpt`` every that many steps and resume from
    it when present (exactly: the same final weights as an uninterrupted fit); the metrics then say
    ``resumed_from_step``. ``record_resume_to``: ``(run_dir, stage)`` for ``uvt.core.resume``."""
    cfg = plain_mapping(lam_cfg, "LAM config")
    if int(max_steps) < 1:
        raise ValueError(f"max_steps must be >= 1, got {max_steps}")
    m = dict(cfg.get("metrics") or {})
    allowed = set(inspect.signature(lam_quality_metrics).parameters) - {"lam", "loader", "seed"}
    if set(m) - allowed:
        raise ValueError(f"lam.metrics: unknown keys {sorted(set(m) - allowed)}; valid: {sorted(allowed)}")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    L.seed_everything(int(seed), workers=True, verbose=False)
    # Validation runs only when the trainer kwargs ask for val batches (the default fit has none).
    validate = val_loader is not None and (trainer_kwargs or {}).get("limit_val_batches", 0) not in (0, 0.0)
    module = (ValidatedLAMModule if validate else LAMModule)(cfg, int(max_steps))
    check_first_batch(module.lam, train_loader, "train_loader")
    if val_loader is not None:
        check_first_batch(module.lam, val_loader, "val_loader")

    kwargs = dict(max_steps=int(max_steps), accelerator="auto", devices=1, enable_checkpointing=False,
                  num_sanity_val_steps=0, limit_val_batches=0, enable_model_summary=False,
                  log_every_n_steps=int((cfg.get("train") or {}).get("log_every_n_steps", 20)),
                  gradient_clip_val=float((cfg.get("optim") or {}).get("grad_clip", 1.0)),
                  logger=L.pytorch.loggers.CSVLogger(str(out), name="logs"))
    kwargs.update(trainer_kwargs or {})
    # First: it captures the RNG streams at each batch end before any other callback runs.
    streams = TrainingStreams(record_to=record_resume_to)
    kwargs["callbacks"] = [streams, *kwargs.get("callbacks", [])]
    ckpt_path = None
    if ckpt_every:
        ckpt_path = resume_checkpoint(out)
        if ckpt_path is None:   # files of a fit killed before its first checkpoint
            shutil.rmtree(out / RESUME_DIR, ignore_errors=True)
        kwargs["callbacks"].append(L.pytorch.callbacks.ModelCheckpoint(
            dirpath=out / RESUME_DIR, save_last=True, save_top_k=0, every_n_train_steps=int(ckpt_every)))
        kwargs["enable_checkpointing"] = True
        kwargs = with_atomic_checkpoints(kwargs)
    if kwargs.get("enable_progress_bar", True):    # a bar on a terminal, log lines with it/s and ETA otherwise
        kwargs["callbacks"].append(progress_bar({}, int(max_steps)))
    trainer = L.Trainer(**kwargs)
    start = time.perf_counter()
    if ckpt_path is not None:
        log.info("resuming the LAM from %s", ckpt_path)
    trainer.fit(module, train_dataloaders=train_loader, val_dataloaders=val_loader if validate else None,
                ckpt_path=ckpt_path)
    seconds = time.perf_counter() - start

    lam = module.lam.eval()
    metrics = lam_quality_metrics(lam, val_loader if val_loader is not None else train_loader, seed=int(seed), **m)
    metrics.update(metrics_split="val" if val_loader is not None else "train", train_steps=int(trainer.global_step),
                   train_seconds=seconds, train_steps_per_s=trainer.global_step / max(seconds, 1e-9))
    if streams.resumed_from is not None:
        metrics["resumed_from_step"] = streams.resumed_from
    log.info("LAM %s metrics: %s", lam.name, json.dumps(metrics, sort_keys=True))
    for logger in trainer.loggers:
        logger.log_metrics({f"lam_final/{k}": float(v) for k, v in metrics.items()
                            if isinstance(v, (int, float, bool))}, step=trainer.global_step)
        logger.save()
    save_lam(lam.cpu(), out / CHECKPOINT_FILE)
    (out / METRICS_FILE).write_text(json.dumps(metrics, indent=2, sort_keys=True))
    return lam, metrics


