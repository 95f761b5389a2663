"""Collection throughput next to the raw simulator rate, same run, same worker count.

    python benchmarks/bench_collect.py --task Lift --demos 12 --image-size 64 [--workers N]
    python benchmarks/bench_collect.py --step-rates-only [--image-size 128]

step rates: one process, steps/s of physics only, robosuite's default rendering and the fast
            render settings of ``uvt.sim.env`` (no shadows/reflections/skybox, no MSAA).

raw:        N spawned workers, each with the same env as collection (render on, same cameras and
            size), stepping zero actions through ``SimEnv.step`` (physics + render), nothing else.
collection: ``collect_task`` into a temp dir with the same N workers: expert, runner, recording,
            transfer to the main process, HDF5 writing and the final merge.
Both are wall clock including the pool start and env construction, over the same number of frames
and episodes, so the ratio is what the collection machinery costs on top of the simulator (goal:
>= 0.85). Pairs alternate and medians are reported: on a shared machine single runs are noisy.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor

import h5py
import numpy as np

from uvt.sim import collect
from uvt.sim.env import DEFAULT_CAMERAS


def _raw_episode(steps: int, seed: int) -> int:
    env = collect._WORKER_ENV
    env.reset(seed=seed)
    zero = np.zeros(env.action_dim)
    for _ in range(steps):
        env.step(zero)
    return steps


def raw_rate(task: str, image_size: int, cameras, workers: int, episodes: int, steps: int) -> tuple[float, int]:
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                             initializer=collect._init_worker,
                             initargs=(task, image_size, tuple(cameras), "OSC_POSE", 0)) as pool:
        frames = sum(pool.map(_raw_episode, [steps] * episodes, range(episodes)))
    return frames / (time.perf_counter() - t0), frames


def collection_rate(task: str, image_size: int, cameras, workers: int, demos: int) -> tuple[float, int, int]:
    with tempfile.TemporaryDirectory() as d:
        t0 = time.perf_counter()
        path = collect.collect_task(task, d, demos_per_task=demos, image_size=image_size, cameras=cameras,
                                    seed=0, workers=workers, progress=False)
        wall = time.perf_counter() - t0
        with h5py.File(path, "r") as f:
            frames = int(f["data"].attrs["total"])
            attempts = int(f["data"].attrs["attempts"])
    return frames / wall, frames, attempts


def step_rates(task: str, image_size: int, cameras, steps: int = 100) -> dict[str, float]:
    """Single-process env steps/s: physics only, robosuite's default rendering, fast rendering."""
    from uvt.sim.env import make_env

    out = {}
    for name, kw in (("physics only (render=False)", dict(render=False)),
                     ("render, robosuite defaults (fast_render=False)", dict(fast_render=False)),
                     ("render, fast settings (default)", dict(fast_render=True))):
        env = make_env(task, image_size=image_size, cameras=cameras, **kw)
        env.reset(seed=0)
        zero = np.zeros(env.action_dim)
        for _ in range(5):   # warm-up
            env.step(zero)
        t0 = time.perf_counter()
        for _ in range(steps):
            env.step(zero)
        out[name] = steps / (time.perf_counter() - t0)
        env.close()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="Lift")
    ap.add_argument("--demos", type=int, default=12)
    ap.add_argument("--image-size", type=int, default=64)
    ap.add_argument("--cameras", nargs="+", default=list(DEFAULT_CAMERAS))
    ap.add_argument("--workers", type=int, default=None, help="default: one per core")
    ap.add_argument("--repeats", type=int, default=3, help="alternating raw/collection pairs (median reported)")
    ap.add_argument("--step-rates-only", action="store_true", help="only the single-process env step table")
    args = ap.parse_args()
    workers = args.workers or collect.default_workers()
    from uvt.sim.env import _robosuite

    _robosuite()   # the main process's own import is not part of either measurement

    rates = step_rates(args.task, args.image_size, tuple(args.cameras))
    print(f"single process, {args.task}, {len(args.cameras)} cameras at {args.image_size} px")
    print("| env | steps/s |")
    print("| --- | --- |")
    for k, v in rates.items():
        print(f"| {k} | {v:.1f} |")
    fast, slow = rates["render, fast settings (default)"], rates["render, robosuite defaults (fast_render=False)"]
    print(f"| ratio fast / default render | {fast / slow:.2f} |\n", flush=True)
    if args.step_rates_only:
        return

    rows = []
    for r in range(args.repeats):
        col_fps, frames, attempts = collection_rate(args.task, args.image_size, args.cameras, workers, args.demos)
        # the raw run steps the same number of frames over the same number of episodes
        raw_fps, raw_frames = raw_rate(args.task, args.image_size, args.cameras, workers, attempts,
                                       max(1, round(frames / attempts)))
        rows.append((raw_fps, col_fps))
        print(f"repeat {r}: raw {raw_fps:.1f} frames/s ({raw_frames}), collection {col_fps:.1f} frames/s "
              f"({frames} frames, {attempts} attempts)", flush=True)
    raw_med = float(np.median([x[0] for x in rows]))
    col_med = float(np.median([x[1] for x in rows]))
    print(f"\ntask={args.task} image_size={args.image_size} cameras={len(args.cameras)} workers={workers} "
          f"demos={args.demos} repeats={args.repeats} (medians)")
    print("| measurement | frames/s |")
    print("| --- | --- |")
    print(f"| raw env step + render | {raw_med:.1f} |")
    print(f"| collection (expert, record, write) | {col_med:.1f} |")
    print(f"| ratio collection / raw | {col_med / raw_med:.2f} |")


if __name__ == "__main__":
    main()
