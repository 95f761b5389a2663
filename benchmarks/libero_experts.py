"""Success of the LIBERO scripted experts, physics only, from seeded fresh scenes (resumable).

    PYTHONPATH=src python benchmarks/libero_experts.py --episodes 50                  # every covered task
    PYTHONPATH=src python benchmarks/libero_experts.py --suites libero_goal --episodes 10
    PYTHONPATH=src python benchmarks/libero_experts.py --tasks put_the_bowl_on_the_plate --episodes 5
    PYTHONPATH=src python benchmarks/libero_experts.py --costs      # step / reset / render timings

Episode i of a task uses seed ``uvt.sim.runner.episode_seed(seed, task, i)`` for a fresh seeded
scene (never a benchmark init state; one that does not settle in place is redrawn, see
``uvt.sim.libero.env.settled_reset``), then the protocol's 10 wait steps, then the expert, with the
suite's max steps counting the wait steps (``uvt.sim.libero.rollout``). Every finished episode is
appended to ``<out>_episodes.jsonl``; a rerun skips the episodes found there. After each task the
table of every covered task with all its episodes in the log is written to ``<out>.json`` and
``<out>.md``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np  # noqa: E402


def _load(path: Path) -> dict[tuple[str, int], dict]:
    done = {}
    if path.is_file():
        for line in path.read_text().splitlines():
            if line.strip():
                r = json.loads(line)
                done[(r["task"], r["index"])] = r
    return done


def summarise(task, episodes: list[dict]) -> dict:
    ok = [e for e in episodes if e["success"]]
    steps = [e["steps"] for e in ok]
    return {
        "suite": task.suite, "task": task.name, "episodes": len(episodes), "successes": len(ok),
        "success_rate": len(ok) / len(episodes) if episodes else 0.0,
        "mean_steps": float(np.mean(steps)) if steps else None, "max_steps": int(max(steps)) if steps else None,
        "step_limit": task.max_steps, "seconds_per_episode": float(np.mean([e["seconds"] for e in episodes])),
        "failed_seeds": [e["seed"] for e in episodes if not e["success"]],
    }


def write_tables(out: Path, rows: list[dict], meta: dict) -> None:
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps({"meta": meta, "tasks": rows}, indent=1) + "\n")
    lines = [f"LIBERO scripted experts, physics only, seeded fresh scenes ({meta['command']}).", "",
             "Steps count the 10 protocol wait steps; the limit is the suite's max steps.", "",
             "| suite | task | success | rate | mean steps | max steps | limit | s / episode |",
             "| --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in rows:
        mean = f"{r['mean_steps']:.0f}" if r["mean_steps"] is not None else "-"
        lines.append(f"| {r['suite']} | {r['task']} | {r['successes']}/{r['episodes']} "
                     f"| {100 * r['success_rate']:.0f} % | {mean} | {r['max_steps'] or '-'} | {r['step_limit']} "
                     f"| {r['seconds_per_episode']:.1f} |")
    out.with_suffix(".md").write_text("\n".join(lines) + "\n")


def measure_costs(task: str, steps: int = 30) -> list[dict]:
    """Seconds per physics step, per reset (soft, and settled: reset + 10 wait steps), per rendered
    step at 64/128 px with one/two cameras, with robosuite's render defaults and with
    ``uvt.sim.env.apply_fast_render`` (no shadows/reflections/skybox/MSAA)."""
    from uvt.sim.env import apply_fast_render
    from uvt.sim.libero.env import make_raw_env, reset, settled_reset

    rows = []
    zero = np.zeros(7)

    def per_step(raw) -> float:
        raw.step(zero)   # warm-up (first render allocates buffers)
        t0 = time.perf_counter()
        for _ in range(steps):
            raw.step(zero)
        return (time.perf_counter() - t0) / steps

    t0 = time.perf_counter()
    raw = make_raw_env(task, render=False)
    rows.append({"what": "build, physics only (incl. imports)", "seconds": time.perf_counter() - t0})
    rows.append({"what": "step, physics only", "seconds": per_step(raw)})
    t0 = time.perf_counter()
    for s in range(5):
        reset(raw, s)
    rows.append({"what": "reset (hard_reset=False)", "seconds": (time.perf_counter() - t0) / 5})
    t0 = time.perf_counter()
    for s in range(5):
        settled_reset(raw, s)
    rows.append({"what": "settled_reset (reset + 10 wait steps, redraws included)",
                 "seconds": (time.perf_counter() - t0) / 5})
    raw.hard_reset = True   # LIBERO's default: rebuild the model and sim on every reset
    t0 = time.perf_counter()
    for s in range(2):
        reset(raw, s)
    rows.append({"what": "reset (hard_reset=True, LIBERO's default), physics only",
                 "seconds": (time.perf_counter() - t0) / 2})
    raw.close()
    for size in (64, 128):
        for cams in (("agentview",), ("agentview", "robot0_eye_in_hand")):
            raw = make_raw_env(task, render=True, image_size=size, cameras=cams)
            reset(raw, 0)
            default = per_step(raw)
            apply_fast_render(raw)
            fast = per_step(raw)
            raw.close()
            for mode, sec in (("robosuite defaults", default), ("fast render", fast)):
                rows.append({"what": f"step, {size} px, {len(cams)} camera(s), {mode}", "seconds": sec})
    return rows


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suites", nargs="*", default=None, help="default: every suite with an expert")
    ap.add_argument("--tasks", nargs="*", default=None, help="task names (default: every covered task of the suites)")
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default="docs/libero/expert_success", help="path stem of the .json/.md/_episodes.jsonl")
    ap.add_argument("--costs", action="store_true", help="print step/reset/render timings instead")
    ap.add_argument("--costs-task",
                    default="pick_up_the_black_bowl_between_the_plate_and_the_ramekin_and_place_it_on_the_plate")
    args = ap.parse_args(argv)

    import torch

    torch.set_num_threads(1)
    if args.costs:
        print(f"| {args.costs_task} | seconds |\n| --- | --- |")
        for r in measure_costs(args.costs_task):
            print(f"| {r['what']} | {r['seconds']:.3f} |", flush=True)
        return
    from uvt.sim.libero.env import make_raw_env
    from uvt.sim.libero.experts import EXPERTS
    from uvt.sim.libero.rollout import run_episode
    from uvt.sim.libero.suites import SUITES, get_task, suite_tasks
    from uvt.sim.runner import episode_seed

    suites = args.suites or list(SUITES)
    names = args.tasks or [t.name for s in suites for t in suite_tasks(s) if t.name in EXPERTS]
    missing = [n for n in names if n not in EXPERTS]
    if missing:
        raise SystemExit(f"no expert for {missing}; covered: {sorted(EXPERTS)}")
    out = Path(args.out)
    log = out.parent / f"{out.name}_episodes.jsonl"
    done = _load(log)
    meta = {"command": "python benchmarks/libero_experts.py " + " ".join(argv if argv is not None else sys.argv[1:]),
            "seed": args.seed, "episodes": args.episodes, "machine": platform.processor() or platform.machine(),
            "render": False}
    covered = [t.name for s in SUITES for t in suite_tasks(s) if t.name in EXPERTS]
    for name in names:
        task = get_task(name)
        todo = [i for i in range(args.episodes) if (name, i) not in done]
        if todo:
            raw = make_raw_env(task, render=False)
            try:
                for i in todo:
                    s = episode_seed(args.seed, name, i)
                    st = run_episode(raw, name, s)
                    rec = {"task": name, "index": i, "seed": s, "scene_seed": st.scene_seed, "success": st.success,
                           "steps": st.steps, "seconds": round(st.seconds, 3),
                           "time": time.strftime("%Y-%m-%dT%H:%M:%S")}
                    with log.open("a") as f:
                        f.write(json.dumps(rec) + "\n")
                    done[(name, i)] = rec
            finally:
                raw.close()
        done.update({k: v for k, v in _load(log).items() if k not in done})   # other processes' episodes too
        row = summarise(task, [done[(name, i)] for i in range(args.episodes)])
        # the table holds every covered task whose episodes are all in the log, not just this run's
        rows = [summarise(get_task(n), [done[(n, i)] for i in range(args.episodes)]) for n in covered
                if all((n, i) in done for i in range(args.episodes))]
        write_tables(out, rows, meta)
        print(f"{name}: {row['successes']}/{row['episodes']} mean steps {row['mean_steps']} "
              f"({row['seconds_per_episode']:.1f} s/episode)", flush=True)


if __name__ == "__main__":
    main()
