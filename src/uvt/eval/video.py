"""Episode videos: mp4 files written with OpenCV, and their upload to wandb when the run logs there."""

from __future__ import annotations

import logging
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)
FPS = 20   # robosuite control frequency used by make_env: the video plays in real time


def write_video(frames: np.ndarray, path: str | Path, fps: int = FPS) -> Path:
    """Write RGB uint8 frames (T, H, W, 3) to an mp4 (codec mp4v)."""
    import cv2

    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8 or len(frames) == 0:
        raise ValueError(f"frames must be uint8 (T, H, W, 3) with T >= 1, got {frames.dtype} {frames.shape}")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    h, w = frames.shape[1:3]
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"mp4v"), float(fps), (w, h))
    if not writer.isOpened():
        raise RuntimeError(f"OpenCV could not open a mp4v writer for {path}")
    try:
        for f in frames:
            writer.write(cv2.cvtColor(f, cv2.COLOR_RGB2BGR))
    finally:
        writer.release()
    return path


def _wandb_run(logger):
    """The wandb run behind a Lightning logger, duck-typed: its ``experiment`` has ``log`` (a
    TensorBoard SummaryWriter or CSV experiment does not)."""
    exp = getattr(logger, "experiment", None)
    return exp if exp is not None and callable(getattr(exp, "log", None)) else None


def log_videos(loggers: Iterable, videos: Mapping[str, str | Path], step: int, prefix: str = "eval/video") -> int:
    """Upload ``{name: mp4 path}`` to every wandb-like logger as ``<prefix>/<name>`` at ``step``.
    Returns the number of loggers that took them (0 when none is wandb or wandb is missing)."""
    if not videos:
        return 0
    runs = [r for r in (_wandb_run(lg) for lg in loggers) if r is not None]
    if not runs:
        return 0
    try:
        import wandb
    except ImportError:
        log.warning("a logger looks like wandb but wandb is not importable; videos not uploaded")
        return 0
    payload = {f"{prefix}/{name}": wandb.Video(str(path), format="mp4") for name, path in videos.items()}
    payload["trainer/global_step"] = int(step)
    for run in runs:
        run.log(payload)
    return len(runs)
