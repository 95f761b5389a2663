"""Checks that fail a run before any stage starts, naming the key and the problem: every path the
config names must exist (a missing codes file must not cost a demo collection first)."""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig

from uvt.pipeline.base import STAGE_ORDER


def check_paths(cfg: DictConfig) -> None:
    data = cfg.get("data") or {}
    demos_dir = data.get("demos_dir")
    if demos_dir and not Path(demos_dir).expanduser().is_dir():
        raise FileNotFoundError(f"data.demos_dir={demos_dir}: no such directory")
    fmt = data.get("format", "hdf5")
    if fmt not in ("hdf5", "lerobot"):
        raise ValueError(f"data.format={fmt!r}; valid: hdf5 | lerobot")
    if fmt == "lerobot" and not demos_dir and _planned(cfg) != ["demos"]:
        raise ValueError("data.format=lerobot reads a LeRobot dataset: set data.demos_dir=<dataset root> "
                         "(collection writes HDF5 demos, the default format)")
    if demos_dir and fmt == "hdf5":
        check_demo_files(Path(demos_dir).expanduser(), data)
    mvae = cfg.get("mvae") or {}
    codes = mvae.get("codes_file")
    if codes and not Path(codes).expanduser().is_file():
        raise FileNotFoundError(f"mvae.codes_file={codes}: no such file (a codes .npz, see docs/mvae.md)")
    if cfg.get("backbone") is not None and "policy" in _planned(cfg):
        from uvt.policy.build import check_backbone_paths

        check_backbone_paths(cfg.backbone)
    check_init(cfg)


def check_init(cfg: DictConfig) -> None:
    """``+pretrain``, ``policy.init_from`` and ``policy.augment``: a valid pretrain node, a uvt policy
    checkpoint (not both), augmentation values the frames allow."""
    planned = _planned(cfg)
    if cfg.get("pretrain") is not None and "pretrain" in planned:
        from uvt.pipeline.pretrain import _node

        _node(cfg)
    if "policy" not in planned:
        return
    augment = (cfg.get("policy") or {}).get("augment")
    if augment is not None:
        from uvt.core.config import to_plain
        from uvt.policy.augment import check_augment

        size = int((cfg.get("data") or {}).get("image_size", 0) or 0)
        check_augment(to_plain(augment), (size, size) if size else (1 << 30, 1 << 30))
    init = (cfg.get("policy") or {}).get("init_from")
    if init is None:
        return
    if cfg.get("pretrain") is not None:
        raise ValueError(f"policy.init_from={init} and +pretrain={cfg.pretrain.get('name')} both give the policy's "
                         "initial weights: choose one")
    from uvt.policy.transfer import read_policy_checkpoint

    read_policy_checkpoint(init, "policy.init_from", mmap=True)


def _planned(cfg: DictConfig) -> list[str]:
    until = cfg.get("run_until", "policy")
    return list(STAGE_ORDER[: STAGE_ORDER.index(until) + 1]) if until in STAGE_ORDER else []


def check_demo_files(demos_dir: Path, data) -> None:
    """A user's HDF5 demos: readable through the key map, frames of ``data.image_size`` (the policy is
    built for it), and for a LIBERO suite only that suite's tasks (a libero_object file under
    data=libero_spatial would train on one suite and evaluate on another)."""
    from uvt.core.config import to_plain
    from uvt.data.dataset import find_demo_files
    from uvt.data.hdf5 import validate_file
    from uvt.data.keymap import make_key_map
    from uvt.sim.tasks import LIBERO_SUITES, get_suite

    km = make_key_map(to_plain(data.get("key_map")), list(data.get("cameras") or []))
    files = find_demo_files(demos_dir)
    wanted = data.get("tasks")
    suite = data.get("suite")
    valid = [t.name for t in get_suite(suite)] if suite in LIBERO_SUITES else None
    size = int(data.get("image_size", 0))
    for f in files:
        s = validate_file(f, km)
        if wanted is not None and s.task not in wanted:
            continue
        if valid is not None and s.task not in valid:
            from uvt.sim.tasks import get_task

            try:
                other = f"a task of {get_task(s.task).suite}"
            except KeyError:
                other = "not a LIBERO task"
            raise ValueError(f"{f}: its task {s.task!r} is {other}, but data={suite}; point data.demos_dir at "
                             f"that suite's files or choose data=<its suite>. {suite}'s tasks: {valid}")
        if tuple(s.image_shape) not in ((-1, -1), (size, size)):
            raise ValueError(f"{f}: frames are {s.image_shape[0]}x{s.image_shape[1]} but data.image_size={size}: "
                             f"set data.image_size={s.image_shape[0]} (the policy is built for that size)")
