"""LightningModule that trains a LAM: AdamW, linear warm-up then cosine decay, codebook usage and
perplexity logged every step, the optional UniVLA-style language stage switched by step count."""

from __future__ import annotations

import lightning as L
import torch

from uvt.core.schedule import warmup_cosine

from .batch import lam_inputs
from .build import build_lam
from .quantize import usage_and_perplexity


class LAMModule(L.LightningModule):
    def __init__(self, lam_cfg: dict, max_steps: int):
        super().__init__()
        self.save_hyperparameters({"lam_cfg": lam_cfg, "max_steps": int(max_steps)})
        self.lam = build_lam(lam_cfg)
        self.optim_cfg = dict(lam_cfg.get("optim") or {})
        self.max_steps = int(max_steps)
        frac = float((lam_cfg.get("train") or {}).get("language_stage_fraction", 0.0))
        if frac > 0 and not getattr(self.lam, "language_stage", False):
            raise ValueError("train.language_stage_fraction > 0 needs model.language_stage: true")
        if not 0.0 <= frac < 1.0:
            raise ValueError(f"train.language_stage_fraction must be in [0, 1), got {frac}")
        self.stage1_steps = int(round(frac * self.max_steps))
        if getattr(self.lam, "language_stage", False) and self.stage1_steps == 0:
            self.lam.set_stage(2)  # language branch built but not scheduled: train the exported codes only

    def on_train_batch_start(self, batch, batch_idx):
        if getattr(self.lam, "language_stage", False) and int(self.lam.stage) == 1 \
                and self.global_step >= self.stage1_steps:
            self.lam.set_stage(2)

    def _step(self, batch, prefix: str):
        inp = lam_inputs(batch, self.lam.view_index)
        if not bool(inp.valid.any()):
            return None  # every t+k past the episode end: nothing to learn from this batch
        keep = inp.valid
        instr = [s for s, k in zip(inp.instruction, keep.tolist()) if k] if inp.instruction is not None else None
        out = self.lam.losses(inp.v_t[keep], inp.v_tk[keep], instr)
        usage, ppl = usage_and_perplexity(out["indices"], out["codebook_size"])
        n = int(keep.sum())
        on_step = prefix == "train"
        self.log(f"{prefix}/loss", out["loss"].detach(), prog_bar=True, batch_size=n, on_step=on_step,
                 on_epoch=not on_step)
        self.log(f"{prefix}/recon", out["recon"], batch_size=n, on_step=on_step, on_epoch=not on_step)
        self.log(f"{prefix}/quant", out["quant"], batch_size=n, on_step=on_step, on_epoch=not on_step)
        if "anchor" in out:
            self.log(f"{prefix}/anchor", out["anchor"], batch_size=n, on_step=on_step, on_epoch=not on_step)
        self.log(f"{prefix}/usage", usage, prog_bar=True, batch_size=n, on_step=on_step, on_epoch=not on_step)
        self.log(f"{prefix}/perplexity", ppl, batch_size=n, on_step=on_step, on_epoch=not on_step)
        if on_step:
            self.log("train/stage", float(getattr(self.lam, "stage", 2)), batch_size=n)
        return out["loss"]

    def training_step(self, batch, batch_idx):
        return self._step(batch, "train")

    def optimizer_step(self, *args, **kwargs):
        # The EMA target update belongs to the step, before the step's checkpoint is written: in
        # on_train_batch_end (after the checkpoint callbacks) a resumed fit would miss one update.
        super().optimizer_step(*args, **kwargs)
        self.lam.after_optimizer_step()

    def configure_optimizers(self):
        c = self.optim_cfg
        lr = float(c.get("lr", 3e-4))
        opt = torch.optim.AdamW([p for p in self.lam.parameters() if p.requires_grad], lr=lr,
                                weight_decay=float(c.get("weight_decay", 0.01)),
                                betas=tuple(float(b) for b in c.get("betas", (0.9, 0.99))))
        warmup = int(c.get("warmup_steps", 100))
        floor = float(c.get("min_lr_ratio", 0.1))
        total = max(self.max_steps, warmup + 1)
        sched = torch.optim.lr_scheduler.LambdaLR(opt, warmup_cosine(warmup, total, floor))
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}


class ValidatedLAMModule(LAMModule):
    """A LAMModule that also validates. Only a fit that has a val loader uses it: a module with a
    ``validation_step`` and no val loader makes Lightning warn, and the default fit does not validate."""

    def validation_step(self, batch, batch_idx):
        with torch.no_grad():
            self._step(batch, "val")
