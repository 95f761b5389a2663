"""Policy throughput: training step time and samples/s per head x target, and predict_action latency.

The paper claims UVT adds no overhead beyond its small decoder; the goal here is uvt/action <= 1.05.
All configurations are measured in one run, interleaved round by round (so load on a shared machine
hits them alike); the median over rounds is reported.

    python benchmarks/bench_policy.py                       # tiny_paligemma, CPU, batch 32
    python benchmarks/bench_policy.py --backbone tiny_qwen --device cuda --precision bf16
"""

from __future__ import annotations

import argparse
import statistics
import time
from contextlib import nullcontext
from pathlib import Path

import torch
import yaml

from uvt.mvae.artifact import MVAEArtifact
from uvt.mvae.model import MVAE
from uvt.policy import build_policy

CONF = Path(__file__).resolve().parents[1] / "conf"
HEADS = ("regression", "flow_matching")
TARGETS = ("action", "two_head", "uvt")
INSTR = ["pick up the red cube and place it in the bin", "open the top drawer", "put the bowl on the plate",
         "stack the green block on the red block"]


def conf(group: str, name: str) -> dict:
    return yaml.safe_load((CONF / group / f"{name}.yaml").read_text())


def make_batch(b: int, k: int, d: int, p: int, image: int, device: torch.device) -> dict:
    g = torch.Generator().manual_seed(0)
    batch = {"images": torch.randint(0, 256, (b, 2, 3, image, image), dtype=torch.uint8, generator=g),
             "proprio": torch.rand(b, p, generator=g), "actions": torch.rand(b, k, d, generator=g) * 2 - 1,
             "action_mask": torch.ones(b, k, dtype=torch.bool), "codes": torch.randint(0, 16, (b, 4), generator=g),
             "code_valid": torch.ones(b, dtype=torch.bool), "uvt": torch.randn(b, 32, generator=g),
             "uvt_valid": torch.ones(b, dtype=torch.bool)}
    batch = {k_: v.to(device) for k_, v in batch.items()}
    batch["instruction"] = (INSTR * b)[:b]
    return batch


def sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--backbone", default="tiny_paligemma")
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--image", type=int, default=64)
    ap.add_argument("--rounds", type=int, default=5, help="interleaved measurement rounds")
    ap.add_argument("--steps", type=int, default=5, help="timed training steps per config per round")
    ap.add_argument("--warmup", type=int, default=3)
    ap.add_argument("--infer-batch", type=int, default=1)
    ap.add_argument("--infer-calls", type=int, default=10)
    ap.add_argument("--device", default="cuda" if torch.cuda.is_available() else "cpu")
    ap.add_argument("--precision", choices=["32", "bf16"], default="32")
    ap.add_argument("--threads", type=int, default=0, help="torch CPU threads (0: leave torch's default)")
    args = ap.parse_args()
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    k, d, p = 8, 7, 9
    stats = {"q01": [-1.0] * d, "q99": [1.0] * d}
    torch.manual_seed(0)
    mvae_hp = {"chunk": k, "action_dim": d, "num_tokens": 4, "codebook_size": 16}   # release widths (256 x 2)
    art = MVAEArtifact(MVAE(**mvae_hp), stats, k, d, 32, 4, 16, {"model": mvae_hp})
    autocast = (lambda: torch.autocast(device.type, dtype=torch.bfloat16)) if args.precision == "bf16" else nullcontext

    setups = {}
    for head in HEADS:
        for target in TARGETS:
            m = build_policy(conf("backbone", args.backbone), conf("head", head), conf("target", target),
                             action_stats=stats, proprio_stats={"q01": [0.0] * p, "q99": [1.0] * p}, chunk=k,
                             action_dim=d, proprio_dim=p, num_views=2, image_size=args.image, instructions=INSTR,
                             mvae_artifact=art, lam_meta={"num_tokens": 4, "codebook_size": 16}).to(device)
            opt = torch.optim.AdamW([q for q in m.parameters() if q.requires_grad], lr=1e-4)
            setups[(head, target)] = (m, opt, sum(q.numel() for q in m.parameters()))
    batch = make_batch(args.batch, k, d, p, args.image, device)

    def train_steps(m, opt, n):
        m.train()
        for _ in range(n):
            with autocast():
                loss = m._step(batch)[2]["loss"]
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()

    for m, opt, _ in setups.values():
        train_steps(m, opt, args.warmup)
    times = {key: [] for key in setups}
    for _ in range(args.rounds):
        for key, (m, opt, _) in setups.items():
            sync(device)
            t0 = time.perf_counter()
            train_steps(m, opt, args.steps)
            sync(device)
            times[key].append((time.perf_counter() - t0) / args.steps)

    obs = {"images": batch["images"][: args.infer_batch].cpu().numpy(),
           "proprio": batch["proprio"][: args.infer_batch].cpu().numpy(),
           "instruction": batch["instruction"][: args.infer_batch]}
    latency = {key: [] for key in setups if key[1] == "action"}
    for key in latency:
        m = setups[key][0].eval()
        m.predict_action(obs)
    for _ in range(args.rounds):
        for key in latency:
            m = setups[key][0]
            sync(device)
            t0 = time.perf_counter()
            for _ in range(args.infer_calls):
                m.predict_action(obs)
            sync(device)
            latency[key].append((time.perf_counter() - t0) / args.infer_calls)

    name = torch.cuda.get_device_name(device) if device.type == "cuda" else f"CPU ({torch.get_num_threads()} threads)"
    print(f"\nbackbone={args.backbone}  batch={args.batch}  image={args.image}  precision={args.precision}  "
          f"device={name}  rounds={args.rounds} x {args.steps} steps (median)\n")
    print(f"{'head':<15}{'target':<10}{'params (M)':>11}{'step (ms)':>11}{'samples/s':>11}{'vs action':>11}")
    med = {key: statistics.median(v) for key, v in times.items()}
    for (head, target), t in med.items():
        ratio = t / med[(head, "action")]
        print(f"{head:<15}{target:<10}{setups[(head, target)][2] / 1e6:>11.3f}{t * 1e3:>11.1f}"
              f"{args.batch / t:>11.1f}{ratio:>11.3f}")
    print("\nuvt/action step-time ratio (goal <= 1.05): " +
          ", ".join(f"{h}: {med[(h, 'uvt')] / med[(h, 'action')]:.3f}" for h in HEADS))
    print(f"\npredict_action latency, batch {args.infer_batch} (target action; flow = "
          f"{conf('head', 'flow_matching')['num_steps']} Euler steps)")
    for (head, _), v in latency.items():
        print(f"  {head:<15}{statistics.median(v) * 1e3:8.1f} ms")


if __name__ == "__main__":
    main()
