"""Train the MVAE into an artifact directory, load it back, and precompute u_t for every sample.

Artifact layout: ``mvae.pt`` (plain dict: state_dict + hparams; loads with weights_only=True),
``metrics.json``. The targets stage writes ``targets.npz`` (docs/architecture.md).
"""

from __future__ import annotations

import json
import logging
import shutil
import time
from dataclasses import dataclass
from pathlib import Path

import lightning as L
import numpy as np
import torch

from uvt.core.progress import progress_bar
from uvt.core.resume import TrainingStreams, with_atomic_checkpoints
from uvt.data.normalize import quantile_stats
from uvt.mvae.data import PairedChunks, PairedDataModule, batch_loader
from uvt.mvae.model import MVAE
from uvt.mvae.module import MVAEModule

log = logging.getLogger(__name__)
CKPT = "mvae.pt"
RESUME_DIR = "resume"      # last.ckpt while training (the caller removes it with checkpoints/)


@dataclass
class MVAEArtifact:
    model: MVAE
    action_stats: dict
    chunk: int
    action_dim: int
    latent_dim: int
    num_tokens: int
    codebook_size: int
    hparams: dict
    path: Path | None = None

    def module(self) -> MVAEModule:
        """A MVAEModule around the trained weights (for target computation)."""
        m = MVAEModule(self.hparams["model"], self.action_stats, self.hparams.get("loss"), self.hparams.get("optim"))
        m.model.load_state_dict(self.model.state_dict())
        return m.eval()


def train_mvae(train: PairedChunks, val: PairedChunks, model_cfg: dict, loss_cfg: dict, optim_cfg: dict,
               *, batch_size: int, max_steps: int, out_dir: str | Path, seed: int,
               trainer_kwargs: dict | None = None, val_every: int = 500,
               action_stats: dict | None = None, ckpt_every: int | None = None,
               record_resume_to: tuple | None = None) -> tuple[MVAEModule, dict]:
    """Fit the MVAE; keep the checkpoint with the best validation action L1 (as the release does).

    ``action_stats`` ({q01, q99}) should be the dataset's own statistics, so that the MVAE decoder and
    the policy that inherits it normalise actions identically; by default they are computed from
    the training chunks. ``ckpt_every``: keep ``<out_dir>/resume/last.ckpt`` (the full training state,
    ``uvt.core.resume``) every that many steps, and continue from it when a call on the same
    ``out_dir`` finds it: the result is the uninterrupted fit's. ``record_resume_to``: ``(run_dir,
    stage)`` where the resume is recorded."""
    out_dir = Path(out_dir)
    L.seed_everything(seed, workers=True, verbose=False)
    if action_stats is None:
        action_stats = {k: v.tolist() for k, v in quantile_stats(train.actions).items()}
    action_stats = {k: [float(x) for x in v] for k, v in action_stats.items()}
    model_cfg = {**model_cfg, "chunk": int(train.actions.shape[1]), "action_dim": int(train.actions.shape[2]),
                 "num_tokens": train.num_tokens, "codebook_size": train.codebook_size}
    module = MVAEModule(model_cfg, action_stats, loss_cfg, {**optim_cfg, "max_steps": max_steps})
    dm = PairedDataModule(train, val, batch_size=batch_size, seed=seed)
    last = out_dir / RESUME_DIR / "last.ckpt"
    ckpt_path = last if ckpt_every and last.is_file() else None
    if ckpt_path is None:   # a fit killed before its first resume checkpoint starts over, without its files
        for d in ("checkpoints", RESUME_DIR):
            shutil.rmtree(out_dir / d, ignore_errors=True)
    ckpt_cb = L.pytorch.callbacks.ModelCheckpoint(dirpath=out_dir / "checkpoints", monitor="val/action_l1",
                                                  mode="min", save_top_k=1, filename="best")
    kw = {"max_steps": max_steps, "val_check_interval": None, "check_val_every_n_epoch": None,
          "logger": False, "enable_model_summary": False, "gradient_clip_val": 1.0,
          "deterministic": True, "accelerator": "auto", "devices": 1, **(trainer_kwargs or {})}
    # Validate every `val_every` optimiser steps regardless of epoch length.
    kw["val_check_interval"] = kw.get("val_check_interval") or min(val_every, max_steps)
    # TrainingStreams first: it captures the RNG streams at each batch end before any other callback.
    streams = TrainingStreams(record_to=record_resume_to)
    kw["callbacks"] = [streams, ckpt_cb, *kw.get("callbacks", [])]
    if ckpt_every:
        kw["callbacks"].append(L.pytorch.callbacks.ModelCheckpoint(
            dirpath=out_dir / RESUME_DIR, save_last=True, save_top_k=0, every_n_train_steps=int(ckpt_every)))
    kw = with_atomic_checkpoints(kw)
    if kw.get("enable_progress_bar", True):        # a bar on a terminal, log lines with it/s and ETA otherwise
        kw["callbacks"].append(progress_bar({}, int(max_steps)))
    trainer = L.Trainer(**kw)
    t0 = time.time()
    if ckpt_path is not None:
        log.info("resuming the MVAE from %s", ckpt_path)
    trainer.fit(module, datamodule=dm, ckpt_path=ckpt_path)
    seconds = time.time() - t0
    if ckpt_cb.best_model_path:
        best = torch.load(ckpt_cb.best_model_path, map_location="cpu", weights_only=True)
        module.load_state_dict(best["state_dict"])
    metrics = evaluate_mvae(module, val, batch_size)
    metrics.update({"train_seconds": round(seconds, 2), "steps": int(trainer.global_step),
                    "best_step_ckpt": Path(ckpt_cb.best_model_path).name if ckpt_cb.best_model_path else None})
    if streams.resumed_from is not None:
        metrics["resumed_from_step"] = streams.resumed_from
    return module, metrics


