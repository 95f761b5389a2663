"""The two entry points the pipeline calls: ``build_policy`` (from configs + dataset facts) and
``load_policy`` (from a checkpoint alone)."""

from __future__ import annotations

import logging
from pathlib import Path
from typing import Any

import numpy as np
import torch
from hydra.utils import get_class

from uvt.core.config import to_plain
from uvt.policy.backbones.base import require_model_dir
from uvt.policy.module import VLAModule
from uvt.policy.tokenizer import tokenizer_state

log = logging.getLogger(__name__)
MODEL_DIR_KEYS = ("pretrained_path", "lm_path", "vision_path")


def _plain(cfg: Any, what: str) -> dict:
    cfg = to_plain(cfg)
    if not isinstance(cfg, dict) or "_target_" not in cfg:
        raise ValueError(f"{what} config must be a mapping with a `_target_` (see conf/{what}/*.yaml), got {cfg!r}")
    return dict(cfg)


def _stats(stats: dict, what: str) -> dict:
    if not isinstance(stats, dict) or not {"q01", "q99"} <= set(stats):
        raise ValueError(f"{what} must be a dict with 'q01' and 'q99' (uvt.data.normalize.quantile_stats)")
    return {k: [float(x) for x in np.asarray(stats[k], dtype=np.float64).reshape(-1)] for k in ("q01", "q99")}


def _uvt_parts(mvae_artifact: Any, chunk: int, action_dim: int, action_stats: dict):
    """MVAE constructor kwargs, its action decoder and the action statistics it was trained with."""
    if mvae_artifact is None:
        raise ValueError("target 'uvt' needs mvae_artifact (uvt.mvae.load_artifact(<mvae stage dir>) or that dir): "
                         "run the pipeline's mvae stage first, or pick target=action")
    if isinstance(mvae_artifact, (str, Path)):
        from uvt.mvae import load_artifact
        mvae_artifact = load_artifact(mvae_artifact)
    art = mvae_artifact
    if (art.chunk, art.action_dim) != (chunk, action_dim):
        raise ValueError(f"the MVAE was trained on chunks of {art.chunk} x {art.action_dim} but the dataset gives "
                         f"{chunk} x {action_dim}: retrain the MVAE on this dataset (same data.chunk)")
    cfg = dict(art.hparams["model"])
    cfg.setdefault("latent_dim", art.latent_dim)
    mvae_stats = _stats(art.action_stats, "mvae_artifact.action_stats")
    # g_a was trained on actions normalised with the MVAE's statistics, so the policy uses them too.
    if not np.allclose(mvae_stats["q01"], action_stats["q01"], atol=1e-4) or \
            not np.allclose(mvae_stats["q99"], action_stats["q99"], atol=1e-4):
        log.warning("action_stats differ from the MVAE's; the uvt policy normalises with the MVAE's statistics")
    return cfg, art.model.action_decoder, mvae_stats


def _u_standardization(target_cfg: dict, u_train: np.ndarray | None) -> dict:
    """The uvt target's config with the statistics its ``standardize`` option needs (kept in the checkpoint)."""
    from uvt.policy.targets.uvt import u_statistics

    mode = target_cfg.get("standardize", "none")
    if mode == "none" or target_cfg.get("u_shift") is not None:
        return target_cfg
    if u_train is None:
        raise ValueError(f"target.standardize={mode!r} needs u_train (the valid training rows of targets.npz) "
                         f"to compute its statistics; set target.standardize=none to train on raw u")
    shift, scale = u_statistics(u_train, mode)
    log.info("u standardised (%s) with %d training rows: scale %.3f-%.3f", mode, len(u_train), min(scale), max(scale))
    return {**target_cfg, "u_shift": shift, "u_scale": scale}


def check_backbone_paths(backbone_cfg) -> None:
    """Real backbones: fail now, with the fix, rather than deep inside transformers (the pipeline calls
    this before any stage runs)."""
    backbone_cfg = _plain(backbone_cfg, "backbone")
    for key in MODEL_DIR_KEYS:
        if backbone_cfg.get(key):
            require_model_dir(backbone_cfg[key], key)
    tok_cfg = dict(backbone_cfg.get("tokenizer") or {"kind": "word"})
    if tok_cfg.get("kind") == "pretrained" and not tok_cfg.get("path"):
        model_dir = backbone_cfg.get("pretrained_path") or backbone_cfg.get("lm_path")
        require_model_dir(model_dir, "pretrained_path" if "pretrained_path" in backbone_cfg else "lm_path")
    elif tok_cfg.get("path") and not Path(tok_cfg["path"]).expanduser().is_dir():
        raise FileNotFoundError(f"backbone.tokenizer.path={tok_cfg['path']}: no such directory")


