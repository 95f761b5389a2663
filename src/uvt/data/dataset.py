"""Chunked samples over demo files, held in memory.

``load_demos`` reads every demo of every task file once (uint8 frames, float32 actions/proprio) and
splits them by the files' /mask. ``ChunkDataset`` indexes every (demo, t) of a split and returns the
training sample of docs/architecture.md; codes and targets artifacts join by (demo, t).
``action_chunks`` is the image-free view the MVAE stage trains on. ``norm_stats`` computes the
q01/q99 statistics once per set of files and caches them in a JSON file next to the data.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.data import Dataset

from uvt.core.config import digest
from uvt.core.fileio import write_json_atomic
from uvt.data.demos import SPLITS, Demo, DemoSet
from uvt.data.hdf5 import PART_SUFFIX, DemoFile, DemoFileError, split_demos
from uvt.data.keymap import KeyMap, make_key_map
from uvt.data.normalize import quantile_stats

log = logging.getLogger(__name__)

STATS_VERSION = 1


def find_demo_files(source: str | os.PathLike | Sequence[str | os.PathLike]) -> list[Path]:
    """A directory (its ``*.hdf5``, sorted; unfinished ``*.part`` recordings are not matched) or an
    explicit list of files."""
    if isinstance(source, (str, os.PathLike)):
        src = Path(source)
        if src.is_dir():
            files = sorted(p for p in src.glob("*.hdf5") if p.is_file())
            if not files:
                parts = sorted(p.name for p in src.glob(f"*{PART_SUFFIX}"))
                hint = f" (unfinished recordings: {parts})" if parts else ""
                raise FileNotFoundError(f"{src}: no *.hdf5 demo files{hint}")
            return files
        files = [src]
    else:
        files = [Path(p) for p in source]
    if not files:
        raise FileNotFoundError("no demo files given")
    for p in files:
        if not p.is_file() and not p.name.endswith(PART_SUFFIX):
            raise FileNotFoundError(f"{p}: no such demo file")
    return files


FORMATS = ("hdf5", "lerobot")


def load_demos(source, key_map: KeyMap | str | Mapping | None = None, *, tasks: Sequence[str] | None = None,
               load_images: bool = True, train_fraction: float = 0.9, split_seed: int = 0,
               format: str = "hdf5", feature_map: Any = None) -> DemoSet:
    """Read every demo of the task files into memory. Files without /mask are split with
    ``split_demos(train_fraction, split_seed)``. Proprio dims must agree across files; action dims
    may differ (e.g. 14-d and 12-d bimanual tasks): samples are padded to the largest, see
    ``action_chunks``. ``format='lerobot'``: ``source`` is a LeRobot dataset root read through
    ``feature_map`` (``uvt.data.lerobot.load_lerobot_demos``); ``key_map`` does not apply."""
    if format not in FORMATS:
        raise ValueError(f"data format {format!r}; valid: {list(FORMATS)}")
    if format == "lerobot":
        from uvt.data.lerobot import load_lerobot_demos

        return load_lerobot_demos(source, feature_map, tasks=tasks, load_images=load_images,
                                  train_fraction=train_fraction, split_seed=split_seed)
    km = make_key_map(key_map)
    files = find_demo_files(source)
    opened = [DemoFile(p, km) for p in files]
    try:
        if tasks is not None:
            have = {f.task: f for f in opened}
            missing = sorted(set(tasks) - set(have))
            if missing:
                raise DemoFileError(f"tasks {missing} not found; files hold {sorted(have)}")
            opened_sel = [have[t] for t in tasks]
        else:
            opened_sel = opened
        names = [f.task for f in opened_sel]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise DemoFileError(f"task(s) {dup} appear in more than one file: "
                                f"{[str(f.path) for f in opened_sel if f.task in dup]}")
        _check_same(opened_sel, "proprio_dim", "proprio dim")
        if load_images:
            _check_same(opened_sel, "image_shape", "image size (H, W)")
        out = DemoSet(files=[f.path for f in opened_sel], tasks=names,
                      instructions=[f.instruction for f in opened_sel],
                      splits={s: [] for s in SPLITS},
                      action_dim=max(f.summary.action_dim for f in opened_sel),
                      task_action_dims=[f.summary.action_dim for f in opened_sel],
                      proprio_dim=opened_sel[0].summary.proprio_dim)
        if len(set(out.task_action_dims)) > 1:
            log.info("mixed action dims %s: padded with zeros to %d (action_dim_mask marks the real dims)",
                     dict(zip(names, out.task_action_dims)), out.action_dim)
        for task_id, f in enumerate(opened_sel):
            split_of = _file_split(f, train_fraction, split_seed)
            for name in f.demo_names:
                if name not in split_of:
                    continue
                demo = Demo(key=f"{f.task}/{name}", task_id=task_id, actions=f.actions(name),
                            proprio=f.proprio(name), images=f.images(name) if load_images else None)
                out.splits[split_of[name]].append(demo)
    finally:
        for f in opened:
            f.close()
    image_mb = sum(d.images.nbytes for d in out.demos() if d.images is not None) / 2**20
    log.info("loaded %d tasks, %d train / %d valid demos, %d steps; images in memory: %.1f MB",
             len(out.tasks), len(out.splits["train"]), len(out.splits["valid"]),
             sum(d.length for d in out.demos()), image_mb)
    return out


def _check_same(files: list[DemoFile], attr: str, what: str) -> None:
    values = {str(f.path): getattr(f.summary, attr) for f in files}
    if len(set(values.values())) > 1:
        raise DemoFileError(f"files disagree on {what}: {values}; train one robot type per dataset")


def _file_split(f: DemoFile, train_fraction: float, split_seed: int) -> dict[str, str]:
    train, valid = f.split("train"), f.split("valid")
    if train is None:
        log.warning("%s: no /mask; splitting its demos with train_fraction=%s, seed=%s",
                    f.path, train_fraction, split_seed)
        train, valid = split_demos(f.demo_names, train_fraction, split_seed)
    out = {n: "train" for n in train}
    for n in valid:
        if n in out:
            raise DemoFileError(f"{f.path}: {n} is in both mask/train and mask/valid")
        out[n] = "valid"
    unassigned = [n for n in f.demo_names if n not in out]
    if unassigned:  # robomimic masks may leave demos out on purpose (e.g. subsets); say so, don't guess
        log.warning("%s: %d demos in neither mask/train nor mask/valid are not used: %s",
                    f.path, len(unassigned), unassigned[:5])
    return out


# ---------------------------------------------------------------------------------------------------
# Normalisation statistics, cached next to the data
# ---------------------------------------------------------------------------------------------------

def _fingerprint(files: Sequence[Path], key_map: KeyMap) -> dict[str, Any]:
    entries = []
    for p in files:
        st = p.stat()
        entries.append({"name": p.name, "size": st.st_size, "mtime_ns": st.st_mtime_ns})
    return {"version": STATS_VERSION, "files": entries, "key_map": key_map.to_dict()}


def stats_cache_path(files: Sequence[Path], key_map: KeyMap) -> Path:
    # Not a stage key: a new name only costs one recomputation of the statistics.
    return Path(files[0]).parent / f"uvt_stats_{digest(_fingerprint(files, key_map), 12)}.json"


def compute_norm_stats(demos: Sequence[Demo]) -> dict[str, Any]:
    """q01/q99 over every step of every demo (actions and proprio), as plain lists. With mixed
    action dims each dimension's quantiles come from the demos that have it; a dimension no demo
    has cannot occur (the padded width is the largest demo's)."""
    if not demos:
        raise ValueError("compute_norm_stats: no demos")
    d_max = max(d.action_dim for d in demos)
    q: dict[str, list[float]] = {"q01": [], "q99": []}
    for j in range(d_max):
        col = np.concatenate([d.actions[:, j] for d in demos if d.action_dim > j])
        for k, v in quantile_stats(col[:, None]).items():
            q[k].append(float(v[0]))
    prop = np.concatenate([d.proprio for d in demos])
    return {"action": q, "proprio": {k: v.tolist() for k, v in quantile_stats(prop).items()},
            "num_steps": int(sum(d.length for d in demos))}


def norm_stats(demo_set: DemoSet, key_map: KeyMap | str | Mapping | None = None, *,
               cache: bool = True) -> dict[str, Any]:
    """Statistics of all demos (both splits) of the set, read from / written to the cache JSON next to
    the files. The cache name hashes the files' names, sizes and mtimes and the key map, so a changed
    file makes a new one. An unwritable data directory only costs the recomputation."""
    km = make_key_map(key_map)
    path = stats_cache_path(demo_set.files, km)
    if cache and path.is_file():
        try:
            stored = json.loads(path.read_text())
            if stored.get("fingerprint") == _fingerprint(demo_set.files, km):
                return stored["stats"]
        except (ValueError, KeyError) as e:
            log.warning("%s: unreadable stats cache (%s); recomputing", path, e)
    stats = compute_norm_stats(demo_set.demos())
    if cache:
        try:
            write_json_atomic(path, {"fingerprint": _fingerprint(demo_set.files, km), "stats": stats}, indent=None)
        except OSError as e:
            log.warning("%s: cannot cache normalisation stats (%s)", path, e)
    return stats


# ---------------------------------------------------------------------------------------------------
# Chunks and artifact joins
# ---------------------------------------------------------------------------------------------------

def _chunks_of(actions: np.ndarray, chunk: int, action_dim: int) -> tuple[np.ndarray, np.ndarray]:
    """(T, k, action_dim) windows a_{t:t+k}, padded past the end with the last action and with zero
    columns beyond the demo's own dim; (T, k) mask of the steps inside the episode."""
    T, d = actions.shape
    if d < action_dim:
        actions = np.concatenate([actions, np.zeros((T, action_dim - d), actions.dtype)], axis=1)
    padded = np.concatenate([actions, np.repeat(actions[-1:], chunk - 1, axis=0)])
    windows = np.lib.stride_tricks.sliding_window_view(padded, chunk, axis=0)  # (T, d, k)
    mask = (np.arange(T)[:, None] + np.arange(chunk)[None, :]) < T
    return np.ascontiguousarray(windows.transpose(0, 2, 1)), mask


def action_chunks(demos: Sequence[Demo], chunk: int, action_dim: int | None = None) -> dict[str, np.ndarray]:
    """The image-free view: every (demo, t) of ``demos`` with its action chunk.
    Returns actions (S, k, d) float32, action_mask (S, k) bool, action_dim_mask (S, d) bool (False for
    the zero columns of a demo with fewer dims than d), demo (S,) str, t (S,) int64, task_id (S,) int64.
    ``action_dim`` (d) defaults to the largest dim among ``demos``."""
    if chunk < 1:
        raise ValueError(f"chunk must be >= 1, got {chunk}")
    if not demos:
        raise ValueError("action_chunks: no demos in this split")
    d_max = max(d.action_dim for d in demos) if action_dim is None else action_dim
    if d_max < max(d.action_dim for d in demos):
        raise ValueError(f"action_chunks: action_dim={d_max} < a demo's dim {max(d.action_dim for d in demos)}")
    acts, masks = zip(*(_chunks_of(d.actions, chunk, d_max) for d in demos))
    dim_mask = np.concatenate([np.broadcast_to(np.arange(d_max) < d.action_dim, (d.length, d_max)) for d in demos])
    return {"actions": np.concatenate(acts).astype(np.float32), "action_mask": np.concatenate(masks),
            "action_dim_mask": dim_mask,
            "demo": np.concatenate([np.full(d.length, d.key) for d in demos]),
            "t": np.concatenate([np.arange(d.length, dtype=np.int64) for d in demos]),
            "task_id": np.concatenate([np.full(d.length, d.task_id, dtype=np.int64) for d in demos])}


def join_rows(demos: Sequence[Demo], art_demo: np.ndarray, art_t: np.ndarray, what: str) -> np.ndarray:
    """For each sample (demo order, then t) the row of the artifact with the same (demo, t), or -1.
    Rows of demos outside ``demos`` are ignored (another split or task); a row whose t lies outside
    its demo means the artifact was made from other data, and raises."""
    offsets, lengths, pos = {}, {}, 0
    for d in demos:
        offsets[d.key], lengths[d.key] = pos, d.length
        pos += d.length
    rows = np.full(pos, -1, dtype=np.int64)
    uniq, inverse = np.unique(art_demo, return_inverse=True)
    known = np.array([u in offsets for u in uniq], dtype=bool)
    sel = np.flatnonzero(known[inverse])
    if sel.size == 0:
        raise ValueError(f"{what}: no (demo, t) row matches this split's {len(demos)} demos "
                         f"(artifact demos e.g. {uniq[:3].tolist()}, split demos e.g. {[d.key for d in demos[:3]]})")
    names = uniq[inverse[sel]]
    t = art_t[sel]
    length = np.array([lengths[n] for n in names])
    if (t >= length).any():
        i = int(np.argmax(t >= length))
        raise ValueError(f"{what}: row (demo={names[i]!r}, t={int(t[i])}) lies past the end of that demo "
                         f"(length {int(length[i])}); the artifact was made from other data")
    rows[np.array([offsets[n] for n in names]) + t] = sel
    return rows


def _attach(demos, art: Mapping[str, np.ndarray], value_key: str, what: str) -> tuple[np.ndarray, np.ndarray]:
    """(values per sample, valid per sample). Samples the artifact has no row for are invalid; their
    value is zeros, which the valid flag masks."""
    rows = join_rows(demos, art["demo"], art["t"], what)
    found = rows >= 0
    valid = found & art["valid"][np.where(found, rows, 0)]
    values = np.zeros((rows.shape[0], *art[value_key].shape[1:]), dtype=art[value_key].dtype)
    values[valid] = art[value_key][rows[valid]]
    missing = int((~found).sum())
    if missing:
        log.warning("%s: %d of %d samples have no row; they are masked (valid=False)", what, missing, rows.shape[0])
    return values, valid


class ChunkDataset(Dataset):
    """Every (demo, t) of a split as a training sample (batch keys of docs/architecture.md).

    ``dataset[i]`` or ``dataset[(i, epoch)]``: the epoch (from ``SeededSampler``) only picks the
    paraphrase, so the same seed reproduces the same samples.
    """

    def __init__(self, demos: Sequence[Demo], instructions: Sequence[str], *, chunk: int, frame_gap: int,
                 action_dim: int | None = None, codes: Mapping[str, np.ndarray] | None = None,
                 targets: Mapping[str, np.ndarray] | None = None,
                 paraphrases: Sequence[Sequence[str]] | None = None, seed: int = 0):
        if frame_gap < 1:
            raise ValueError(f"frame_gap must be >= 1, got {frame_gap}")
        self.demos = list(demos)
        self.instructions = list(instructions)
        self.chunk, self.frame_gap, self.seed = chunk, frame_gap, seed
        view = action_chunks(self.demos, chunk, action_dim) if self.demos else None
        self._view = view
        self._demo_idx = (np.concatenate([np.full(d.length, i) for i, d in enumerate(self.demos)]) if demos
                          else np.zeros(0, int))
        # options[task_id]: the instruction and its paraphrases (augmentation draws uniformly)
        self._options = [[ins, *(paraphrases[i] if paraphrases else ())] for i, ins in enumerate(self.instructions)]
        self._codes = _attach(self.demos, codes, "codes", "codes artifact") if codes is not None and demos else None
        self._targets = _attach(self.demos, targets, "u", "targets artifact") if targets is not None and demos else None

    def __len__(self) -> int:
        return int(self._demo_idx.shape[0])

    def __getitem__(self, idx: int | tuple[int, int]) -> dict[str, Any]:
        i, epoch = idx if isinstance(idx, tuple) else (idx, 0)
        demo = self.demos[self._demo_idx[i]]
        t = int(self._view["t"][i])
        future = t + self.frame_gap
        options = self._options[demo.task_id]
        pick = 0 if len(options) == 1 else int(np.random.default_rng((self.seed, epoch, i)).integers(len(options)))
        out: dict[str, Any] = {
            "demo": demo.key, "t": torch.tensor(t, dtype=torch.int64),
            "task_id": torch.tensor(demo.task_id, dtype=torch.int64),
            "instruction": options[pick],
            "proprio": torch.from_numpy(demo.proprio[t]),
            "actions": torch.from_numpy(self._view["actions"][i]),
            "action_mask": torch.from_numpy(self._view["action_mask"][i]),
            "action_dim_mask": torch.from_numpy(self._view["action_dim_mask"][i]),
            "future_valid": torch.tensor(future < demo.length),
        }
        if demo.images is not None:
            out["images"] = torch.from_numpy(demo.images[t])
            out["future_images"] = torch.from_numpy(demo.images[min(future, demo.length - 1)])
        if self._codes is not None:
            out["codes"] = torch.from_numpy(self._codes[0][i])
            out["code_valid"] = torch.tensor(bool(self._codes[1][i]))
        if self._targets is not None:
            out["uvt"] = torch.from_numpy(self._targets[0][i])
            out["uvt_valid"] = torch.tensor(bool(self._targets[1][i]))
        return out

    def actions_view(self) -> dict[str, np.ndarray]:
        """Image-free arrays of all samples (see ``action_chunks``)."""
        if self._view is None:
            raise ValueError("actions_view: this split has no demos")
        return dict(self._view)
