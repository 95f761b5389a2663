"""Paired (action chunk, LAM code) samples keyed by (demo, t): validation, joins, synthetic data, loaders."""

from __future__ import annotations

from dataclasses import dataclass

import lightning as L
import numpy as np
import torch
from torch.utils.data import BatchSampler, DataLoader, Dataset, SequentialSampler

from uvt.data.resumable import ResumableLoader, ShuffledBatches


class PairedDataError(ValueError):
    """Bad MVAE input; the message names the source, the key and the expected shape."""


@dataclass
class PairedChunks:
    actions: np.ndarray      # (S, k, d) float32, robot units
    codes: np.ndarray        # (S, N) int64; rows with code_valid False are ignored
    code_valid: np.ndarray   # (S,) bool
    demo: np.ndarray         # (S,) str, "<Task>/demo_<i>"
    t: np.ndarray            # (S,) int64
    num_tokens: int
    codebook_size: int
    source: str = "<arrays>"

    def __post_init__(self):
        self.validate()

    def __len__(self) -> int:
        return int(self.actions.shape[0])

    def validate(self, chunk: int | None = None, action_dim: int | None = None) -> None:
        src = self.source
        a = self.actions
        if a.ndim != 3:
            raise PairedDataError(f"{src}: key 'actions' must have shape (S, chunk, action_dim), got {a.shape}")
        if chunk is not None and a.shape[1] != chunk or action_dim is not None and a.shape[2] != action_dim:
            raise PairedDataError(f"{src}: key 'actions' has chunk shape {a.shape[1:]}, expected "
                                  f"({chunk}, {action_dim}) from the MVAE config")
        bad = ~np.isfinite(a)
        if bad.any():
            i = int(np.argwhere(bad.reshape(len(a), -1).any(1))[0, 0])
            raise PairedDataError(f"{src}: key 'actions' contains NaN/inf (first at sample {i}: "
                                  f"demo={self.demo[i]!r}, t={int(self.t[i])})")
        n = len(a)
        for key in ("codes", "code_valid", "demo", "t"):
            arr = getattr(self, key)
            if arr.shape[0] != n:
                raise PairedDataError(f"{src}: key {key!r} has {arr.shape[0]} rows but 'actions' has {n}")
        if self.codes.ndim != 2 or self.codes.shape[1] != self.num_tokens:
            raise PairedDataError(f"{src}: key 'codes' must have shape (S, {self.num_tokens}), got {self.codes.shape}")
        if not np.issubdtype(self.codes.dtype, np.integer):
            raise PairedDataError(f"{src}: key 'codes' must be integer indices, got dtype {self.codes.dtype}")
        v = self.codes[self.code_valid]
        if v.size and (v.min() < 0 or v.max() >= self.codebook_size):
            raise PairedDataError(f"{src}: key 'codes' has indices in [{v.min()}, {v.max()}], expected "
                                  f"[0, {self.codebook_size}) (codebook_size={self.codebook_size})")
        if not self.code_valid.any():
            raise PairedDataError(f"{src}: no sample has a valid code ('code_valid' is all False)")

    def subset(self, idx: np.ndarray) -> PairedChunks:
        return PairedChunks(self.actions[idx], self.codes[idx], self.code_valid[idx], self.demo[idx], self.t[idx],
                            self.num_tokens, self.codebook_size, self.source)

    def split_by_demo(self, val_fraction: float, seed: int) -> tuple[PairedChunks, PairedChunks]:
        """Hold out whole demos (never neighbouring frames of one demo in both splits)."""
        demos = np.unique(self.demo)
        rng = np.random.default_rng(seed)
        n_val = max(1, int(round(len(demos) * val_fraction))) if len(demos) > 1 else 0
        val_demos = set(rng.permutation(demos)[:n_val].tolist())
        is_val = np.array([d in val_demos for d in self.demo])
        return self.subset(np.flatnonzero(~is_val)), self.subset(np.flatnonzero(is_val))


def join_codes(actions: np.ndarray, demo: np.ndarray, t: np.ndarray, codes: dict, source: str) -> PairedChunks:
    """Attach codes (arrays demo, t, codes, valid, num_tokens, codebook_size) to action chunks by (demo, t).

    A (demo, t) with no row in the codes file gets code_valid False (masked, not zero-filled).
    """
    for key in ("demo", "t", "codes", "valid", "num_tokens", "codebook_size"):
        if key not in codes:
            raise PairedDataError(f"{source}: missing key {key!r} "
                                  "(expected demo, t, codes, valid, num_tokens, codebook_size)")
    n_tok, k = int(codes["num_tokens"]), int(codes["codebook_size"])
    row = {(str(d), int(tt)): i for i, (d, tt) in enumerate(zip(codes["demo"], codes["t"]))}
    idx = np.array([row.get((str(d), int(tt)), -1) for d, tt in zip(demo, t)], dtype=np.int64)
    if (idx < 0).all():
        some = list(row)[:3]
        raise PairedDataError(f"{source}: no (demo, t) key matches the dataset (file has e.g. {some}, "
                              f"dataset has e.g. {[(str(d), int(x)) for d, x in zip(demo[:3], t[:3])]})")
    found = idx >= 0
    out_codes = np.zeros((len(idx), n_tok), dtype=np.int64)
    out_codes[found] = np.asarray(codes["codes"])[idx[found]]
    valid = found.copy()
    valid[found] = np.asarray(codes["valid"], dtype=bool)[idx[found]]
    return PairedChunks(np.asarray(actions, dtype=np.float32), out_codes, valid, np.asarray(demo), np.asarray(t),
                        n_tok, k, source)


