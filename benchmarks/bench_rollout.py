"""Evaluation-runner throughput next to the raw simulator rate, same run, same worker count.

    python benchmarks/bench_rollout.py [--task Lift] [--workers 2] [--steps 100] [--image-size 64]

raw:     N spawned processes, each with the env ``make_env`` builds for evaluation, stepping zero
         actions through ``SimEnv.step`` (physics + render), timed inside the worker: N x its rate.
runner:  ``uvt.eval.runner.run`` with a zero-action policy in this process (chunks of 8, executed
         whole, and replanning every step), on a warm ``VectorEnv`` of the same N workers: the
         steady-state env steps/s (``timing["steps_per_s"]``: start-up excluded). It adds IPC, the
         lock-step batching, the policy call and the per-step success/instability/drop checks.
expert:  the scripted expert run inside the workers (its own compute included), for reference.
Both sides are steady state, so the ratio is what the runner costs on top of the simulator
(goal >= 0.8). Pairs alternate and medians are reported: single runs on a shared machine are noisy.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import statistics
import time

import numpy as np

from uvt.eval.runner import run
from uvt.sim.env import DEFAULT_CAMERAS
from uvt.sim.vector_env import EnvSpec, VectorEnv

_ENV = None


def _init(task: str, image_size: int) -> None:
    global _ENV
    from uvt.sim.env import make_env

    _ENV = make_env(task, image_size=image_size, cameras=DEFAULT_CAMERAS, seed=0)


def _raw_episode(args: tuple[int, int]) -> tuple[int, float]:
    steps, seed = args
    _ENV.reset(seed=seed)
    zero = np.zeros(_ENV.action_dim)
    t = time.perf_counter()
    for _ in range(steps):
        _ENV.step(zero)
    return steps, time.perf_counter() - t


def raw_rate(pool, workers: int, steps: int, episodes: int) -> float:
    out = pool.map(_raw_episode, [(steps, s) for s in range(episodes)], chunksize=1)
    return workers * sum(n for n, _ in out) / sum(t for _, t in out)


class ZeroPolicy:
    def __init__(self, d: int, k: int = 8):
        self.d, self.k = d, k

    def reset(self) -> None:
        pass

    def predict_action(self, obs: dict) -> np.ndarray:
        return np.zeros((len(obs["instruction"]), self.k, self.d), np.float32)


def runner_rate(venv, task: str, d: int, image_size: int, steps: int, trials: int, execute_steps=None) -> float:
    res = run(ZeroPolicy(d), task, trials, workers=venv, image_size=image_size, max_steps=steps,
              execute_steps=execute_steps, progress=False)
    return res.timing["steps_per_s"]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--task", default="Lift")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--steps", type=int, default=100, help="steps per episode")
    ap.add_argument("--episodes-per-worker", type=int, default=2)
    ap.add_argument("--image-size", type=int, default=64)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--expert-trials", type=int, default=4, help="0 skips the expert row")
    args = ap.parse_args()
    from uvt.sim.tasks import get_task

    d = get_task(args.task).action_dim
    n, episodes = args.workers, args.workers * args.episodes_per_worker
    raw, chunk8, replan1, expert = [], [], [], []
    ctx = mp.get_context("spawn")
    with ctx.Pool(n, initializer=_init, initargs=(args.task, args.image_size)) as pool, \
            VectorEnv(n, EnvSpec(image_size=args.image_size)) as venv:
        raw_rate(pool, n, 5, n)                                         # warm: every worker has built its env
        runner_rate(venv, args.task, d, args.image_size, 5, n)
        for _ in range(args.repeats):
            raw.append(raw_rate(pool, n, args.steps, episodes))
            chunk8.append(runner_rate(venv, args.task, d, args.image_size, args.steps, episodes))
            replan1.append(runner_rate(venv, args.task, d, args.image_size, args.steps, episodes, execute_steps=1))
        if args.expert_trials:
            res = run("expert", args.task, args.expert_trials, workers=venv, image_size=args.image_size,
                      progress=False)
            expert.append(res.timing["steps_per_s"])
            expert_success = res.stats(task=args.task).success
    raw_m = statistics.median(raw)
    print(f"{args.task}, {args.image_size}px, {n} workers, {args.steps}-step episodes x {episodes}, "
          f"median of {args.repeats}")
    print(f"| what | env steps/s | vs raw | goal |")
    print(f"| --- | ---: | ---: | ---: |")
    print(f"| raw env step + render (N workers) | {raw_m:.1f} | 1.00 | |")
    print(f"| runner, zero policy, chunk 8 executed whole | {statistics.median(chunk8):.1f} | "
          f"{statistics.median(chunk8) / raw_m:.2f} | >= 0.80 |")
    print(f"| runner, zero policy, replan every step | {statistics.median(replan1):.1f} | "
          f"{statistics.median(replan1) / raw_m:.2f} | |")
    if expert:
        print(f"| runner, scripted expert in the workers (success {100 * expert_success:.0f} %) | {expert[0]:.1f} | "
              f"{expert[0] / raw_m:.2f} | |")
    print("raw samples:", [f"{r:.1f}" for r in raw], " chunk-8 samples:", [f"{r:.1f}" for r in chunk8])


if __name__ == "__main__":
    main()
