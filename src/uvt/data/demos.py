"""Demonstrations in memory, whatever file format they came from (``uvt.data.dataset`` reads HDF5
files, ``uvt.data.lerobot`` LeRobot datasets): one ``Demo`` per episode, a ``DemoSet`` per task set."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

SPLITS = ("train", "valid")


@dataclass
class Demo:
    """One demonstration in memory."""
    key: str                         # "<Task>/demo_<i>"
    task_id: int
    actions: np.ndarray              # (T, d) float32
    proprio: np.ndarray              # (T, P) float32
    images: np.ndarray | None        # (T, V, 3, H, W) uint8, None when images are not loaded

    @property
    def length(self) -> int:
        return int(self.actions.shape[0])

    @property
    def action_dim(self) -> int:
        return int(self.actions.shape[1])


@dataclass
class DemoSet:
    """All demos of a set of task files, split into train/valid."""
    files: list[Path]
    tasks: list[str]                 # task_id -> task name
    instructions: list[str]          # task_id -> instruction
    splits: dict[str, list[Demo]] = field(default_factory=dict)
    action_dim: int = 0              # the largest of the files' action dims (smaller ones are padded)
    task_action_dims: list[int] = field(default_factory=list)   # task_id -> its own action dim
    proprio_dim: int = 0

    def demos(self, split: str | None = None) -> list[Demo]:
        if split is None:
            return [d for s in SPLITS for d in self.splits[s]]
        if split not in self.splits:
            raise ValueError(f"unknown split {split!r}; valid: {list(SPLITS)}")
        return self.splits[split]
