"""Image augmentation of training batches (``policy.augment``), on the device tensors.

* ``shift: s`` — random shift (DrQ; diffusion policy's and robomimic's crop randomiser): each image is
  padded by ``s`` pixels with its edge pixels and cropped back to H x W at a random offset, i.e.
  translated by up to ``s`` pixels in each direction. Done by clamped indexing, so frames stay uint8.
* ``crop: f`` — random crop: a window of ``f`` x the side at a random position, resized back to H x W
  (a random zoom of up to 1/f). Applied before the shift when both are given.

Every image of the batch (each sample and each camera) draws its own offsets from torch's global RNG on
the images' device, which ``uvt.core.resume.TrainingStreams`` saves and restores, so an exact resume
still holds. Only training batches are augmented (``VLAModule.training_step``): validation, rollouts
and serving see the frames as they are.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor

KEYS = ("shift", "crop")


def check_augment(augment: Mapping[str, Any] | None, image_hw: tuple[int, int]) -> dict | None:
    """The validated ``policy.augment`` mapping (None or empty: off)."""
    if augment is None:
        return None
    if not isinstance(augment, Mapping):
        raise ValueError(f"policy.augment must be null or a mapping with keys {list(KEYS)}, e.g. {{shift: 4}}; "
                         f"got {augment!r}")
    unknown = sorted(set(augment) - set(KEYS))
    if unknown:
        raise ValueError(f"policy.augment: unknown key(s) {unknown}; valid: {list(KEYS)}")
    out: dict[str, Any] = {}
    shift = augment.get("shift")
    if shift is not None:
        if isinstance(shift, bool) or not isinstance(shift, int) or shift < 0 or 2 * shift >= min(image_hw):
            raise ValueError(f"policy.augment.shift={shift!r}: an integer number of pixels, 0 <= shift < "
                             f"{(min(image_hw) + 1) // 2} for {image_hw[0]}x{image_hw[1]} frames (DrQ uses 4 at 84 px)")
        if shift:
            out["shift"] = int(shift)
    crop = augment.get("crop")
    if crop is not None:
        if isinstance(crop, bool) or not isinstance(crop, (int, float)) or not 0 < float(crop) <= 1:
            raise ValueError(f"policy.augment.crop={crop!r}: the crop's side as a fraction of the frame's, "
                             f"in (0, 1] (e.g. 0.9)")
        if float(crop) < 1:
            out["crop"] = float(crop)
    return out or None


def _offsets(n: int, high: int, device) -> Tensor:
    return torch.randint(0, high + 1, (n,), device=device)


def random_crop(x: Tensor, frac: float) -> Tensor:
    """(N, C, H, W) -> (N, C, H, W): a random window of ``frac`` x each side, resized back (bilinear)."""
    n, _, h, w = x.shape
    ch, cw = max(1, round(h * frac)), max(1, round(w * frac))
    oy, ox = _offsets(n, h - ch, x.device), _offsets(n, w - cw, x.device)
    rows = oy[:, None] + torch.arange(ch, device=x.device)
    cols = ox[:, None] + torch.arange(cw, device=x.device)
    win = x[torch.arange(n, device=x.device)[:, None, None], :, rows[:, :, None], cols[:, None, :]]   # (N, ch, cw, C)
    win = win.permute(0, 3, 1, 2).float()
    out = F.interpolate(win, size=(h, w), mode="bilinear", align_corners=False)
    return out.round_().clamp_(0, 255).to(x.dtype) if x.dtype == torch.uint8 else out.to(x.dtype)


def random_shift(x: Tensor, pad: int) -> Tensor:
    """(N, C, H, W) -> (N, C, H, W): edge-padded by ``pad`` and cropped back at a random offset."""
    n, _, h, w = x.shape
    oy, ox = _offsets(n, 2 * pad, x.device), _offsets(n, 2 * pad, x.device)
    rows = (oy[:, None] - pad + torch.arange(h, device=x.device)).clamp_(0, h - 1)
    cols = (ox[:, None] - pad + torch.arange(w, device=x.device)).clamp_(0, w - 1)
    out = x[torch.arange(n, device=x.device)[:, None, None], :, rows[:, :, None], cols[:, None, :]]   # (N, H, W, C)
    return out.permute(0, 3, 1, 2).contiguous()


def augment_images(images: Tensor, augment: Mapping[str, Any] | None) -> Tensor:
    """images (B, V, C, H, W) -> the same shape and dtype, augmented per image (``check_augment``'s mapping)."""
    if not augment:
        return images
    b, v = images.shape[:2]
    x = images.flatten(0, 1)
    if augment.get("crop"):
        x = random_crop(x, float(augment["crop"]))
    if augment.get("shift"):
        x = random_shift(x, int(augment["shift"]))
    return x.reshape(b, v, *x.shape[1:])
