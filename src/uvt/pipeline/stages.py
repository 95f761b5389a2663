"""What each cached pipeline stage computes. ``uvt.pipeline.graph`` decides which stages run, keys and
caches them; the functions here only turn a config (plain values) and upstream artifact paths into files.

Stage configs are the subtrees that change a stage's output, nothing more: a sweep over the policy's
gamma never retrains the LAM or the MVAE because their keys do not see gamma.
"""

from __future__ import annotations

import hashlib
import logging
import math
from collections.abc import Mapping
from pathlib import Path

from omegaconf import DictConfig

from uvt.core.config import digest, to_plain
from uvt.pipeline.base import Stage, StageResult
from uvt.pipeline.trainer import trainer_kwargs

log = logging.getLogger(__name__)

# Data keys that decide what demos are collected (not how they are batched).
DEMO_KEYS = ("suite", "tasks", "demos_per_task", "image_size", "cameras", "seed", "train_fraction")
STAGE_CHECKPOINTS = 20     # resume checkpoints per LAM / MVAE fit (stage_ckpt_every)


# --- demos ---------------------------------------------------------------------------------

def demos_config(cfg: DictConfig) -> dict:
    d = to_plain(cfg.data)
    out = {k: d.get(k) for k in DEMO_KEYS}
    if d.get("render_mode", "standard") != "standard":   # other frames; standard keeps the keys it always had
        out["render_mode"] = d["render_mode"]
    return out


def external_demos_key(demos_dir: str) -> str:
    """Key of a user-supplied demos directory: names, sizes and mtimes of its HDF5 files."""
    files = sorted(Path(demos_dir).glob("*.hdf5"))
    if not files:
        raise FileNotFoundError(f"data.demos_dir={demos_dir!r} holds no *.hdf5 demo files")
    sig = [(f.name, f.stat().st_size, int(f.stat().st_mtime)) for f in files]
    return digest(sig, stable=False)   # as these keys were always made: cached demos keep their keys


def build_demos(cfg: DictConfig, out: Path) -> dict:
    from uvt.sim.collect import collect_suite

    d = to_plain(cfg.data)
    paths = collect_suite(d["suite"], out, tasks=d.get("tasks"), demos_per_task=int(d["demos_per_task"]),
                          image_size=int(d["image_size"]), cameras=tuple(d["cameras"]), seed=int(d["seed"]),
                          workers=d.get("workers"), train_fraction=float(d["train_fraction"]),
                          render=str(d.get("render") or "inline"),
                          render_mode=str(d.get("render_mode") or "standard"))
    from uvt.data.hdf5 import validate_file
    from uvt.data.keymap import make_key_map

    key_map = make_key_map(None, d["cameras"])     # the cameras just recorded, not the default pair
    summary = {}
    for p in paths:
        s = validate_file(p, key_map)
        summary[s.task] = {"demos": s.num_demos, "samples": s.num_samples, "attempts": s.attempts,
                           "failures": s.failures}
    return {"tasks": summary, "demos": sum(v["demos"] for v in summary.values()),
            "samples": sum(v["samples"] for v in summary.values())}


def datamodule(cfg: DictConfig, demos_dir: Path, **kwargs):
    """The DemoDataModule for these demos, with the task paraphrases for instruction augmentation."""
    from uvt.data.datamodule import DemoDataModule
    from uvt.sim.tasks import get_task

    paraphrases = {}
    wanted = cfg.data.get("tasks")
    if cfg.data.get("format", "hdf5") == "lerobot":
        from uvt.data.lerobot import lerobot_task_names

        names = lerobot_task_names(demos_dir)
    else:   # LIBERO's files are <task>_demo.hdf5
        names = [f.name.split(".")[0].removesuffix("_demo") for f in Path(demos_dir).glob("*.hdf5")]
    for name in names:
        if wanted is not None and name not in wanted:
            continue
        try:
            paraphrases[name] = list(get_task(name).paraphrases)
        except KeyError:   # user data of a task we do not know: no augmentation
            pass
    kw = {"paraphrases": paraphrases, **kwargs}
    dm = DemoDataModule.from_config(to_plain(cfg.data), demos_dir, **kw)
    dm.setup()
    return dm


