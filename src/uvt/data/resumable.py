"""Training loaders that continue an epoch where a checkpoint left it (docs/logging.md#resume).

``ResumableLoader`` is a ``DataLoader`` with Lightning's stateful-loader interface (``state_dict`` /
``load_state_dict``): Lightning stores its state in every checkpoint and hands it back, before it
creates the first iterator, when a fit resumes. The state is the sampler's (which epoch's order,
or the generator state that draws it) and the number of batches of that epoch already trained on,
which ``uvt.core.resume.TrainingStreams`` sets at each batch end (the loader itself cannot count
them: Lightning fetches a batch ahead). Its workers are seeded from (seed, epoch, rank, worker id),
not from when the loader or its iterator was made.

Two resumable samplers: ``SeededSampler`` (the demos: one permutation per (seed, epoch), yielding
``(index, epoch)``) and ``ShuffledBatches`` (the MVAE's index batches, drawn from one torch
generator exactly as ``BatchSampler(RandomSampler(generator=...))`` draws them).
"""

from __future__ import annotations

import logging
import math
import random
from collections.abc import Iterator
from typing import Any

import numpy as np
import torch
from torch.utils.data import DataLoader, Sampler

log = logging.getLogger(__name__)


class SeededSampler(Sampler):
    """Yields ``(index, epoch)``: a permutation drawn from (seed, epoch) when shuffling, else 0..n-1.
    Lightning calls ``set_epoch`` before each epoch; used on its own, each ``iter`` moves to the next
    epoch. Either way the same seed gives the same batches. Resumable: the state is the epoch of the
    iteration in progress, and ``load_state_dict`` can leave out that epoch's first samples."""

    def __init__(self, n: int, seed: int, shuffle: bool):
        self.n, self.seed, self.shuffle, self.epoch = n, seed, shuffle, 0
        self._current = 0     # the epoch of the iteration in progress (what a checkpoint records)
        self._skip = 0        # samples the next iteration leaves out (a resumed epoch's done part)

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def __len__(self) -> int:
        return self.n

    def __iter__(self) -> Iterator[tuple[int, int]]:
        epoch = self.epoch
        self.epoch += 1
        self._current = epoch
        skip, self._skip = self._skip, 0
        order = np.random.default_rng((self.seed, epoch)).permutation(self.n) if self.shuffle else np.arange(self.n)
        return iter([(int(i), epoch) for i in order[skip:]])

    def state_dict(self) -> dict[str, Any]:
        return {"epoch": int(self._current)}

    def load_state_dict(self, state: dict[str, Any], skip: int = 0) -> None:
        """Make the next iteration the epoch ``state`` records, less its first ``skip`` samples (a
        checkpoint of the epoch's last batch: the next epoch, whole)."""
        epoch = int(state["epoch"])
        if skip >= self.n:
            epoch, skip = epoch + 1, 0
        self.epoch = self._current = epoch
        self._skip = int(skip)


class ShuffledBatches(Sampler):
    """Batches of indices of a fresh permutation per epoch, from one seeded torch generator: the same
    draws, in the same order, as ``BatchSampler(RandomSampler(range(n), generator=g), batch_size,
    drop_last)`` (which also draws a second, empty tail permutation per epoch), but resumable: the
    state is the generator's at the start of the epoch in progress."""

    def __init__(self, n: int, batch_size: int, drop_last: bool, seed: int):
        if n < 1 or batch_size < 1:
            raise ValueError(f"ShuffledBatches: n={n} and batch_size={batch_size} must be >= 1")
        self.n, self.batch_size, self.drop_last = n, batch_size, drop_last
        self.generator = torch.Generator().manual_seed(int(seed))
        self.epoch = 0
        self._start = self.generator.get_state()
        self._skip = 0

    def __len__(self) -> int:
        return self.n // self.batch_size if self.drop_last else math.ceil(self.n / self.batch_size)

    def _draw(self) -> list[int]:
        perm = torch.randperm(self.n, generator=self.generator).tolist()
        torch.randperm(self.n, generator=self.generator)   # RandomSampler's empty tail draw: same stream
        return perm

    def __iter__(self) -> Iterator[list[int]]:
        self._start = self.generator.get_state()
        self.epoch += 1
        perm = self._draw()
        batches = [perm[i:i + self.batch_size] for i in range(0, self.n, self.batch_size)]
        if self.drop_last and len(batches[-1]) < self.batch_size:
            batches.pop()
        skip, self._skip = self._skip, 0
        return iter(batches[skip:])

    def state_dict(self) -> dict[str, Any]:
        return {"generator": self._start.clone(), "epoch": int(self.epoch - 1 if self.epoch else 0)}

    def load_state_dict(self, state: dict[str, Any], skip: int = 0) -> None:
        self.generator.set_state(torch.as_tensor(state["generator"], dtype=torch.uint8))
        self.epoch = int(state["epoch"])
        if skip >= len(self):        # the epoch's last batch was done: the next epoch, whole
            self._draw()
            self.epoch, skip = self.epoch + 1, 0
        self._start = self.generator.get_state()
        self._skip = int(skip)


class WorkerSeeder:
    """``worker_init_fn``: seeds python, NumPy and torch in each worker from (seed, epoch, rank,
    worker id), set by the loader when it starts its workers."""

    def __init__(self, seed: int):
        self.seed, self.epoch, self.rank = int(seed), 0, 0

    def __call__(self, worker_id: int) -> None:
        ss = np.random.SeedSequence([self.seed, self.epoch, self.rank, int(worker_id)])
        s64 = int(ss.generate_state(1, dtype=np.uint64)[0])
        random.seed(s64)
        np.random.seed(ss.generate_state(4))
        torch.manual_seed(s64)


class ResumableLoader(DataLoader):
    """A training ``DataLoader`` over a ``SeededSampler`` or ``ShuffledBatches`` that Lightning can
    save and restore mid-epoch (see the module doc). Non-persistent workers: each epoch's are seeded
    for that epoch."""

    def __init__(self, dataset, *, sampler, seed: int, batch_size: int | None = 1, num_workers: int = 0, **kw):
        # Another sampler arrives when Lightning re-creates the loader around its distributed sampler
        # (DDP): that one has no position, so the loader then has no state (docs/logging.md#resume).
        kw.setdefault("worker_init_fn", WorkerSeeder(seed))
        super().__init__(dataset, batch_size=batch_size, sampler=sampler, num_workers=num_workers,
                         persistent_workers=False, **kw)
        self.batches_done = 0      # batches of the current epoch trained on (uvt.core.resume.TrainingStreams)

    def __iter__(self):
        seeder = self.worker_init_fn
        if isinstance(seeder, WorkerSeeder):
            seeder.epoch = int(getattr(self.sampler, "epoch", 0))
            seeder.rank = torch.distributed.get_rank() if torch.distributed.is_available() \
                and torch.distributed.is_initialized() else 0
        return super().__iter__()

    @property
    def resumable(self) -> bool:
        return isinstance(self.sampler, (SeededSampler, ShuffledBatches))

    def state_dict(self) -> dict[str, Any]:
        if not self.resumable:
            return {}
        return {"sampler": self.sampler.state_dict(), "batches_done": int(self.batches_done)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if not self.resumable:
            log.warning("the training loader's sampler (%s) has no position to restore: the resumed "
                        "epoch starts its order again", type(self.sampler).__name__)
            return
        if not state:
            return
        done = int(state["batches_done"])
        self.sampler.load_state_dict(state["sampler"], skip=done * (self.batch_size or 1))
        self.batches_done = done
