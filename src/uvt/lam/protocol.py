"""The latent-action-model protocol every LAM in uvt follows, and the input checks it relies on.

Any object with these members can feed the codes stage (ours, or a wrapper around UniVLA's / Villa-X's
released model):

    lam.num_tokens: int        # N, tokens per code z_t
    lam.codebook_size: int     # K, categories per token
    lam.encode(v_t, v_tk) -> (indices int64 (B, N), quantized float (B, N, C))
    lam.decode(v_t, indices) -> predicted future (pixels or features), for diagnostics

Frames are (B, 3, H, W), uint8 in [0, 255] or float in [0, 1]; ``v_tk`` is the frame ``frame_gap``
steps after ``v_t`` (convention: frames t and t+k, k = the action chunk length by default).
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
import torch


@runtime_checkable
class LatentActionModel(Protocol):
    num_tokens: int
    codebook_size: int

    def encode(self, v_t: torch.Tensor, v_tk: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]: ...

    def decode(self, v_t: torch.Tensor, indices: torch.Tensor) -> torch.Tensor: ...


def check_frames(x: torch.Tensor, image_size: int, name: str = "frames") -> None:
    """Raise ValueError unless ``x`` is (B, 3, image_size, image_size), uint8 or float in [0, 1]."""
    if not isinstance(x, torch.Tensor):
        raise ValueError(f"{name}: expected a torch.Tensor (B, 3, {image_size}, {image_size}), got {type(x).__name__}")
    if x.ndim != 4 or x.shape[1] != 3 or x.shape[2] != image_size or x.shape[3] != image_size:
        raise ValueError(f"{name}: expected shape (B, 3, {image_size}, {image_size}) channels-first, "
                         f"got {tuple(x.shape)}")
    if x.shape[0] == 0:
        raise ValueError(f"{name}: empty batch")
    if x.dtype == torch.uint8:
        return
    if not x.is_floating_point():
        raise ValueError(f"{name}: dtype must be uint8 [0, 255] or float [0, 1], got {x.dtype}")
    lo, hi = float(x.min()), float(x.max())
    if not (np.isfinite(lo) and np.isfinite(hi)) or lo < -1e-3 or hi > 1.0 + 1e-3:
        raise ValueError(f"{name}: float frames must lie in [0, 1], got range [{lo:.3g}, {hi:.3g}] "
                         "(pass uint8 frames as uint8, not as float 0-255)")


def frames_to_unit(x: torch.Tensor) -> torch.Tensor:
    """uint8 [0, 255] or float [0, 1] -> float32 in [-1, 1] (on x's device)."""
    x = x.float() / 255.0 if x.dtype == torch.uint8 else x.float()
    return x * 2.0 - 1.0


def check_indices(indices: torch.Tensor | np.ndarray, num_tokens: int, codebook_size: int,
                  name: str = "indices") -> None:
    """Raise ValueError unless ``indices`` is an integer (B, num_tokens) array with values in [0, K)."""
    arr = indices.detach().cpu().numpy() if isinstance(indices, torch.Tensor) else np.asarray(indices)
    if arr.ndim != 2 or arr.shape[1] != num_tokens:
        raise ValueError(f"{name}: expected shape (B, {num_tokens}) (num_tokens N={num_tokens}), got {arr.shape}")
    if not np.issubdtype(arr.dtype, np.integer):
        raise ValueError(f"{name}: expected an integer dtype, got {arr.dtype}")
    if arr.size and (arr.min() < 0 or arr.max() >= codebook_size):
        raise ValueError(f"{name}: code indices must lie in [0, {codebook_size}) (codebook_size K={codebook_size}), "
                         f"got range [{arr.min()}, {arr.max()}]")


def check_codes_match(codes: dict, num_tokens: int, codebook_size: int, source: str = "codes") -> None:
    """Check a loaded codes artifact (dict with 'codes', 'valid', 'num_tokens', 'codebook_size') against
    the N and K a consumer (LAM config, MVAE code encoder) expects. Only rows with valid=True are
    range-checked: invalid rows are meaningless by contract."""
    for key in ("codes", "valid", "num_tokens", "codebook_size"):
        if key not in codes:
            raise ValueError(f"{source}: missing key {key!r} (have {sorted(codes)})")
    n, k = int(codes["num_tokens"]), int(codes["codebook_size"])
    if n != num_tokens or k != codebook_size:
        raise ValueError(f"{source}: codes have N={n} tokens x K={k} categories but the LAM config expects "
                         f"N={num_tokens}, K={codebook_size}")
    arr, valid = np.asarray(codes["codes"]), np.asarray(codes["valid"]).astype(bool)
    if valid.shape != (arr.shape[0],):
        raise ValueError(f"{source}: 'valid' has shape {valid.shape}, expected ({arr.shape[0]},)")
    check_indices(arr[valid] if arr.ndim == 2 else arr, num_tokens, codebook_size, name=f"{source}['codes']")