# --- lam / codes ---------------------------------------------------------------------------

def _dev_run(cfg: DictConfig) -> dict:
    """``trainer.fast_dev_run`` enters the key of the stages that train, so a few-batch smoke model is
    never served from the cache to a real run (and unset it leaves the keys unchanged)."""
    dev = (cfg.get("trainer") or {}).get("fast_dev_run")
    return {"fast_dev_run": dev} if dev else {}


def upstream_seed(cfg: DictConfig) -> int:
    """Seed of the LAM and MVAE stages: ``upstream_seed``, or the run's ``seed`` when it is null. The
    benchmark fixes it, so that policy seeds vary the policy alone and share one LAM and one MVAE (the
    paper trains the MVAE once on the demonstrations)."""
    s = cfg.get("upstream_seed")
    return int(cfg.seed if s is None else s)


def lam_config(cfg: DictConfig) -> dict:
    return {"lam": to_plain(cfg.lam), "frame_gap": int(cfg.data.frame_gap), "seed": upstream_seed(cfg), **_dev_run(cfg)}


def stage_ckpt_every(max_steps: int) -> int:
    """Steps between the resume checkpoints of an upstream training stage (LAM, MVAE): 20 per fit, so
    a killed build loses at most 5 % of its steps. Not a config key: it must not change stage keys."""
    return max(1, math.ceil(int(max_steps) / STAGE_CHECKPOINTS))


def build_lam(cfg: DictConfig, out: Path, demos_dir: Path, run_dir: Path | None = None) -> dict:
    """Train the LAM in the build's work dir ``out``; a build killed before continues from its last
    checkpoint there (the stage is built with ``resumable``: the work dir outlives the kill)."""
    import shutil

    from uvt.lam.train import RESUME_DIR, resume_checkpoint, train_lam
    from uvt.pipeline.loggers import CSVCheckpointSync, ResumableCSVLogger

    dm = datamodule(cfg, demos_dir, batch_size=int(cfg.lam.batch_size))
    max_steps = int(cfg.lam.max_steps)
    csv = ResumableCSVLogger(out, name="logs/version_0", fresh=resume_checkpoint(out) is None)
    kw = {**trainer_kwargs(cfg, single_process=True), "logger": csv, "callbacks": [CSVCheckpointSync(csv)]}
    _, metrics = train_lam(to_plain(cfg.lam), dm.train_dataloader(), dm.val_dataloader(),
                           max_steps=max_steps, out_dir=out, seed=upstream_seed(cfg), trainer_kwargs=kw,
                           ckpt_every=stage_ckpt_every(max_steps),
                           record_resume_to=(run_dir, "lam") if run_dir is not None else None)
    shutil.rmtree(out / RESUME_DIR, ignore_errors=True)   # only needed while training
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
    m = to_plain(cfg.mvae)
    m.pop("name", None)
    if m.get("source") != "synthetic":
        m.pop("synthetic", None)
        m["chunk"] = int(cfg.data.chunk)
    if m.get("codes_file"):  # a user's file: its content decides the key, not its path
        m["codes_file_sha"] = hashlib.sha256(Path(m["codes_file"]).read_bytes()).hexdigest()[:16]
    return {"mvae": m, "seed": upstream_seed(cfg), **_dev_run(cfg)}


def mvae_pairs(cfg: DictConfig, dm, codes_file: Path | None, split: str | None):
    """(action chunk, code) pairs for a split ('train', 'valid', or None for both), joined by (demo, t).
    ``dm``: the image-free DemoDataModule of the demos (None for the synthetic source)."""
    import numpy as np

    from uvt.data.artifacts import load_codes
    from uvt.mvae.data import join_codes, synthetic_pairs

    m = cfg.mvae
    if m.source == "synthetic":
        pairs = synthetic_pairs(seed=upstream_seed(cfg), **to_plain(m.synthetic))
        if split is None:
            return pairs
        train, val = pairs.split_by_demo(float(m.val_fraction), upstream_seed(cfg))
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