@torch.inference_mode()
def evaluate_mvae(module: MVAEModule, pairs: PairedChunks, batch_size: int = 1024) -> dict:
    """Round-trip action L1 (normalised units), per-token code accuracy, KL, alphas, active dims."""
    module.eval()
    l1, acc, kl, n, n_valid, mus = 0.0, 0.0, 0.0, 0, 0, []
    for batch in batch_loader(pairs, batch_size, shuffle=False):
        batch = {k: v.to(module.device) for k, v in batch.items()}
        parts = module.compute_losses(batch, sample=False)
        b = batch["actions"].shape[0]
        nv = int(batch["code_valid"].sum())
        l1 += float(parts["roundtrip_action_l1"]) * b
        kl += float(parts["kl"]) * b
        acc += float(parts["code_acc"]) * nv
        n += b
        n_valid += nv
        mus.append(parts["mu"])
    from uvt.mvae.module import active_dims
    return {"val_action_l1": l1 / max(n, 1), "val_code_acc": acc / max(n_valid, 1), "val_kl": kl / max(n, 1),
            "alpha_a": float(module.model.alpha_a), "alpha_z": float(module.model.alpha_z),
            "active_dims": active_dims(torch.cat(mus)), "val_samples": n}


def save_artifact(out_dir: str | Path, module: MVAEModule, metrics: dict) -> None:
    out_dir = Path(out_dir)
    torch.save(module.export(), out_dir / CKPT)
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2))


def load_artifact(path: str | Path) -> MVAEArtifact:
    path = Path(path)
    f = path / CKPT if path.is_dir() else path
    if not f.is_file():
        raise FileNotFoundError(f"no MVAE checkpoint at {f} (expected the mvae stage's artifact directory "
                                f"containing {CKPT}); run the mvae stage first or point mvae_artifact at it")
    payload = torch.load(f, map_location="cpu", weights_only=True)
    hp = payload["hparams"]
    model = MVAE(**hp["model"])
    model.load_state_dict(payload["state_dict"])
    model.eval()
    m = hp["model"]
    return MVAEArtifact(model, hp["action_stats"], m["chunk"], m["action_dim"], m.get("latent_dim", 32),
                        m["num_tokens"], m["codebook_size"], hp, f.parent)


@torch.inference_mode()
def precompute_targets(artifact: MVAEArtifact, pairs: PairedChunks, batch_size: int = 4096) -> dict[str, np.ndarray]:
    """u_t for every sample; samples without a valid code are marked invalid (their row is zeros and
    must not be used), never filled with a made-up value."""
    module = artifact.module()
    us = []
    for batch in batch_loader(pairs, batch_size, shuffle=False):
        us.append(module.compute_targets(batch["actions"], batch["codes"]).cpu().numpy())
    u = np.concatenate(us).astype(np.float32)
    valid = np.asarray(pairs.code_valid, dtype=bool)
    u[~valid] = 0.0
    return {"demo": np.asarray(pairs.demo).astype(str), "t": np.asarray(pairs.t, dtype=np.int64), "u": u,
            "valid": valid}
