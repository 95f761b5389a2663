"""Memory of one evaluation worker over a suite's tasks: every task's env kept (the old behaviour) vs at
most ``EnvSpec.max_envs`` (default 2), each in a fresh process, tasks visited in the runner's order (task
by task, ``--resets`` episodes each).

    python benchmarks/bench_worker_memory.py [--suite libero_spatial] [--keep 2,10] [--resets 1]
        [--render-mode lite] [--json benchmarks/results/worker_memory.json]

Per setting: resident memory (VmRSS) after each task, its peak (VmHWM), and the seconds spent building
envs (a rebuilt env costs its build again, once per task here since trials arrive task by task).
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import time
from pathlib import Path


def _vm(key: str) -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1]) / 2**20     # kB -> GiB
    raise KeyError(key)


def _one(tasks: list[str], keep: int, resets: int, render_mode: str, out) -> None:
    import os

    os.environ.setdefault("MUJOCO_GL", "egl")
    from uvt.sim.vector_env import EnvSpec, WorkerCore

    core, rss, built = WorkerCore(EnvSpec(max_envs=keep, render_mode=render_mode)), [], 0.0
    try:
        for t in tasks:
            t0 = time.perf_counter()
            env = core.env(t)
            built += time.perf_counter() - t0
            for i in range(resets):
                env.reset(seed=i)
            rss.append(round(_vm("VmRSS"), 3))
        out.put({"keep": keep, "rss_gib": rss, "peak_gib": round(_vm("VmHWM"), 3), "build_s": round(built, 1)})
    finally:
        core.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--suite", default="libero_spatial")
    ap.add_argument("--keep", default="2,10", help="max_envs settings to compare (comma-separated)")
    ap.add_argument("--resets", type=int, default=1)
    ap.add_argument("--render-mode", default="lite")
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    from uvt.eval.runner import resolve_tasks

    tasks = [t.name for t in resolve_tasks(a.suite)]
    ctx, rows = mp.get_context("spawn"), []
    for keep in (int(k) for k in a.keep.split(",")):
        q = ctx.Queue()
        p = ctx.Process(target=_one, args=(tasks, keep, a.resets, a.render_mode, q))
        p.start()
        rows.append(q.get())
        p.join()
        r = rows[-1]
        print(f"max_envs={keep:>3}: peak {r['peak_gib']:.2f} GiB, after the last task {r['rss_gib'][-1]:.2f} GiB, "
              f"env builds {r['build_s']:.1f} s over {len(tasks)} tasks")
    if len(rows) == 2:
        print(f"peak ratio {rows[1]['peak_gib'] / rows[0]['peak_gib']:.2f}x (max_envs={rows[1]['keep']} over "
              f"{rows[0]['keep']})")
    if a.json:
        Path(a.json).parent.mkdir(parents=True, exist_ok=True)
        Path(a.json).write_text(json.dumps({"suite": a.suite, "render_mode": a.render_mode, "tasks": tasks,
                                            "runs": rows}, indent=2) + "\n")


if __name__ == "__main__":
    main()