def synthetic_pairs(num_demos: int = 64, steps: int = 60, chunk: int = 8, action_dim: int = 7,
                    num_tokens: int = 4, codebook_size: int = 16, code_noise: float = 0.05,
                    seed: int = 0) -> PairedChunks:
    """Smooth random arm trajectories (sums of sinusoids, a binary gripper) cut into chunks, with codes
    that depend on the chunk plus noise: token j bins a random projection of the chunk's motion, and
    with probability ``code_noise`` is replaced by a random index. Scales are robot-like (small deltas)."""
    rng = np.random.default_rng(seed)
    tt = np.arange(steps + chunk)[:, None]
    proj = rng.normal(size=(num_tokens, chunk * action_dim))
    all_chunks, demos, ts = [], [], []
    for i in range(num_demos):
        freq = rng.uniform(0.02, 0.12, size=(3, action_dim - 1))
        phase = rng.uniform(0, 2 * np.pi, size=(3, action_dim - 1))
        amp = rng.uniform(0.1, 0.6, size=(3, action_dim - 1))
        arm = (amp[None] * np.sin(2 * np.pi * freq[None] * tt[:, None] + phase[None])).sum(1)
        switch = rng.integers(steps // 4, 3 * steps // 4)
        grip = np.where(np.arange(steps + chunk) < switch, -1.0, 1.0)[:, None]
        traj = np.concatenate([arm, grip], axis=1).astype(np.float32)
        idx = np.minimum(np.arange(steps)[:, None] + np.arange(chunk)[None], steps - 1)  # repeat last step
        all_chunks.append(traj[idx])
        demos += [f"Synthetic/demo_{i}"] * steps
        ts.append(np.arange(steps))
    actions = np.concatenate(all_chunks).astype(np.float32)
    feats = actions.reshape(len(actions), -1) @ proj.T                    # (S, N)
    edges = np.quantile(feats, np.linspace(0, 1, codebook_size + 1)[1:-1], axis=0)  # (K-1, N)
    codes = np.stack([np.searchsorted(edges[:, j], feats[:, j]) for j in range(num_tokens)], 1).astype(np.int64)
    flip = rng.random(codes.shape) < code_noise
    codes[flip] = rng.integers(0, codebook_size, size=int(flip.sum()))
    return PairedChunks(actions, codes, np.ones(len(actions), bool), np.array(demos),
                        np.concatenate(ts).astype(np.int64), num_tokens, codebook_size, source="synthetic")


class PairedTensorDataset(Dataset):
    """Whole-batch indexing (the loader passes index lists), so a batch is a few tensor gathers
    instead of 256 per-item calls and a collate."""

    def __init__(self, pairs: PairedChunks):
        self.actions = torch.from_numpy(np.ascontiguousarray(pairs.actions, dtype=np.float32))
        self.codes = torch.from_numpy(np.ascontiguousarray(pairs.codes, dtype=np.int64))
        self.code_valid = torch.from_numpy(np.asarray(pairs.code_valid, dtype=bool))

    def __len__(self) -> int:
        return self.actions.shape[0]

    def __getitem__(self, idx):
        idx = torch.as_tensor(idx)
        return {"actions": self.actions[idx], "codes": self.codes[idx], "code_valid": self.code_valid[idx]}


def batch_loader(pairs: PairedChunks, batch_size: int, shuffle: bool, seed: int = 0,
                 drop_last: bool = False) -> DataLoader:
    """Whole-batch loader; shuffled, it is a ``ResumableLoader`` (a resumed fit continues its epoch)."""
    ds = PairedTensorDataset(pairs)
    if shuffle:
        return ResumableLoader(ds, batch_size=None, seed=seed,
                               sampler=ShuffledBatches(len(ds), batch_size, drop_last=drop_last, seed=seed))
    return DataLoader(ds, batch_size=None, sampler=BatchSampler(SequentialSampler(ds), batch_size, drop_last=drop_last))


class PairedDataModule(L.LightningDataModule):
    def __init__(self, train: PairedChunks, val: PairedChunks, batch_size: int = 256, seed: int = 0):
        super().__init__()
        self.train, self.val, self.batch_size, self.seed = train, val, batch_size, seed

    def train_dataloader(self):
        # drop_last only when there is more than one batch, so tiny datasets still train.
        return batch_loader(self.train, self.batch_size, shuffle=True, seed=self.seed,
                            drop_last=len(self.train) > self.batch_size)

    def val_dataloader(self):
        return batch_loader(self.val, self.batch_size, shuffle=False)
