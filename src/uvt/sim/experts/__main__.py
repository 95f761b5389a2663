"""Measure scripted-expert success rates.

    python -m uvt.sim.experts --suite single_arm --episodes 50          # physics only (render=False)
    python -m uvt.sim.experts --tasks Lift Door --episodes 20 --seed 3

Episode i of a task uses ``episode_seed(seed, task, i)`` — the same seeds collection uses — and
prints a table: successes / episodes, mean and max episode length of the successes, failure reasons.
"""

from __future__ import annotations

import argparse
import time
from collections import Counter

import numpy as np

from uvt.sim.env import make_env
from uvt.sim.runner import episode_seed, expert_rng, rollout
from uvt.sim.tasks import get_suite, get_task


def evaluate_expert(task: str, episodes: int, seed: int = 0, render: bool = False) -> dict:
    spec = get_task(task)
    env = make_env(spec, render=render, seed=seed)
    results = []
    t0 = time.perf_counter()
    try:
        for i in range(episodes):
            s = episode_seed(seed, spec.name, i)
            expert = spec.make_expert(env, expert_rng(s))
            results.append(rollout(env, expert, seed=s))
    finally:
        env.close()
    ok = [r for r in results if r.success]
    lengths = np.array([r.steps for r in ok]) if ok else np.zeros(1)
    return {
        "task": spec.name, "episodes": episodes, "successes": len(ok),
        "mean_steps": float(lengths.mean()), "max_steps": int(lengths.max()), "horizon": spec.horizon,
        "reasons": dict(Counter(r.reason for r in results if not r.success)),
        "failed_seeds": [r.seed for r in results if not r.success],
        "seconds": time.perf_counter() - t0,
    }


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(prog="python -m uvt.sim.experts", description=__doc__.splitlines()[0])
    ap.add_argument("--suite", default="single_arm")
    ap.add_argument("--tasks", nargs="*", help="task names (default: the whole suite)")
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--render", action="store_true", help="render cameras too (slower; same physics)")
    ap.add_argument("--verbose", action="store_true", help="print failed seeds")
    args = ap.parse_args(argv)
    tasks = args.tasks or [t.name for t in get_suite(args.suite)]
    print("| task | success | rate | mean steps | max steps | horizon | failures | s |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for name in tasks:
        r = evaluate_expert(name, args.episodes, args.seed, args.render)
        print(f"| {r['task']} | {r['successes']}/{r['episodes']} | {100 * r['successes'] / r['episodes']:.0f} % "
              f"| {r['mean_steps']:.0f} | {r['max_steps']} | {r['horizon']} | {r['reasons'] or '-'} "
              f"| {r['seconds']:.0f} |", flush=True)
        if args.verbose and r["failed_seeds"]:
            print(f"  failed seeds: {r['failed_seeds']}")


if __name__ == "__main__":
    main()
