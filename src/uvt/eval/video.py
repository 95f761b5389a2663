"""Episode videos: H.264 mp4 files (imageio-ffmpeg), and their upload to wandb when the run logs there."""

from __future__ import annotations

import logging
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)
FPS = 20   # robosuite control frequency used by make_env: the video plays in real time


def write_video(frames: np.ndarray, path: str | Path, fps: int = FPS) -> Path:
    """Write RGB uint8 frames (T, H, W, 3) to an H.264 mp4 (yuv420p, so browsers and wandb play it),
    through imageio-ffmpeg's bundled ffmpeg. Odd sizes are padded by one pixel (4:2:0 needs even ones).
    Written beside ``path`` and renamed, so a killed run leaves no half video."""
    import imageio_ffmpeg

    from uvt.core.fileio import atomic_path

    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8 or len(frames) == 0:
        raise ValueError(f"frames must be uint8 (T, H, W, 3) with T >= 1, got {frames.dtype} {frames.shape}")
    h, w = frames.shape[1:3]
    if h % 2 or w % 2:
        frames = np.pad(frames, ((0, 0), (0, h % 2), (0, w % 2), (0, 0)), mode="edge")
        h, w = frames.shape[1:3]
    path = Path(path)
    with atomic_path(path) as tmp:
        writer = imageio_ffmpeg.write_frames(str(tmp), (w, h), fps=float(fps), codec="libx264", pix_fmt_out="yuv420p",
                                             macro_block_size=1, output_params=["-f", "mp4"], ffmpeg_log_level="error")
        writer.send(None)   # start the encoder
        try:
            for f in frames:
                writer.send(np.ascontiguousarray(f))
        finally:
            writer.close()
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
