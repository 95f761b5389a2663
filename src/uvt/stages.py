"""What each pipeline stage computes. ``uvt.pipeline`` decides which stages run, keys and caches them;
the functions here only turn a config (plain values) and upstream artifact paths into files.

Stage configs are the subtrees that change a stage's output, nothing more: a sweep over the policy's
gamma never retrains the LAM or the MVAE because their keys do not see gamma.
"""

from __future__ import annotations

import hashlib
import json
import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, OmegaConf

log = logging.getLogger(__name__)

# Data keys that decide what demos are collected (not how they are batched).
DEMO_KEYS = ("suite", "tasks", "demos_per_task", "image_size", "cameras", "seed", "train_fraction")


def plain(node: Any) -> Any:
    return OmegaConf.to_container(node, resolve=True) if isinstance(node, DictConfig) else node


def trainer_kwargs(cfg: DictConfig) -> dict:
    return dict(plain(cfg.trainer))


# --- demos ---------------------------------------------------------------------------------

def demos_config(cfg: DictConfig) -> dict:
    d = plain(cfg.data)
    return {k: d.get(k) for k in DEMO_KEYS}


def external_demos_key(demos_dir: str) -> str:
    """Key of a user-supplied demos directory: names, sizes and mtimes of its HDF5 files."""
    files = sorted(Path(demos_dir).glob("*.hdf5"))
    if not files:
        raise FileNotFoundError(f"data.demos_dir={demos_dir!r} holds no *.hdf5 demo files")
    sig = [(f.name, f.stat().st_size, int(f.stat().st_mtime)) for f in files]
    return hashlib.sha256(json.dumps(sig).encode()).hexdigest()[:16]


def build_demos(cfg: DictConfig, out: Path) -> dict:
    from uvt.sim.collect import collect_suite

    d = plain(cfg.data)
    paths = collect_suite(d["suite"], out, tasks=d.get("tasks"), demos_per_task=int(d["demos_per_task"]),
                          image_size=int(d["image_size"]), cameras=tuple(d["cameras"]), seed=int(d["seed"]),
                          workers=d.get("workers"), train_fraction=float(d["train_fraction"]))
    from uvt.data.hdf5 import validate_file

    summary = {}
    for p in paths:
        s = validate_file(p)
        summary[s.task] = {"demos": s.num_demos, "samples": s.num_samples, "attempts": s.attempts,
                           "failures": s.failures}
    return {"tasks": summary, "demos": sum(v["demos"] for v in summary.values()),
            "samples": sum(v["samples"] for v in summary.values())}


def datamodule(cfg: DictConfig, demos_dir: Path, **kwargs):
    """The DemoDataModule for these demos, with the task paraphrases for instruction augmentation."""
    from uvt.data.datamodule import DemoDataModule

    paraphrases = {}
    try:
        from uvt.sim.tasks import all_tasks

        present = {f.stem for f in Path(demos_dir).glob("*.hdf5")}
        paraphrases = {t.name: list(t.paraphrases) for t in all_tasks() if t.name in present}
    except ImportError:  # user data with no registered tasks
        pass
    kw = {"paraphrases": paraphrases, **kwargs}
    dm = DemoDataModule.from_config(plain(cfg.data), demos_dir, **kw)
    dm.setup()
    return dm


# --- lam / codes ---------------------------------------------------------------------------

def _dev_run(cfg: DictConfig) -> dict:
    """``trainer.fast_dev_run`` enters the key of the stages that train, so a few-batch smoke model is
    never served from the cache to a real run (and unset it leaves the keys unchanged)."""
    dev = (cfg.get("trainer") or {}).get("fast_dev_run")
    return {"fast_dev_run": dev} if dev else {}


def lam_config(cfg: DictConfig) -> dict:
    return {"lam": plain(cfg.lam), "frame_gap": int(cfg.data.frame_gap), "seed": int(cfg.seed), **_dev_run(cfg)}


def build_lam(cfg: DictConfig, out: Path, demos_dir: Path) -> dict:
    from uvt.lam.train import train_lam

    dm = datamodule(cfg, demos_dir, batch_size=int(cfg.lam.batch_size))
    _, metrics = train_lam(plain(cfg.lam), dm.train_dataloader(), dm.val_dataloader(),
                           max_steps=int(cfg.lam.max_steps), out_dir=out, seed=int(cfg.seed),
                           trainer_kwargs=trainer_kwargs(cfg))
    return metrics


