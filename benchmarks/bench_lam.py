"""LAM throughput: training steps/s (the Lightning loop of uvt.lam.train) and extraction samples/s
(uvt.lam.extract_codes over a DataLoader, and bare encode) for both LAMs, measured in one run on
in-memory toy frames at the configured resolution, so data loading from HDF5 is not included.

    python benchmarks/bench_lam.py                        # 64 px, the configs' batch size, 1 thread
    python benchmarks/bench_lam.py --image-size 128 --threads 2
    python benchmarks/bench_lam.py --quality-steps 1500    # quality metrics on the toy data instead

Prints one table. "wall" rates are what this run got; "/CPU-s" rates are per CPU-second of this
process: with --threads 1 that is the rate on one core nobody else uses (the machine here is shared,
so wall rates swing with the neighbours' load; with more threads on a busy machine, OpenMP spinning
inflates CPU time and the /CPU-s rates under-estimate). "budget min" = the config's max_steps at
the wall rate; "37k extract s" = extraction of the default single_arm dataset (~37k samples) at the
wall rate.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import lightning as L
import torch
from omegaconf import OmegaConf
from torch.utils.data import DataLoader

from uvt.core.config import to_plain
from uvt.lam import extract_codes
from uvt.lam.module import LAMModule
from uvt.lam.toy import MovingSquareDataset

CONF = Path(__file__).resolve().parents[1] / "conf" / "lam"
DEFAULT_SAMPLES = 37_000


def clocks() -> tuple[float, float]:
    """(wall, CPU time of this process). On a shared machine the wall rate depends on the neighbours;
    the CPU-time rate is what the same threads achieve on cores of their own."""
    return time.perf_counter(), time.process_time()


class StepTimer(L.Callback):
    """Wall and CPU time of the training steps after the first ``skip`` (k-means init, warm-up)."""

    def __init__(self, skip: int):
        self.skip, self.start, self.end, self.steps = skip, None, None, 0

    def on_train_batch_start(self, trainer, module, batch, batch_idx):
        if trainer.global_step == self.skip:
            self.start = clocks()

    def on_train_batch_end(self, trainer, module, outputs, batch, batch_idx):
        if self.start is not None:
            self.steps += 1
            self.end = clocks()

    def rates(self) -> tuple[float, float]:
        return tuple(self.steps / (e - s) for e, s in zip(self.end, self.start))


def lam_config(name: str, image_size: int, frame_gap: int) -> dict:
    composed = OmegaConf.merge({"data": {"image_size": image_size, "frame_gap": frame_gap}},
                               {"lam": OmegaConf.load(CONF / f"{name}.yaml")})
    return to_plain(composed.lam)


def bench(name: str, ds, args) -> dict:
    cfg = lam_config(name, args.image_size, args.frame_gap)
    batch = args.batch_size or int(cfg["batch_size"])
    L.seed_everything(0, verbose=False)
    module = LAMModule(cfg, max_steps=args.warmup + args.steps)
    timer = StepTimer(args.warmup)
    trainer = L.Trainer(max_steps=args.warmup + args.steps, accelerator="cpu", devices=1, logger=False,
                        enable_checkpointing=False, enable_progress_bar=False, enable_model_summary=False,
                        gradient_clip_val=1.0, callbacks=[timer])
    trainer.fit(module, DataLoader(ds, batch_size=batch, shuffle=True, drop_last=True))
    lam = module.lam.eval()

    loader = DataLoader(ds, batch_size=args.extract_batch)
    extract_codes(lam, [next(iter(loader))], progress=False)  # warm-up
    start = clocks()
    n = len(extract_codes(lam, loader, progress=False)["t"])
    extract_wall, extract_cpu = (n / (e - s) for e, s in zip(clocks(), start))

    x = torch.stack([ds[i]["images"][0] for i in range(args.extract_batch)])
    y = torch.stack([ds[i]["future_images"][0] for i in range(args.extract_batch)])
    with torch.inference_mode():
        lam.encode(x, y)
        start = clocks()
        for _ in range(args.encode_reps):
            lam.encode(x, y)
    encode_wall, encode_cpu = (args.encode_reps * len(x) / (e - s) for e, s in zip(clocks(), start))
    max_steps = int(cfg["max_steps"])
    train_wall, train_cpu = timer.rates()
    return {"lam": name, "N x K": f"{lam.num_tokens} x {lam.codebook_size}", "batch": batch,
            "steps/s wall": train_wall, "steps/CPU-s": train_cpu, "max_steps": max_steps,
            "budget min": max_steps / train_wall / 60,
            "extract/s wall": extract_wall, "extract/CPU-s": extract_cpu,
            "encode/s wall": encode_wall, "encode/CPU-s": encode_cpu,
            "37k extract s": DEFAULT_SAMPLES / extract_wall}


def quality(args) -> None:
    """Train both LAMs on the toy data (32 px, k=4) with uvt.lam.train_lam and print their metrics."""
    import tempfile

    from uvt.lam import train_lam

    size, gap = 32, 4
    train = MovingSquareDataset(num_demos=32, episode_len=32, image_size=size, frame_gap=gap, seed=0)
    val = MovingSquareDataset(num_demos=12, episode_len=32, image_size=size, frame_gap=gap, seed=100)
    keys = ["codebook_usage", "perplexity", "recon_gap", "probe_r2", "probe_r2_shuffled", "nmi",
            "nmi_shuffled", "nmi_joint", "nmi_joint_shuffled", "train_steps_per_s"]
    rows = []
    for name in args.lams:
        cfg = lam_config(name, size, gap)
        cfg["metrics"].update(max_samples=2048)
        with tempfile.TemporaryDirectory() as out:
            _, m = train_lam(cfg, DataLoader(train, batch_size=32, shuffle=True, drop_last=True),
                             DataLoader(val, batch_size=64), max_steps=args.quality_steps, out_dir=out, seed=0,
                             trainer_kwargs={"enable_progress_bar": False, "logger": False})
        rows.append({"lam": name, **{k: m[k] for k in keys}})
    print(f"\nLAM quality on the toy moving-square data ({size} px, k={gap}, {args.quality_steps} steps, "
          "val = 12 unseen demos; recon_gap = ΔPSNR dB (pixels) or feature-MSE gap (features))")
    print_table(rows)


def print_table(rows: list[dict]) -> None:
    cols = list(rows[0])
    fmt = lambda v: f"{v:.3f}" if isinstance(v, float) else str(v)  # noqa: E731
    widths = [max(len(c), *(len(fmt(r[c])) for r in rows)) for c in cols]
    print(" | ".join(c.ljust(w) for c, w in zip(cols, widths)))
    print("-+-".join("-" * w for w in widths))
    for r in rows:
        print(" | ".join(fmt(r[c]).ljust(w) for c, w in zip(cols, widths)))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--image-size", type=int, default=64)
    p.add_argument("--frame-gap", type=int, default=8)
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--batch-size", type=int, default=None, help="default: the config's batch_size")
    p.add_argument("--warmup", type=int, default=5)
    p.add_argument("--steps", type=int, default=40)
    p.add_argument("--extract-batch", type=int, default=256)
    p.add_argument("--encode-reps", type=int, default=5)
    p.add_argument("--lams", nargs="+", default=["univla_like", "villax_like"])
    p.add_argument("--quality-steps", type=int, default=0,
                   help="> 0: instead of throughput, train on the toy data this many steps and print quality metrics")
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    if args.quality_steps > 0:
        quality(args)
        return
    ds = MovingSquareDataset(num_demos=20, episode_len=100, image_size=args.image_size,
                             frame_gap=args.frame_gap, chunk=8, seed=0)
    load = os.getloadavg()[0]
    rows = [bench(name, ds, args) for name in args.lams]
    print(f"\nLAM throughput: {args.image_size} px, torch threads {args.threads}, {os.cpu_count()} CPUs, "
          f"load average at start {load:.1f}, torch {torch.__version__}")
    print_table(rows)


if __name__ == "__main__":
    main()
