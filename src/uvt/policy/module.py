"""VLAModule: backbone x head x target in one LightningModule, and a policy for the rollout runner.

All hyperparameters are plain values (configs with ``_target_``, statistics as lists, the tokenizer's
state), so ``torch.load(ckpt, weights_only=True)`` + ``VLAModule(**hparams)`` rebuilds the policy and
its normalisation without any other file (``uvt.policy.load_policy``).
"""

from __future__ import annotations

import copy
import logging
import math
from typing import Any

import lightning as L
import numpy as np
import torch
from hydra.utils import get_class
from torch import Tensor, nn

from uvt.data.normalize import QuantileNormalizer
from uvt.policy.augment import augment_images, check_augment
from uvt.policy.backbones.base import BackboneOutput
from uvt.policy.optim import build_optimizer
from uvt.policy.targets.base import action_weights, masked_mean
from uvt.policy.tokenizer import InstructionTokenizer

log = logging.getLogger(__name__)

# Config keys that are not constructor arguments of the class named by `_target_`.
BACKBONE_EXTRA = ("tokenizer", "name")
HEAD_EXTRA = ("optim", "name")
TARGET_EXTRA = ("name",)


def _build(cfg: dict, extra: tuple[str, ...], **kwargs: Any) -> Any:
    """Call the class named by ``_target_`` (a direct call, so its own error reaches the user unwrapped)."""
    args = {k: v for k, v in cfg.items() if k not in extra and k != "_target_"}
    return get_class(cfg["_target_"])(**args, **kwargs)


def _tensor(x: Any) -> Tensor:
    return x if isinstance(x, Tensor) else torch.as_tensor(np.asarray(x))


def _check_stats(stats: dict, dim: int, what: str) -> None:
    if not isinstance(stats, dict) or "q01" not in stats or "q99" not in stats:
        raise ValueError(f"{what} must be a dict with 'q01' and 'q99' lists (uvt.data.normalize.quantile_stats)")
    for k in ("q01", "q99"):
        if len(stats[k]) != dim:
            raise ValueError(f"{what}['{k}'] has {len(stats[k])} dims but the policy is built for {dim}: "
                             f"compute the statistics on the same dataset the policy trains on")


