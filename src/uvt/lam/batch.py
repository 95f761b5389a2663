"""Reading LAM inputs out of a DataModule batch (keys in docs/architecture.md), with clear errors."""

from __future__ import annotations

from dataclasses import dataclass

import torch

REQUIRED_KEYS = ("images", "future_images", "future_valid")


@dataclass
class LAMInputs:
    v_t: torch.Tensor          # (B, 3, H, W) the chosen camera at t
    v_tk: torch.Tensor         # (B, 3, H, W) the same camera at t+k (clamped to the last frame)
    valid: torch.Tensor        # (B,) bool: t+k inside the episode
    instruction: list[str] | None


def lam_inputs(batch: dict, view_index: int) -> LAMInputs:
    missing = [k for k in REQUIRED_KEYS if k not in batch]
    if missing:
        raise KeyError(f"LAM batch is missing keys {missing}; it has {sorted(batch)} "
                       "(expected the DataModule's batch with images/future_images (B, V, 3, H, W), future_valid (B,))")
    images, future = batch["images"], batch["future_images"]
    for name, x in (("images", images), ("future_images", future)):
        if not isinstance(x, torch.Tensor) or x.ndim != 5 or x.shape[2] != 3:
            shape = tuple(x.shape) if isinstance(x, torch.Tensor) else type(x).__name__
            raise ValueError(f"batch[{name!r}]: expected (B, V, 3, H, W) [agentview, eye_in_hand], got {shape}")
    if images.shape != future.shape:
        raise ValueError(f"batch['images'] {tuple(images.shape)} and batch['future_images'] "
                         f"{tuple(future.shape)} must have the same shape")
    if not 0 <= view_index < images.shape[1]:
        raise ValueError(f"view_index={view_index} but the batch has {images.shape[1]} views (0 = agentview)")
    valid = batch["future_valid"]
    if not isinstance(valid, torch.Tensor) or valid.shape != (images.shape[0],):
        raise ValueError(f"batch['future_valid']: expected bool ({images.shape[0]},), got "
                         f"{tuple(valid.shape) if isinstance(valid, torch.Tensor) else type(valid).__name__}")
    instruction = batch.get("instruction")
    return LAMInputs(images[:, view_index], future[:, view_index], valid.bool(),
                     list(instruction) if instruction is not None else None)
