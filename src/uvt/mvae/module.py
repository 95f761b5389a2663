"""LightningModule that trains the MVAE: L_ACT (L1) + w_dyn * CE + beta * KL, beta ramped linearly."""

from __future__ import annotations

from typing import Any

import lightning as L
import torch
import torch.nn.functional as F
from torch import Tensor

from uvt.core.schedule import warmup_cosine
from uvt.data.normalize import QuantileNormalizer
from uvt.mvae.model import MVAE, kl_standard_normal

DEFAULT_LOSS = {"action_weight": 1.0, "code_weight": 0.5, "kl_weight": 0.01, "kl_ramp_steps": 2000,
                "reduction": "mean", "sample_latent": True}
DEFAULT_OPTIM = {"lr": 1e-3, "min_lr": 1e-5, "max_steps": 10000, "weight_decay": 0.0}


def _reduce(x: Tensor, reduction: str) -> Tensor:
    """Per-sample loss (B,): 'mean' over features (release), or 'sum' (the paper's norms)."""
    flat = x.flatten(1)
    return flat.sum(1) if reduction == "sum" else flat.mean(1)


def active_dims(mu: Tensor, threshold: float = 0.01) -> int:
    """Active units (Burda et al.): latent dims whose posterior mean varies across samples."""
    if mu.shape[0] < 2:
        return 0
    return int((mu.var(dim=0) > threshold).sum())


class MVAEModule(L.LightningModule):
    """Hyperparameters are plain values (model, loss, optim dicts and the action statistics), so the
    checkpoint loads with ``torch.load(weights_only=True)`` and the module normalises by itself."""

    def __init__(self, model: dict, action_stats: dict, loss: dict | None = None, optim: dict | None = None):
        super().__init__()
        self.save_hyperparameters()
        self.loss_cfg = {**DEFAULT_LOSS, **(loss or {})}
        if self.loss_cfg["reduction"] not in ("mean", "sum"):
            raise ValueError(f"mvae.loss.reduction must be 'mean' or 'sum', got {self.loss_cfg['reduction']!r}")
        self.optim_cfg = {**DEFAULT_OPTIM, **(optim or {})}
        self.model = MVAE(**model)
        self.normalizer = QuantileNormalizer(action_stats["q01"], action_stats["q99"])
        if self.normalizer.dim != self.model.action_dim:
            raise ValueError(f"action_stats have {self.normalizer.dim} dims but the MVAE expects "
                             f"action_dim={self.model.action_dim}")

    # --- losses -----------------------------------------------------------------------------
    def kl_beta(self) -> float:
        ramp = self.loss_cfg["kl_ramp_steps"]
        frac = 1.0 if ramp <= 0 else min(1.0, self.global_step / ramp)
        return self.loss_cfg["kl_weight"] * frac

    def compute_losses(self, batch: dict[str, Tensor], sample: bool) -> dict[str, Tensor]:
        actions = self.normalizer.normalize(batch["actions"])
        codes, code_valid = batch["codes"], batch["code_valid"]
        out = self.model(actions, codes, code_valid, sample=sample)
        red = self.loss_cfg["reduction"]
        l_act = _reduce((out["actions_hat"] - actions).abs(), red).mean()
        ce = F.cross_entropy(out["code_logits"].transpose(1, 2), codes, reduction="none")  # (B, N)
        valid = code_valid.to(ce.dtype)
        n_valid = valid.sum().clamp_min(1.0)
        l_dyn = (_reduce(ce, red) * valid).sum() / n_valid
        l_kl = _reduce(kl_standard_normal(out["mu"], out["var"]), red).mean()
        with torch.no_grad():
            # Round trip through the fused mean (no sampling): the convergence metric.
            act_rt = self.model.decode_actions(out["mu"])
            l1_rt = (act_rt - actions).abs().mean()
            pred = self.model.decode_code_logits(out["mu"]).argmax(-1)
            acc = ((pred == codes).float().mean(1) * valid).sum() / n_valid
        return {"action_l1": l_act, "code_ce": l_dyn, "kl": l_kl, "roundtrip_action_l1": l1_rt,
                "code_acc": acc, "mu": out["mu"]}

    def training_loss(self, batch) -> tuple[Tensor, dict[str, Tensor]]:
        """The weighted objective and its parts (what training_step optimises, without logging)."""
        parts = self.compute_losses(batch, sample=self.loss_cfg["sample_latent"])
        c = self.loss_cfg
        loss = (c["action_weight"] * parts["action_l1"] + c["code_weight"] * parts["code_ce"]
                + self.kl_beta() * parts["kl"])
        return loss, parts

    def training_step(self, batch, batch_idx):
        loss, parts = self.training_loss(batch)
        # Each self.log costs a little; the logger only writes every log_every_n_steps anyway.
        every = self.trainer.log_every_n_steps if self._trainer is not None else 1
        if self.global_step % max(1, every) != 0:
            return loss
        self.log_dict({"train/loss": loss, "train/action_l1": parts["action_l1"], "train/code_ce": parts["code_ce"],
                       "train/kl": parts["kl"], "train/code_acc": parts["code_acc"],
                       "train/alpha_a": self.model.alpha_a, "train/alpha_z": self.model.alpha_z,
                       "train/kl_beta": self.kl_beta()}, prog_bar=False, on_step=True, on_epoch=False)
        self.log("train/roundtrip_l1", parts["roundtrip_action_l1"], prog_bar=True, on_step=True, on_epoch=False)
        return loss

    def validation_step(self, batch, batch_idx):
        parts = self.compute_losses(batch, sample=False)
        bs = batch["actions"].shape[0]
        # sync_dist: under DDP each rank sees a shard of the validation set; the epoch value (what
        # ModelCheckpoint monitors) must be the mean over all ranks, the same on every rank.
        self.log_dict({"val/action_l1": parts["roundtrip_action_l1"], "val/code_acc": parts["code_acc"],
                       "val/code_ce": parts["code_ce"], "val/kl": parts["kl"]},
                      prog_bar=True, on_epoch=True, batch_size=bs, sync_dist=True)
        self.log("val/active_dims", float(active_dims(parts["mu"])), on_epoch=True, batch_size=bs, sync_dist=True)
        self.log_dict({"val/alpha_a": self.model.alpha_a, "val/alpha_z": self.model.alpha_z}, on_epoch=True,
                      batch_size=bs, sync_dist=True)

    def configure_optimizers(self):
        o = self.optim_cfg
        opt = torch.optim.Adam(self.parameters(), lr=o["lr"], weight_decay=o["weight_decay"])
        total = max(1, int(o["max_steps"]))
        # no warm-up: a cosine from lr to min_lr over max_steps, then flat
        sched = torch.optim.lr_scheduler.LambdaLR(opt, warmup_cosine(0, total, o["min_lr"] / o["lr"]))
        return {"optimizer": opt, "lr_scheduler": {"scheduler": sched, "interval": "step"}}

    # --- targets ----------------------------------------------------------------------------
    @torch.inference_mode()
    def compute_targets(self, actions: Tensor, codes: Tensor) -> Tensor:
        """u_t for raw (robot-unit) action chunks and their codes."""
        return self.model.targets(self.normalizer.normalize(actions.to(self.device)), codes.to(self.device))

    def export(self) -> dict[str, Any]:
        """Plain checkpoint payload for the artifact (weights_only-loadable)."""
        return {"state_dict": {k: v.detach().cpu() for k, v in self.model.state_dict().items()},
                "hparams": {"model": dict(self.hparams["model"]), "action_stats": self.normalizer.stats(),
                            "loss": self.loss_cfg, "optim": self.optim_cfg}}
