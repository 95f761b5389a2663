"""A trainer beside a running rollout evaluation: how much each slows the other, and what OpenMP's
wait policy does about it (uvt sets OMP_WAIT_POLICY=PASSIVE unless told otherwise).

    python benchmarks/bench_contention.py [--seconds 40] [--workers 2]

Measures, in one run so the ratios compare like with like:
* the MVAE training step rate (``train.py +experiment=mvae_synthetic``'s model, default torch threads)
  alone, and beside an expert evaluation with ``--workers`` env processes, under OMP_WAIT_POLICY
  ACTIVE (libgomp's spinning default) and PASSIVE;
* the evaluation's env steps per second alone and beside the trainer, under both policies.
Prints a markdown table and writes benchmarks/results/contention.json.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

TRAINER = r"""
import sys, time, json
import torch
from uvt.mvae.data import synthetic_pairs
from uvt.mvae.model import MVAE
pairs = synthetic_pairs(num_demos=128, seed=0)
model = MVAE(chunk=8, action_dim=7, num_tokens=4, codebook_size=16, latent_dim=32)
opt = torch.optim.AdamW(model.parameters(), 1e-3)
a = torch.as_tensor(pairs.actions[:256]); z = torch.as_tensor(pairs.codes[:256])
deadline = time.time() + float(sys.argv[1]); n = 0; t0 = time.time()
while time.time() < deadline:      # the MVAE stage's step: forward, a reconstruction loss, backward, update
    out = model(a, z)
    loss = (out["actions_hat"] - a).abs().mean() + out["u"].pow(2).mean()
    opt.zero_grad(); loss.backward(); opt.step(); n += 1
print(json.dumps({"steps_per_s": n / (time.time() - t0), "threads": torch.get_num_threads()}))
"""

EVAL = r"""
import sys, time, json
from uvt.eval.runner import run
t0 = time.time(); res = run("expert", ["Lift", "Door"], trials_per_task=int(sys.argv[2]), workers=int(sys.argv[1]),
                            progress=False, image_size=64)
print(json.dumps({"env_steps_per_s": res.timing["steps_per_s"], "wall_s": time.time() - t0}))
"""


def _spawn(code: str, args: list[str], policy: str) -> subprocess.Popen:
    env = {**os.environ, "OMP_WAIT_POLICY": policy, "MUJOCO_GL": os.environ.get("MUJOCO_GL", "egl")}
    return subprocess.Popen([sys.executable, "-c", code, *args], cwd=ROOT, env=env, stdout=subprocess.PIPE,
                            stderr=subprocess.DEVNULL, text=True)


def _result(p: subprocess.Popen) -> dict:
    out, _ = p.communicate()
    lines = [ln for ln in out.splitlines() if ln.startswith("{")]
    if p.returncode != 0 or not lines:
        raise RuntimeError(f"benchmark subprocess failed (exit {p.returncode}): {out[-500:]}")
    return json.loads(lines[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=40.0, help="trainer duration per measurement")
    ap.add_argument("--workers", type=int, default=2, help="env worker processes of the evaluation")
    ap.add_argument("--trials", type=int, default=3, help="expert episodes per task of the evaluation")
    args = ap.parse_args()
    rows = []
    for policy in ("ACTIVE", "PASSIVE"):
        alone = _result(_spawn(TRAINER, [str(args.seconds)], policy))
        ev_alone = _result(_spawn(EVAL, [str(args.workers), str(args.trials)], policy))
        ev = _spawn(EVAL, [str(args.workers), str(args.trials)], policy)
        time.sleep(5.0)   # the workers are up and stepping
        beside = _result(_spawn(TRAINER, [str(args.seconds)], policy))
        ev_beside = _result(ev)
        rows.append({"omp_wait_policy": policy, "trainer_alone": alone["steps_per_s"],
                     "trainer_beside_eval": beside["steps_per_s"], "torch_threads": alone["threads"],
                     "eval_alone_env_steps_per_s": ev_alone["env_steps_per_s"],
                     "eval_beside_trainer_env_steps_per_s": ev_beside["env_steps_per_s"]})
    print("| OMP_WAIT_POLICY | trainer it/s alone | beside eval | ratio | eval env steps/s alone | beside trainer "
          "| ratio |")
    print("| --- | ---: | ---: | ---: | ---: | ---: | ---: |")
    for r in rows:
        print(f"| {r['omp_wait_policy']} | {r['trainer_alone']:.1f} | {r['trainer_beside_eval']:.1f} | "
              f"{r['trainer_beside_eval'] / r['trainer_alone']:.2f} | {r['eval_alone_env_steps_per_s']:.1f} | "
              f"{r['eval_beside_trainer_env_steps_per_s']:.1f} | "
              f"{r['eval_beside_trainer_env_steps_per_s'] / r['eval_alone_env_steps_per_s']:.2f} |")
    out = ROOT / "benchmarks" / "results" / "contention.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"cores": os.cpu_count(), "workers": args.workers, "rows": rows}, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
