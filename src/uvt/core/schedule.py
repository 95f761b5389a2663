"""The one learning-rate schedule of the LAM, the MVAE and the policy: linear warm-up, then cosine decay."""

from __future__ import annotations

import math
from collections.abc import Callable


def warmup_cosine(warmup: int, total: int, min_ratio: float) -> Callable[[int], float]:
    """The multiplier on the peak lr at optimiser step ``s`` (0-based), for ``LambdaLR``: ``(s + 1) / warmup``
    for ``s < warmup``, then a cosine from 1 down to ``min_ratio`` at step ``total``, flat after it.
    ``warmup=0`` is the plain cosine over ``total`` steps."""
    warmup, total, min_ratio = int(warmup), int(total), float(min_ratio)
    if warmup < 0:
        raise ValueError(f"warmup_steps must be >= 0, got {warmup}")

    def fn(step: int) -> float:
        if step < warmup:
            return (step + 1) / warmup
        frac = min(1.0, (step - warmup) / max(1, total - warmup))
        return min_ratio + (1.0 - min_ratio) * 0.5 * (1.0 + math.cos(math.pi * frac))
    return fn
