"""Evaluation-runner throughput next to the raw simulator rate, same run, same worker count.

    python benchmarks/bench_rollout.py [--task Lift] [--workers 2] [--steps 100] [--image-size 64]
    python benchmarks/bench_rollout.py --task <a LIBERO task> --render-mode lite --protocol

raw:     N spawned processes, each with the env ``make_env`` builds for evaluation, stepping zero
         actions through ``SimEnv.step``, timed inside the worker: N x its rate. Rendered every step
         (``raw, every step``), or only every 8th step (``raw, every 8th``: the work a chunk-8 policy
         needs, physics on the steps in between), which is what the chunk-8 runner must match.
runner:  ``uvt.eval.runner.run`` with a zero-action policy in this process (chunks of 8, executed
         whole, and replanning every step), on a warm ``VectorEnv`` of the same N workers: the
         steady-state env steps/s (``timing["steps_per_s"]``: start-up excluded). It adds IPC, the
         lock-step batching, the policy call and the per-step success/instability/drop checks.
expert:  the scripted expert run inside the workers (its own compute included), for reference.
Both sides are steady state, so the ratio is what the runner costs on top of the simulator
(goal >= 0.8). Pairs alternate and medians are reported: single runs on a shared machine are noisy.
``--protocol``: also the cost of one full-protocol evaluation of the task's suite on this machine
(every task x its trials, at the suite's step limit for a policy that always fails, and at the
expert's mean episode length for one that succeeds), from the measured runner rate.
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


def _init(task: str, image_size: int, render_mode: str) -> None:
    global _ENV
    from uvt.sim.env import make_env

    _ENV = make_env(task, image_size=image_size, cameras=DEFAULT_CAMERAS, seed=0, render_mode=render_mode)


def _raw_episode(args: tuple[int, int, int]) -> tuple[int, float]:
    steps, seed, every = args
    _ENV.reset(seed=seed)
    zero = np.zeros(_ENV.action_dim)
    t = time.perf_counter()
    for i in range(steps):
        _ENV.step(zero, observe=(i + 1) % every == 0)
    return steps, time.perf_counter() - t


def raw_rate(pool, workers: int, steps: int, episodes: int, every: int = 1) -> float:
    out = pool.map(_raw_episode, [(steps, s, every) for s in range(episodes)], chunksize=1)
    return workers * sum(n for n, _ in out) / sum(t for _, t in out)


class ZeroPolicy:
    def __init__(self, d: int, k: int = 8):
        self.d, self.k = d, k

    def reset(self) -> None:
        pass

    def predict_action(self, obs: dict) -> np.ndarray:
        return np.zeros((len(obs["instruction"]), self.k, self.d), np.float32)


def runner_rate(venv, task: str, d: int, image_size: int, steps: int, trials: int, execute_steps=None,
                render_mode: str = "standard") -> float:
    res = run(ZeroPolicy(d), task, trials, workers=venv, image_size=image_size, max_steps=steps,
              execute_steps=execute_steps, progress=False, render_mode=render_mode)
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
    ap.add_argument("--render-mode", default="standard", help="standard | lite (LIBERO tasks)")
    ap.add_argument("--protocol", action="store_true", help="also the cost of a full-protocol suite evaluation")
    args = ap.parse_args()
    from uvt.sim.tasks import get_suite, get_task

    spec = get_task(args.task)
    d, mode = spec.action_dim, args.render_mode
    n, episodes = args.workers, args.workers * args.episodes_per_worker
    raw1, raw8, chunk8, replan1, expert = [], [], [], [], []
    ctx = mp.get_context("spawn")
    with ctx.Pool(n, initializer=_init, initargs=(args.task, args.image_size, mode)) as pool, \
            VectorEnv(n, EnvSpec(image_size=args.image_size, render_mode=mode)) as venv:
        raw_rate(pool, n, 5, n)                                         # warm: every worker has built its env
        runner_rate(venv, args.task, d, args.image_size, 5, n, render_mode=mode)
        for _ in range(args.repeats):
            raw1.append(raw_rate(pool, n, args.steps, episodes))
            raw8.append(raw_rate(pool, n, args.steps, episodes, every=8))
            chunk8.append(runner_rate(venv, args.task, d, args.image_size, args.steps, episodes, render_mode=mode))
            replan1.append(runner_rate(venv, args.task, d, args.image_size, args.steps, episodes, execute_steps=1,
                                       render_mode=mode))
        if args.expert_trials:
            res = run("expert", args.task, args.expert_trials, workers=venv, image_size=args.image_size,
                      progress=False, render_mode=mode)
            expert.append(res.timing["steps_per_s"])
            expert_success = res.stats(task=args.task).success
            expert_steps = float(np.mean([e.steps for e in res.episodes]))
    r1, r8, c8, p1 = (statistics.median(x) for x in (raw1, raw8, chunk8, replan1))
    print(f"{args.task}, {args.image_size}px, render_mode={mode}, {n} workers, {args.steps}-step episodes x "
          f"{episodes}, median of {args.repeats}")
    print("| what | env steps/s | vs its raw loop | goal |")
    print("| --- | ---: | ---: | ---: |")
    print(f"| raw, every step rendered (N workers) | {r1:.1f} | 1.00 | |")
    print(f"| raw, every 8th step rendered | {r8:.1f} | 1.00 | |")
    print(f"| runner, zero policy, chunk 8 executed whole (renders once per chunk) | {c8:.1f} | {c8 / r8:.2f} "
          f"(vs every 8th) | >= 0.80 |")
    print(f"| runner, zero policy, replan every step | {p1:.1f} | {p1 / r1:.2f} (vs every step) | |")
    if expert:
        print(f"| runner, scripted expert in the workers (success {100 * expert_success:.0f} %, "
              f"mean {expert_steps:.0f} steps) | {expert[0]:.1f} | | |")
    print("raw every-8th samples:", [f"{r:.1f}" for r in raw8], " chunk-8 samples:", [f"{r:.1f}" for r in chunk8])
    if args.protocol:
        tasks = get_suite(spec.suite)
        trials = len(spec.init_states()) if spec.init_states is not None else 20
        worst = len(tasks) * trials * (spec.horizon + spec.wait_steps)
        print(f"\nfull protocol of {spec.suite}: {len(tasks)} tasks x {trials} trials = {len(tasks) * trials} "
              f"episodes on {n} workers")
        print(f"* a policy that always fails ({spec.horizon} + {spec.wait_steps} steps each, {worst} steps): "
              f"{worst / c8 / 60:.0f} min")
        if expert:
            typical = len(tasks) * trials * (expert_steps + spec.wait_steps)
            print(f"* a policy that succeeds like the expert ({expert_steps:.0f} steps): {typical / c8 / 60:.0f} min")


if __name__ == "__main__":
    main()
