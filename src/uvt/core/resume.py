"""Exact resume of a Lightning fit: the RNG streams and the loader position travel in the checkpoint.

Used by every stage that trains (LAM, MVAE, policy). ``TrainingStreams`` is a Lightning callback
(its ``state_dict`` goes into every checkpoint Lightning writes). It keeps two things:

* **the RNG streams** of the training steps: python's ``random``, NumPy's global generator, torch's
  CPU generator and, when CUDA is in use, every CUDA device's generator. They are captured at the
  end of each training batch and put back at the start of the next one, so what runs between two
  batches (validation, rollout evaluation, checkpointing, the next epoch's loader) never moves them.
  A run restored from a checkpoint therefore starts its first batch with exactly the streams the
  uninterrupted run had at that batch, although it does not redo the validation of the
  checkpoint's step.
* **how many batches of the current epoch are done**, handed to each training loader that has a
  ``batches_done`` attribute (``uvt.data.resumable.ResumableLoader``, a Lightning ``_Stateful``
  loader that continues its epoch from there).

``AtomicCheckpointIO`` makes every checkpoint write a rename, so a kill while ``last.ckpt`` is being
(re)written leaves the previous one intact. Each resume is appended to the job's list of resumes
(``uvt.core.runfiles.record_resume``) that ``metrics.json`` and ``status.json`` report.
"""

from __future__ import annotations

import logging
import os
import random
from typing import Any

import lightning as L
import numpy as np
import torch
from lightning.fabric.plugins import TorchCheckpointIO

from uvt.core.fileio import atomic_path
from uvt.core.runfiles import record_resume

log = logging.getLogger(__name__)


def rng_state() -> dict[str, Any]:
    """Every global RNG stream a training step can draw from (CUDA: one state per device)."""
    kind, keys, pos, has_gauss, gauss = np.random.get_state()
    # plain values and tensors only, so a checkpoint still loads with torch.load(weights_only=True)
    state = {"python": random.getstate(), "torch": torch.get_rng_state(),
             "numpy": {"kind": kind, "keys": torch.from_numpy(keys.astype(np.int64)), "pos": int(pos),
                       "has_gauss": int(has_gauss), "gauss": float(gauss)}}
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        state["torch_cuda"] = torch.cuda.get_rng_state_all()
    return state


def set_rng_state(state: dict[str, Any]) -> None:
    """Put back what ``rng_state`` captured."""
    random.setstate(_as_python_state(state["python"]))
    n = state["numpy"]
    np.random.set_state((n["kind"], np.asarray(n["keys"], dtype=np.int64).astype(np.uint32), n["pos"],
                         n["has_gauss"], n["gauss"]))
    torch.set_rng_state(torch.as_tensor(state["torch"], dtype=torch.uint8))
    cuda = state.get("torch_cuda")
    if cuda is not None:
        if not torch.cuda.is_available() or torch.cuda.device_count() < len(cuda):
            raise RuntimeError(f"the checkpoint holds the RNG states of {len(cuda)} CUDA device(s), but "
                               f"{torch.cuda.device_count() if torch.cuda.is_available() else 0} are visible: "
                               "resume on the same devices for an exact continuation")
        torch.cuda.set_rng_state_all(cuda)


def _as_python_state(s) -> tuple:
    # a checkpoint loaded back may turn the inner tuple into a list
    version, internal, gauss = s
    return version, tuple(internal), gauss


class TrainingStreams(L.Callback):
    """The RNG streams and the epoch position of a fit, in its checkpoints (see the module doc).
    Put it first in the callback list: its end-of-batch capture must precede the other callbacks."""

    def __init__(self, record_to: tuple[str | os.PathLike, str] | None = None) -> None:
        """``record_to=(run_dir, stage)``: a resume is appended to ``<run_dir>/resumes.json`` as soon as
        the checkpoint is loaded (so a job killed again still reports it)."""
        self._between: dict[str, Any] | None = None   # the streams captured at the last batch end
        self.resumed_from: int | None = None          # the global step of the checkpoint this fit resumed
        self.record_to = record_to

    @property
    def state_key(self) -> str:
        return "TrainingStreams"

    def on_train_batch_start(self, trainer, pl_module, batch, batch_idx) -> None:
        if self._between is not None:
            set_rng_state(self._between)
            self._between = None

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        self._between = rng_state()
        for loader in _train_loaders(trainer):
            loader.batches_done = int(batch_idx) + 1

    def state_dict(self) -> dict[str, Any]:
        return {"rng": self._between if self._between is not None else rng_state()}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        # applied at the first batch, after everything the fit's start draws
        self._between = state_dict["rng"]

    def on_load_checkpoint(self, trainer, pl_module, checkpoint: dict[str, Any]) -> None:
        self.resumed_from = int(checkpoint.get("global_step", 0))
        if self.record_to is not None and trainer.is_global_zero:
            record_resume(self.record_to[0], self.record_to[1], self.resumed_from)
        log.info("resumed at step %d: RNG streams and the loader position restored", self.resumed_from)


def _train_loaders(trainer) -> list:
    loaders = trainer.train_dataloader
    if loaders is None:
        return []
    flat = loaders if isinstance(loaders, (list, tuple)) else [loaders]
    return [dl for dl in flat if hasattr(dl, "batches_done")]


class AtomicCheckpointIO(TorchCheckpointIO):
    """Lightning's torch checkpoint IO, writing a sibling file and renaming it over the target."""

    def save_checkpoint(self, checkpoint: dict[str, Any], path, storage_options: Any | None = None) -> None:
        with atomic_path(path) as tmp:
            super().save_checkpoint(checkpoint, tmp, storage_options)


def with_atomic_checkpoints(trainer_kwargs: dict[str, Any]) -> dict[str, Any]:
    """``trainer_kwargs`` with ``AtomicCheckpointIO`` among its plugins, unless they name a checkpoint
    IO already or the strategy shards its checkpoints (FSDP writes them itself)."""
    from lightning.fabric.plugins import CheckpointIO
    from lightning.pytorch.strategies import FSDPStrategy

    kw = dict(trainer_kwargs)
    plugins = kw.get("plugins") or []
    plugins = list(plugins) if isinstance(plugins, (list, tuple)) else [plugins]
    strategy = kw.get("strategy")
    fsdp = isinstance(strategy, FSDPStrategy) or (isinstance(strategy, str) and strategy.startswith("fsdp"))
    if not fsdp and not any(isinstance(p, CheckpointIO) for p in plugins):
        kw["plugins"] = [*plugins, AtomicCheckpointIO()]
    return kw
