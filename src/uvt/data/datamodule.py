"""LightningDataModule over demo files: in-memory chunked samples, seeded shuffling, optional codes /
targets artifacts and the image-free actions view for the MVAE stage."""

from __future__ import annotations

import logging
import os
from collections.abc import Mapping, Sequence
from typing import Any

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader

from uvt.data.artifacts import load_codes, load_targets
from uvt.data.dataset import FORMATS, ChunkDataset, DemoSet, load_demos, norm_stats
from uvt.data.keymap import make_key_map
from uvt.data.resumable import ResumableLoader, SeededSampler

log = logging.getLogger(__name__)


class DemoDataModule(L.LightningDataModule):
    """``data_dir``: a directory of ``<Task>.hdf5`` files or a list of files; with ``format='lerobot'``
    the root of a LeRobot dataset, read through ``feature_map`` (docs/data.md#lerobot).

    After ``setup()``: ``tasks`` (task_id -> name), ``instructions``, ``norm_stats`` (plain dict,
    q01/q99 of actions and proprio over all demos), ``action_dim``, ``proprio_dim``,
    ``train_dataset`` / ``val_dataset`` and ``actions_view(split)``.
    """

    def __init__(self, data_dir: str | os.PathLike | Sequence[str | os.PathLike], *, chunk: int = 8,
                 frame_gap: int = 8, batch_size: int = 32, num_workers: int = 0,
                 key_map: Any = None, cameras: Sequence[str] | None = None, tasks: Sequence[str] | None = None,
                 codes_file: str | os.PathLike | None = None, targets_file: str | os.PathLike | None = None,
                 paraphrases: Mapping[str, Sequence[str]] | None = None, seed: int = 0,
                 load_images: bool = True, train_fraction: float = 0.9,
                 expect_tokens: int | None = None, expect_codebook: int | None = None,
                 cache_stats: bool = True, format: str = "hdf5", feature_map: Any = None):
        super().__init__()
        if chunk < 1 or frame_gap < 1 or batch_size < 1 or num_workers < 0:
            raise ValueError(f"DemoDataModule: chunk={chunk}, frame_gap={frame_gap}, batch_size={batch_size} "
                             f"must be >= 1 and num_workers={num_workers} >= 0")
        self.data_dir = data_dir
        self.chunk, self.frame_gap = chunk, frame_gap
        self.batch_size, self.num_workers = batch_size, num_workers
        if format not in FORMATS:
            raise ValueError(f"data.format={format!r}; valid: {list(FORMATS)}")
        if format == "lerobot" and key_map is not None:
            raise ValueError("data.key_map names HDF5 keys; a LeRobot dataset (data.format=lerobot) is read "
                             "through data.feature_map")
        if format == "hdf5" and feature_map is not None:
            raise ValueError("data.feature_map names LeRobot features; set data.format=lerobot, or use "
                             "data.key_map for HDF5 files")
        self.format = format
        self.key_map = make_key_map(key_map, cameras)
        self.feature_map = None
        if format == "lerobot":  # checked now, so a bad map fails before any stage starts
            from uvt.data.lerobot import make_feature_map

            self.feature_map = make_feature_map(feature_map, cameras)
            if cameras is not None and len(cameras) != len(self.feature_map.cameras):
                raise ValueError(f"data.feature_map.cameras names {len(self.feature_map.cameras)} features "
                                 f"{list(self.feature_map.cameras)} but data.cameras has {len(cameras)} "
                                 f"{list(cameras)}; the policy takes one view per data.cameras entry")
        self.task_filter = list(tasks) if tasks is not None else None
        self.codes_file, self.targets_file = codes_file, targets_file
        self.paraphrases = {k: list(v) for k, v in (paraphrases or {}).items()}
        self.seed, self.load_images, self.train_fraction = seed, load_images, train_fraction
        self.expect_tokens, self.expect_codebook = expect_tokens, expect_codebook
        self.cache_stats = cache_stats
        self.demo_set: DemoSet | None = None
        self.train_dataset: ChunkDataset | None = None
        self.val_dataset: ChunkDataset | None = None
        self.norm_stats: dict[str, Any] | None = None

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any], data_dir, **kwargs) -> DemoDataModule:
        """From a ``conf/data/*.yaml`` node (plain mapping); ``kwargs`` (codes_file, targets_file,
        paraphrases, load_images, ...) override it."""
        keys = ("chunk", "frame_gap", "batch_size", "num_workers", "key_map", "cameras", "tasks",
                "seed", "train_fraction", "format", "feature_map")
        args = {k: cfg[k] for k in keys if k in cfg}
        return cls(data_dir, **{**args, **kwargs})

    # -- Lightning hooks ---------------------------------------------------------------------
    def setup(self, stage: str | None = None) -> None:
        if self.demo_set is not None:  # loaded once; Lightning calls setup per stage
            return
        ds = load_demos(self.data_dir, self.key_map, tasks=self.task_filter, load_images=self.load_images,
                        train_fraction=self.train_fraction, split_seed=self.seed, format=self.format,
                        feature_map=self.feature_map)
        unknown = sorted(set(self.paraphrases) - set(ds.tasks))
        if unknown:
            raise ValueError(f"paraphrases given for unknown task(s) {unknown}; tasks: {ds.tasks}")
        codes = (load_codes(self.codes_file, self.expect_tokens, self.expect_codebook)
                 if self.codes_file is not None else None)
        targets = load_targets(self.targets_file) if self.targets_file is not None else None
        common = dict(chunk=self.chunk, frame_gap=self.frame_gap, action_dim=ds.action_dim, codes=codes,
                      targets=targets, seed=self.seed)
        self.train_dataset = ChunkDataset(ds.splits["train"], ds.instructions,
                                          paraphrases=[self.paraphrases.get(t, []) for t in ds.tasks], **common)
        self.val_dataset = ChunkDataset(ds.splits["valid"], ds.instructions, **common)  # no augmentation
        # the stats cache lives next to HDF5 files; a LeRobot dataset's root is never written to
        self.norm_stats = norm_stats(ds, self.key_map, cache=self.cache_stats and self.format == "hdf5")
        self.demo_set = ds

    def _loader(self, dataset: ChunkDataset, shuffle: bool) -> DataLoader:
        return DataLoader(dataset, batch_size=self.batch_size,
                          sampler=SeededSampler(len(dataset), self.seed, shuffle),
                          num_workers=self.num_workers, persistent_workers=self.num_workers > 0,
                          generator=torch.Generator().manual_seed(self.seed))

    def train_dataloader(self) -> DataLoader:
        """A ``ResumableLoader``: a resumed fit continues the epoch where its checkpoint left it."""
        self._require_setup()
        return ResumableLoader(self.train_dataset, batch_size=self.batch_size, seed=self.seed,
                               sampler=SeededSampler(len(self.train_dataset), self.seed, shuffle=True),
                               num_workers=self.num_workers, generator=torch.Generator().manual_seed(self.seed))

    def val_dataloader(self) -> DataLoader:
        self._require_setup()
        return self._loader(self.val_dataset, shuffle=False)

    # -- what the stages read ----------------------------------------------------------------
    def _require_setup(self) -> DemoSet:
        if self.demo_set is None:
            raise RuntimeError("DemoDataModule: call setup() first")
        return self.demo_set

    @property
    def tasks(self) -> list[str]:
        return list(self._require_setup().tasks)

    @property
    def instructions(self) -> list[str]:
        return list(self._require_setup().instructions)

    @property
    def action_dim(self) -> int:
        return self._require_setup().action_dim

    @property
    def task_action_dims(self) -> list[int]:
        return list(self._require_setup().task_action_dims)

    @property
    def proprio_dim(self) -> int:
        return self._require_setup().proprio_dim

    def actions_view(self, split: str = "train") -> dict[str, np.ndarray]:
        """Image-free arrays of a split ('train' or 'valid'): actions (S, k, d), action_mask (S, k),
        action_dim_mask (S, d), demo (S,), t (S,), task_id (S,). Build the module with
        ``load_images=False`` to skip frames."""
        self._require_setup()
        datasets = {"train": self.train_dataset, "valid": self.val_dataset}
        if split not in datasets:
            raise ValueError(f"actions_view: unknown split {split!r}; valid: {list(datasets)}")
        return datasets[split].actions_view()