def build_policy(backbone_cfg, head_cfg, target_cfg, *, action_stats: dict, proprio_stats: dict, chunk: int,
                 action_dim: int, proprio_dim: int, num_views: int, image_size: int | tuple[int, int],
                 instructions: list[str], mvae_artifact=None, lam_meta: dict | None = None,
                 optim_cfg: dict | None = None, seed: int = 0, u_train: np.ndarray | None = None,
                 augment: dict | None = None) -> VLAModule:
    """A fresh VLAModule. ``*_cfg``: the composed conf/{backbone,head,target} nodes (DictConfig or dict).
    The optimiser config is the head's ``optim`` block updated by ``optim_cfg``. ``u_train`` (S, D): the
    valid training rows of the targets artifact, which ``target.standardize`` takes its statistics from.
    ``augment``: ``policy.augment`` (``uvt.policy.augment``), applied to training batches only."""
    backbone_cfg = _plain(backbone_cfg, "backbone")
    head_cfg = _plain(head_cfg, "head")
    target_cfg = _plain(target_cfg, "target")
    action_stats = _stats(action_stats, "action_stats")
    proprio_stats = _stats(proprio_stats, "proprio_stats")
    tcls = get_class(target_cfg["_target_"])

    check_backbone_paths(backbone_cfg)
    tok_cfg = dict(backbone_cfg.get("tokenizer") or {"kind": "word"})
    model_dir = backbone_cfg.get("pretrained_path") or backbone_cfg.get("lm_path")

    mvae_config = decoder = None
    if getattr(tcls, "name", None) == "uvt":
        mvae_config, decoder, action_stats = _uvt_parts(mvae_artifact, int(chunk), int(action_dim), action_stats)
        target_cfg = _u_standardization(target_cfg, u_train)
    elif mvae_artifact is not None:
        log.info("mvae_artifact ignored: target %s does not use it", target_cfg["_target_"])
    if getattr(tcls, "name", None) == "two_head":
        if not lam_meta or "num_tokens" not in lam_meta or "codebook_size" not in lam_meta:
            raise ValueError("target 'two_head' needs lam_meta={'num_tokens': N, 'codebook_size': K} (the codes "
                             "artifact's values): run the lam and codes stages first")
        lam_meta = {"num_tokens": int(lam_meta["num_tokens"]), "codebook_size": int(lam_meta["codebook_size"])}
    else:
        lam_meta = None

    optim = {**(head_cfg.get("optim") or {}), **(optim_cfg or {})}
    image_size = list(image_size) if isinstance(image_size, (list, tuple)) else int(image_size)
    return VLAModule(backbone=backbone_cfg, head=head_cfg, target=target_cfg,
                     tokenizer=tokenizer_state(tok_cfg, instructions, model_dir),
                     action_stats=action_stats, proprio_stats=proprio_stats, chunk=int(chunk),
                     action_dim=int(action_dim), proprio_dim=int(proprio_dim), num_views=int(num_views),
                     image_size=image_size, mvae_config=mvae_config, lam_meta=lam_meta, optim=optim,
                     seed=int(seed), action_decoder=decoder, augment=to_plain(augment))


def load_policy(ckpt_path: str | Path, map_location: str | torch.device = "cpu") -> VLAModule:
    """Rebuild a trained policy from a Lightning checkpoint (loads with weights_only=True). Real
    backbones are rebuilt from their config only (the checkpoint holds every weight); the tokenizer of
    a real backbone is read from its model directory."""
    ckpt_path = Path(ckpt_path)
    if not ckpt_path.is_file():
        raise FileNotFoundError(f"checkpoint {ckpt_path}: no such file")
    try:
        ckpt = torch.load(ckpt_path, map_location=map_location, weights_only=True)
    except Exception as e:  # torch's own message advises weights_only=False: wrong (and unsafe) for a bad file
        raise ValueError(f"{ckpt_path} ({ckpt_path.stat().st_size} bytes) is not a readable uvt policy checkpoint: "
                         f"torch.load failed with {type(e).__name__}, so it is truncated, corrupt, or not a torch "
                         f"checkpoint at all; policy checkpoints are the policy.ckpt / checkpoints/last.ckpt "
                         f"files of a run directory") from None
    if not isinstance(ckpt, dict) or "hyper_parameters" not in ckpt or "state_dict" not in ckpt:
        raise ValueError(f"{ckpt_path} is not a VLAModule checkpoint (no hyper_parameters/state_dict)")
    module = VLAModule(**ckpt["hyper_parameters"], load_pretrained=False)
    module.load_state_dict(ckpt["state_dict"])
    return module.eval()
