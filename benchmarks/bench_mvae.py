"""Samples/s of MVAE training: Lightning's loop vs a bare PyTorch loop, same model, data and steps.

    python benchmarks/bench_mvae.py [--steps 600] [--batch 256] [--threads 2]

Both loops use the same batch loader, optimiser, LR schedule and gradient clipping; the bare loop
computes the same objective (``training_loss``) but skips Lightning's metric logging, which is part
of what is being measured. The ratio is Lightning / bare (goal: >= 0.9, i.e. within 10 %).
"""

import argparse
import statistics
import time

import lightning as L
import torch

from uvt.data.normalize import quantile_stats
from uvt.mvae.data import batch_loader, synthetic_pairs
from uvt.mvae.module import MVAEModule


def make_module(pairs, steps):
    stats = {k: v.tolist() for k, v in quantile_stats(pairs.actions).items()}
    model = {"chunk": 8, "action_dim": 7, "num_tokens": 4, "codebook_size": 16, "latent_dim": 32, "hidden": 256}
    return MVAEModule(model, stats, {}, {"max_steps": steps})


def bare_loop(pairs, steps, batch):
    torch.manual_seed(0)
    module = make_module(pairs, steps)
    cfg = module.configure_optimizers()
    opt, sched = cfg["optimizer"], cfg["lr_scheduler"]["scheduler"]
    loader = batch_loader(pairs, batch, shuffle=True, seed=0, drop_last=True)
    done, t0 = 0, time.perf_counter()
    while done < steps:
        for b in loader:
            loss, _ = module.training_loss(b)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(module.parameters(), 1.0)
            opt.step()
            sched.step()
            done += 1
            if done == steps:
                break
    return steps * batch / (time.perf_counter() - t0)


class _Timer(L.Callback):
    def on_train_start(self, trainer, pl_module):
        self.t0 = time.perf_counter()

    def on_train_end(self, trainer, pl_module):
        self.seconds = time.perf_counter() - self.t0


def lightning_loop(pairs, steps, batch):
    torch.manual_seed(0)
    module = make_module(pairs, steps)
    # self.log is a no-op without a logger's sink; keep logging on to measure the real loop.
    timer = _Timer()
    trainer = L.Trainer(max_steps=steps, logger=False, enable_checkpointing=False, enable_progress_bar=False,
                        enable_model_summary=False, gradient_clip_val=1.0, accelerator="cpu", devices=1,
                        callbacks=[timer], limit_val_batches=0)
    trainer.fit(module, train_dataloaders=batch_loader(pairs, batch, shuffle=True, seed=0, drop_last=True))
    return steps * batch / timer.seconds


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--steps", type=int, default=600)
    ap.add_argument("--batch", type=int, default=256)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--repeats", type=int, default=3, help="alternating runs of each loop; the median is reported")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    pairs = synthetic_pairs(num_demos=128, steps=60, seed=0)
    bare_loop(pairs, 50, args.batch)  # warm-up (allocator, kernels)
    bares, lights = [], []
    for _ in range(args.repeats):  # alternate so that load changes on the machine hit both loops alike
        bares.append(bare_loop(pairs, args.steps, args.batch))
        lights.append(lightning_loop(pairs, args.steps, args.batch))
    bare, light = statistics.median(bares), statistics.median(lights)
    print(f"median of {args.repeats} alternating runs, {args.steps} steps x batch {args.batch}, {args.threads} threads")
    print(f"{'loop':<12}{'samples/s':>12}")
    print(f"{'bare torch':<12}{bare:>12.0f}")
    print(f"{'lightning':<12}{light:>12.0f}")
    print(f"ratio lightning/bare = {light / bare:.3f}  (goal >= 0.90)")


if __name__ == "__main__":
    main()