def build_codes(cfg: DictConfig, out: Path, demos_dir: Path, lam_dir: Path, lam_metrics: Mapping) -> dict:
    import numpy as np

    from uvt.lam.build import load_lam
    from uvt.lam.extract import extract_codes, write_codes_artifact

    lam = load_lam(_lam_ckpt(lam_dir))
    dm = datamodule(cfg, demos_dir, batch_size=int(cfg.lam.get("extract_batch_size", 256)))
    parts = [extract_codes(lam, dm.train_dataloader()), extract_codes(lam, dm.val_dataloader())]
    merged = {k: np.concatenate([p[k] for p in parts]) for k in ("demo", "t", "codes", "valid")}
    merged.update(num_tokens=parts[0]["num_tokens"], codebook_size=parts[0]["codebook_size"])
    write_codes_artifact(out, merged, lam=lam, metrics=dict(lam_metrics))
    return {"samples": int(len(merged["t"])), "valid": int(merged["valid"].sum()),
            "num_tokens": int(merged["num_tokens"]), "codebook_size": int(merged["codebook_size"])}


def _lam_ckpt(lam_dir: Path) -> Path:
    found = sorted(Path(lam_dir).glob("*.pt"))
    if not found:
        raise FileNotFoundError(f"no LAM checkpoint (*.pt) in {lam_dir}")
    return found[0]


# --- mvae / targets ------------------------------------------------------------------------

def mvae_config(cfg: DictConfig) -> dict:
    m = plain(cfg.mvae)
    m.pop("name", None)
    if m.get("source") != "synthetic":
        m.pop("synthetic", None)
        m["chunk"] = int(cfg.data.chunk)
    if m.get("codes_file"):  # a user's file: its content decides the key, not its path
        m["codes_file_sha"] = hashlib.sha256(Path(m["codes_file"]).read_bytes()).hexdigest()[:16]
    return {"mvae": m, "seed": int(cfg.seed), **_dev_run(cfg)}


def mvae_pairs(cfg: DictConfig, dm, codes_file: Path | None, split: str | None):
    """(action chunk, code) pairs for a split ('train', 'valid', or None for both), joined by (demo, t).
    ``dm``: the image-free DemoDataModule of the demos (None for the synthetic source)."""
    import numpy as np

    from uvt.data.artifacts import load_codes
    from uvt.mvae.data import join_codes, synthetic_pairs

    m = cfg.mvae
    if m.source == "synthetic":
        pairs = synthetic_pairs(seed=int(cfg.seed), **plain(m.synthetic))
        if split is None:
            return pairs
        train, val = pairs.split_by_demo(float(m.val_fraction), int(cfg.seed))
        return train if split == "train" else val
    if m.source != "dataset":
        raise ValueError(f"mvae.source={m.source!r}; valid: ['dataset', 'synthetic']")
    views = [dm.actions_view(s) for s in (["train", "valid"] if split is None else [split])]
    actions = np.concatenate([v["actions"] for v in views])
    demo = np.concatenate([v["demo"] for v in views])
    t = np.concatenate([v["t"] for v in views])
    return join_codes(actions, demo, t, load_codes(codes_file), str(codes_file))


def _actions_dm(cfg: DictConfig, demos_dir: Path | None):
    return None if cfg.mvae.source == "synthetic" else datamodule(cfg, demos_dir, load_images=False)


def build_mvae(cfg: DictConfig, out: Path, demos_dir: Path | None, codes_file: Path | None) -> dict:
    import shutil

    from uvt.mvae.artifact import save_artifact, train_mvae

    m = cfg.mvae
    dm = _actions_dm(cfg, demos_dir)
    train = mvae_pairs(cfg, dm, codes_file, "train")
    val = mvae_pairs(cfg, dm, codes_file, "valid")
    # The dataset's statistics, so the policy (which inherits the decoder) normalises the same way.
    stats = None if dm is None else dm.norm_stats["action"]
    module, metrics = train_mvae(train, val, plain(m.model), plain(m.loss), plain(m.optim),
                                 batch_size=int(m.batch_size), max_steps=int(m.max_steps), out_dir=out,
                                 seed=int(cfg.seed), trainer_kwargs=trainer_kwargs(cfg), val_every=int(m.val_every),
                                 action_stats=stats)
    save_artifact(out, module, metrics)
    shutil.rmtree(out / "checkpoints", ignore_errors=True)  # Lightning's, only needed while training
    return metrics


def build_targets(cfg: DictConfig, out: Path, mvae_dir: Path, demos_dir: Path | None, codes_file: Path | None) -> dict:
    from uvt.data.artifacts import save_targets
    from uvt.mvae.artifact import load_artifact, precompute_targets

    pairs = mvae_pairs(cfg, _actions_dm(cfg, demos_dir), codes_file, None)
    arrays = precompute_targets(load_artifact(mvae_dir), pairs)
    save_targets(out / "targets.npz", arrays["demo"], arrays["t"], arrays["u"], arrays["valid"])
    return {"targets": int(arrays["valid"].sum()), "masked": int((~arrays["valid"]).sum()),
            "latent_dim": int(arrays["u"].shape[1])}