class VLAModule(L.LightningModule):
    def __init__(self, *, backbone: dict, head: dict, target: dict, tokenizer: dict, action_stats: dict,
                 proprio_stats: dict, chunk: int, action_dim: int, proprio_dim: int, num_views: int,
                 image_size: int | list[int], mvae_config: dict | None = None, lam_meta: dict | None = None,
                 optim: dict | None = None, seed: int = 0, action_decoder: nn.Module | None = None,
                 load_pretrained: bool = True, augment: dict | None = None):
        super().__init__()
        # action_decoder (a module) and load_pretrained (a loading switch) are not configuration.
        self.save_hyperparameters(ignore=["action_decoder", "load_pretrained"])
        _check_stats(action_stats, action_dim, "action_stats")
        _check_stats(proprio_stats, proprio_dim, "proprio_stats")
        size = image_size if isinstance(image_size, (list, tuple)) else (image_size, image_size)
        self.image_hw = (int(size[0]), int(size[1]))
        self.chunk, self.action_dim, self.proprio_dim = int(chunk), int(action_dim), int(proprio_dim)
        self.num_views = int(num_views)
        self.augment = check_augment(augment, self.image_hw)   # policy.augment: training batches only
        self.optim_cfg = dict(optim or {})
        self.seed = int(seed)
        self.action_norm = QuantileNormalizer(action_stats["q01"], action_stats["q99"])
        self.proprio_norm = QuantileNormalizer(proprio_stats["q01"], proprio_stats["q99"])
        self.tokenizer = InstructionTokenizer(tokenizer)

        # Same seed -> same initial weights, without disturbing the caller's global RNG.
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(self.seed)
            self.backbone = _build(backbone, BACKBONE_EXTRA, proprio_dim=proprio_dim, num_views=num_views,
                                   vocab_size=self.tokenizer.vocab_size, load_weights=load_pretrained)
            if self.tokenizer.vocab_size > self.backbone.vocab_size:
                raise ValueError(f"tokenizer has {self.tokenizer.vocab_size} tokens but the backbone's embedding "
                                 f"table has {self.backbone.vocab_size}: use the model directory's own tokenizer")
            decoder = None
            if mvae_config is not None:
                if action_decoder is not None:
                    # g_a starts as the MVAE's decoder, exactly; the artifact loads in eval mode, but g_a is
                    # trained here (Lightning keeps each module's mode, and warns about eval ones at fit start)
                    decoder = copy.deepcopy(action_decoder).train()
                else:
                    from uvt.mvae.model import MVAE
                    decoder = MVAE(**mvae_config).action_decoder  # weights come from the checkpoint
            lam = lam_meta or {}
            tgt = _build(target, TARGET_EXTRA, chunk=chunk, action_dim=action_dim,
                         latent_dim=(mvae_config or {}).get("latent_dim"), decoder=decoder,
                         num_tokens=lam.get("num_tokens"), codebook_size=lam.get("codebook_size"))
            self.head = _build(head, HEAD_EXTRA, backbone_hidden=self.backbone.hidden_size,
                               backbone_layers=self.backbone.num_layers, out_shape=tgt.shape)
            tgt.attach(self.head)
            self.target = tgt
        self._generator: torch.Generator | None = None
        self._val_generator: torch.Generator | None = None

    # --- forward ------------------------------------------------------------------------------
    def encode(self, images: Tensor, proprio: Tensor, instruction: list[str]) -> BackboneOutput:
        """Backbone pass (with the head's queries appended) on raw inputs; proprio in robot units."""
        self._check_obs(images, proprio, instruction)
        ids, mask = self.tokenizer(instruction, device=images.device)
        p = self.proprio_norm.normalize(proprio.float())
        return self.backbone(images, p, ids, mask, queries=self.head.queries)

    def _check_obs(self, images: Tensor, proprio: Tensor, instruction: list[str]) -> None:
        B = images.shape[0]
        if images.dtype != torch.uint8 or images.ndim != 5 or tuple(images.shape[1:3]) != (self.num_views, 3):
            raise ValueError(f"images must be uint8 (B, {self.num_views}, 3, H, W) [agentview, eye_in_hand], got "
                             f"{images.dtype} {tuple(images.shape)}")
        if tuple(images.shape[-2:]) != self.image_hw:
            raise ValueError(f"images are {tuple(images.shape[-2:])} but the policy was built for image_size="
                             f"{self.image_hw}: render/load the cameras at that size or rebuild the policy")
        if proprio.ndim != 2 or proprio.shape != (B, self.proprio_dim):
            raise ValueError(f"proprio must be (B={B}, {self.proprio_dim}), got {tuple(proprio.shape)}")
        if len(instruction) != B:
            raise ValueError(f"got {len(instruction)} instructions for a batch of {B}")

    def _actions(self, batch: dict) -> Tensor:
        a = batch["actions"]
        if a.ndim != 3 or a.shape[1:] != (self.chunk, self.action_dim):
            raise ValueError(f"batch actions have shape {tuple(a.shape)} but the policy is built for chunk="
                             f"{self.chunk}, action_dim={self.action_dim}: build it with the DataModule's values")
        return self.action_norm.normalize(a.float())

    def _step(self, batch: dict) -> tuple[BackboneOutput, Tensor, dict[str, Tensor]]:
        feats = self.encode(batch["images"], batch["proprio"], batch["instruction"])
        actions = self._actions(batch)
        return feats, actions, self.target.loss(self.head, feats, batch, actions)

    # --- Lightning ----------------------------------------------------------------------------
    def training_step(self, batch: dict, batch_idx: int) -> Tensor:
        if self.augment:
            batch = {**batch, "images": augment_images(batch["images"], self.augment)}
        _, _, terms = self._step(batch)
        B = batch["actions"].shape[0]
        for k, v in terms.items():
            self.log(f"train/{k}", v, prog_bar=(k == "loss"), batch_size=B)
        return terms["loss"]

    def on_train_start(self) -> None:
        # One line per rank: under DDP each rank trains on its own shard (Lightning's distributed sampler).
        t = self.trainer
        loader = t.train_dataloader
        sampler = getattr(loader, "sampler", None)
        log.info("policy fit: rank %d of %d (%s), sampler %s, %s batches per epoch on this rank, run dir %s",
                 t.global_rank, t.world_size, type(t.strategy).__name__, type(sampler).__name__,
                 len(loader) if hasattr(loader, "__len__") else "?", t.default_root_dir)

    def on_validation_epoch_start(self) -> None:
        # Fixed noise for flow sampling, so validation numbers are comparable across epochs.
        self._val_generator = torch.Generator(device=self.device).manual_seed(self.seed)

    def validation_step(self, batch: dict, batch_idx: int) -> None:
        feats, actions, terms = self._step(batch)
        pred = self.target.predict(self.head, feats, self._val_generator)
        # Decoded-action L1 in normalised units: the one number comparable across targets.
        terms["action_l1"] = masked_mean((pred.float() - actions).abs(), action_weights(batch))
        B = batch["actions"].shape[0]
        # sync_dist: under DDP the epoch value is the mean over every rank's shard, the same on all ranks.
        for k, v in terms.items():
            self.log(f"val/{k}", v, prog_bar=(k in ("loss", "action_l1")), batch_size=B, sync_dist=True)

    def configure_optimizers(self):
        total = self.optim_cfg.get("total_steps") or self.trainer.estimated_stepping_batches
        if not math.isfinite(float(total)):
            raise ValueError("the lr schedule needs a finite length: set trainer.max_steps or optim.total_steps")
        return build_optimizer(self.backbone, [self.head, self.target], self.optim_cfg, int(total))

    # --- policy protocol (uvt.sim runner) ---------------------------------------------------------
    def reset(self) -> None:
        """Restart the sampling noise stream, so an episode's actions depend only on its observations."""
        self._generator = None

    def noise_generator(self, seed: int | None = None) -> torch.Generator:
        """A fresh sampling-noise stream on the module's device, seeded with ``seed`` (default: the policy's
        seed, the stream ``predict_action`` draws from after ``reset()``)."""
        return torch.Generator(device=self.device).manual_seed(self.seed if seed is None else int(seed))

    def draw_noise(self, batch: int, generator: torch.Generator) -> Tensor | None:
        """The initial noise ``predict_action`` draws from ``generator`` for ``batch`` observations (None for
        a deterministic head). Passed back as ``predict_action(obs, noise=...)``, it pins the sample: the
        policy server draws each client's noise this way, so merged requests keep their own."""
        if self.head.kind != "flow":
            return None
        return self.head.draw_noise(int(batch), generator, generator.device)

    @torch.no_grad()
    def predict_action(self, obs: dict, noise: Tensor | None = None) -> np.ndarray:
        """obs: images uint8 (B, V, 3, H, W), proprio (B, P) robot units, instruction list[str]
        -> action chunks (B, k, d) float32 in robot units. ``noise`` (``draw_noise``): a flow head's initial
        noise, instead of the next draw from the policy's own stream (which it leaves as it is)."""
        for k in ("images", "proprio", "instruction"):
            if k not in obs:
                raise KeyError(f"obs needs key {k!r} (images, proprio, instruction)")
        if self.training:
            self.eval()
        images = _tensor(obs["images"]).to(self.device)
        proprio = _tensor(obs["proprio"]).float().to(self.device)
        instruction = list(obs["instruction"])
        feats = self.encode(images, proprio, instruction)
        if noise is not None:
            if self.head.kind != "flow":
                raise ValueError(f"noise= pins a flow head's sample; this policy's {self.head.kind} head draws none")
            pred = self.target.predict(self.head, feats, None, noise)
        else:
            if self._generator is None or self._generator.device != images.device:
                self._generator = torch.Generator(device=images.device).manual_seed(self.seed)
            pred = self.target.predict(self.head, feats, self._generator)
        return self.action_norm.unnormalize(pred.float()).cpu().numpy()