def build_mvae(cfg: DictConfig, out: Path, demos_dir: Path | None, codes_file: Path | None,
               run_dir: Path | None = None) -> dict:
    """Train the MVAE in the build's work dir ``out``, continuing a killed build's last checkpoint
    there (like the LAM), and save the artifact."""
    import shutil

    from uvt.mvae.artifact import RESUME_DIR, save_artifact, train_mvae

    m = cfg.mvae
    dm = _actions_dm(cfg, demos_dir)
    train = mvae_pairs(cfg, dm, codes_file, "train")
    val = mvae_pairs(cfg, dm, codes_file, "valid")
    # The dataset's statistics, so the policy (which inherits the decoder) normalises the same way.
    stats = None if dm is None else dm.norm_stats["action"]
    module, metrics = train_mvae(train, val, to_plain(m.model), to_plain(m.loss), to_plain(m.optim),
                                 batch_size=int(m.batch_size), max_steps=int(m.max_steps), out_dir=out,
                                 seed=upstream_seed(cfg), trainer_kwargs=trainer_kwargs(cfg, single_process=True),
                                 val_every=int(m.val_every),
                                 action_stats=stats, ckpt_every=stage_ckpt_every(int(m.max_steps)),
                                 record_resume_to=(run_dir, "mvae") if run_dir is not None else None)
    save_artifact(out, module, metrics)
    for d in ("checkpoints", RESUME_DIR):   # Lightning's, only needed while training
        shutil.rmtree(out / d, ignore_errors=True)
    return metrics


def build_targets(cfg: DictConfig, out: Path, mvae_dir: Path, demos_dir: Path | None, codes_file: Path | None) -> dict:
    from uvt.data.artifacts import save_targets
    from uvt.mvae.artifact import load_artifact, precompute_targets

    pairs = mvae_pairs(cfg, _actions_dm(cfg, demos_dir), codes_file, None)
    arrays = precompute_targets(load_artifact(mvae_dir), pairs)
    save_targets(out / "targets.npz", arrays["demo"], arrays["t"], arrays["u"], arrays["valid"])
    return {"targets": int(arrays["valid"].sum()), "masked": int((~arrays["valid"]).sum()),
            "latent_dim": int(arrays["u"].shape[1])}


# --- the cached stages, as the graph sees them ------------------------------------------------

def _provided_demos(ctx) -> StageResult | None:
    """A user-supplied demos directory (``data.demos_dir``: HDF5 files, or a LeRobot dataset root with
    ``data.format=lerobot``) stands in for the collection stage."""
    data = ctx.cfg.data if "data" in ctx.cfg else {}
    d = data.get("demos_dir")
    if not d:
        return None
    if data.get("format", "hdf5") == "lerobot":
        from uvt.data.lerobot import lerobot_demos_key

        key = lerobot_demos_key(d, to_plain(data.get("feature_map")), list(data.cameras))
    else:
        key = external_demos_key(d)
    return StageResult("demos", key, Path(d), True, 0.0, {"external": str(d)})


CACHED_STAGES = (
    Stage("demos", (), demos_config, lambda c, out, key: build_demos(c.cfg, out), resumable=True,
          provided=_provided_demos),
    Stage("lam", ("demos",), lam_config, lambda c, out, key: build_lam(c.cfg, out, c.path_of("demos"), c.run_dir),
          resumable=True),
    Stage("codes", ("lam",), lam_config, lambda c, out, key: build_codes(
        c.cfg, out, c.path_of("demos"), c.path_of("lam"), c.results["lam"].metrics)),
    # version 2: the RNG streams of its training steps no longer see the draws made between steps (a
    # new epoch's loader iterator drew one), so that a resumed fit ends where an uninterrupted one does
    Stage("mvae", ("demos", "codes"), mvae_config, lambda c, out, key: build_mvae(
        c.cfg, out, c.path_of("demos"), c.codes_file(), c.run_dir), version="2", resumable=True),
    Stage("targets", ("mvae",), mvae_config, lambda c, out, key: build_targets(
        c.cfg, out, c.path_of("mvae"), c.path_of("demos"), c.codes_file())),
)
