"""Demo collection: run each task's scripted expert through the runner and write robomimic HDF5 files.

    python -m uvt.sim.collect data=single_arm data.demos_per_task=50 [out_dir=...]

* Deterministic for a seed: attempt ``i`` of a task uses ``episode_seed(seed, task, i)`` whatever the
  worker count, and attempts are committed to the file strictly in index order until
  ``demos_per_task`` successes are in. So demo ``k`` of a file is the same episode for 1 or 16
  workers, and a resumed run continues exactly where the interrupted one stopped.
* Only successes become demos; failures are counted (``/data`` attrs ``attempts``, ``failures``).
* Kill-safe: ``uvt.data.hdf5.DemoWriter`` keeps finished attempts in ``<Task>.hdf5.part/`` and only
  renames the merged file onto ``<Task>.hdf5`` when it is complete.
* Workers are spawned processes (one per core by default), each with its own env and renderer.
"""

from __future__ import annotations

import json
import logging
import os
import sys
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path

import numpy as np

from uvt.sim.env import DEFAULT_CAMERAS
from uvt.sim.env import env_args as make_env_args
from uvt.sim.runner import EpisodeResult, episode_seed, expert_rng, rollout
from uvt.sim.tasks import TaskSpec, get_suite, get_task

log = logging.getLogger(__name__)

CONF_DIR = Path(__file__).resolve().parents[3] / "conf"


def default_workers() -> int:
    """One worker per core this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:  # not Linux
        return max(1, os.cpu_count() or 1)


RENDER_MODES = ("inline", "replay")
# A demo whose objects all start within this distance (m) of a benchmark's fixed evaluation initial
# state is refused: evaluation scenes stay held out (docs/libero.md).
HELD_OUT_TOL_M = 0.005


# -- one attempt (runs in a worker process, or in-process with workers=1) ------------------------
_WORKER_ENV = None
_WORKER_RENDERS = True


def _init_worker(task: str | TaskSpec, image_size: int, cameras: tuple[str, ...], controller: str, seed: int,
                 render: bool = True, render_mode: str = "standard") -> None:
    global _WORKER_ENV, _WORKER_RENDERS
    from uvt.sim.env import make_env

    # every worker builds the same model (construction seed), so an attempt's episode depends on its seed only
    _WORKER_ENV = make_env(task, image_size=image_size, cameras=cameras, render=render, controller=controller,
                           seed=seed, render_mode=render_mode if render else "standard")
    _WORKER_RENDERS = render


def _free_body_positions(env, states: np.ndarray) -> np.ndarray:
    """(N, bodies, 3) positions of the free bodies (the objects) in flattened states (time, qpos, qvel)."""
    m = env.raw.sim.model._model
    adr = [int(m.jnt_qposadr[j]) for j in range(m.njnt) if m.jnt_type[j] == 0]   # mjJNT_FREE
    qpos = np.asarray(states)[:, 1:1 + m.nq]
    return np.stack([qpos[:, a:a + 3] for a in adr], axis=1) if adr else np.zeros((len(qpos), 0, 3))


def held_out_distance(env, initial_state: np.ndarray) -> float:
    """How far (m) a demo's initial scene is from the nearest fixed evaluation initial state of its task:
    the largest object displacement to the closest such state (inf for a task without them)."""
    if env.task.init_states is None:
        return float("inf")
    bench = _free_body_positions(env, env.task.init_states())
    mine = _free_body_positions(env, np.asarray(initial_state)[None])[0]
    if bench.shape[1] == 0:
        return float("inf")
    return float(np.min(np.max(np.linalg.norm(bench - mine[None], axis=-1), axis=1)))


def _run_attempt(attempt: int, ep_seed: int) -> tuple[int, int, EpisodeResult]:
    env = _WORKER_ENV
    expert = env.task.make_expert(env, expert_rng(ep_seed))
    res = rollout(env, expert, max_steps=env.task.horizon, record=True, seed=ep_seed, record_images=_WORKER_RENDERS)
    if res.success and held_out_distance(env, res.initial_state) < HELD_OUT_TOL_M:
        log.warning("%s attempt %d: its scene is a benchmark evaluation initial state; not used as a demo",
                    env.task.name, attempt)
        res.success = False
    if not res.success:   # nothing of a failure is kept but its seed: do not ship the frames back
        res.actions = res.states = res.rewards = res.dones = None
        res.obs, res.model_file = {}, ""
    return attempt, ep_seed, res


# -- replay rendering: frames from the recorded states, in parallel, resumable --------------------------
def _render_shard(attempt: int, shard: str) -> tuple[int, dict[str, np.ndarray]]:
    """The camera frames of a recorded demo, rendered from its states in the worker's env."""
    import h5py

    env = _WORKER_ENV
    with h5py.File(shard, "r") as f:
        states = f["demo/states"][()]
    if states.shape[1] != env.sim_state().shape[0]:
        raise ValueError(f"{shard}: states have {states.shape[1]} values, the render env's scene has "
                         f"{env.sim_state().shape[0]}: the demo was recorded in another scene")
    frames = {k: np.empty((len(states), env.image_size, env.image_size, 3), np.uint8) for k in env.image_keys}
    for t, state in enumerate(states):
        env.set_sim_state(state)
        for k, img in zip(env.image_keys, env.render_images()):
            frames[k][t] = img.transpose(1, 2, 0)
    return attempt, frames


def render_frames(writer, spec: TaskSpec, image_size: int, cameras: tuple[str, ...], controller: str, seed: int,
                  workers: int, progress: bool = True, render_mode: str = "standard") -> int:
    """Render the frames of every demo of ``writer`` recorded without them; returns how many. Killed,
    it resumes with the demos still missing frames (each is written atomically)."""
    todo = writer.frames_missing()
    if not todo:
        return 0
    init_args = (spec.name if _registered(spec) else spec, int(image_size), tuple(cameras), controller, int(seed), True,
                 render_mode)
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), desc=f"render {spec.name}", unit="demo", dynamic_ncols=True)
    try:
        if workers == 1 or len(todo) == 1:
            _init_worker(*init_args)
            try:
                for attempt in todo:
                    writer.add_frames(*_render_shard(attempt, str(writer.shard(attempt))))
                    bar is not None and bar.update(1)
            finally:
                _WORKER_ENV.close()
        else:
            import multiprocessing as mp
            from concurrent.futures import ProcessPoolExecutor, as_completed

            with ProcessPoolExecutor(max_workers=min(workers, len(todo)), mp_context=mp.get_context("spawn"),
                                     initializer=_init_worker, initargs=init_args) as pool:
                futures = [pool.submit(_render_shard, a, str(writer.shard(a))) for a in todo]
                for fut in as_completed(futures):
                    writer.add_frames(*fut.result())
                    bar is not None and bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    return len(todo)


# -- collection ----------------------------------------------------------------------------------
def _check_existing(path: Path, env_args: dict, demos_per_task: int) -> None:
    import h5py

    with h5py.File(path, "r") as f:
        have = json.loads(f["data"].attrs["env_args"])
        n = len([k for k in f["data"] if k.startswith("demo_")])
    if have != env_args:
        raise ValueError(f"{path}: exists but was collected with different env settings; "
                         f"delete it or choose another out_dir (have {have.get('uvt')}, want {env_args.get('uvt')})")
    if n != demos_per_task:
        raise ValueError(f"{path}: exists with {n} demos, {demos_per_task} requested; delete it to collect again")


def collect_task(task: str | TaskSpec, out_dir: str | os.PathLike, demos_per_task: int = 50, image_size: int = 64,
                 cameras: Sequence[str] = DEFAULT_CAMERAS, seed: int = 0, workers: int | None = None,
                 train_fraction: float = 0.9, max_attempts: int | None = None, controller: str = "OSC_POSE",
                 progress: bool = True, stop_after: int | None = None, render: str = "inline",
                 render_mode: str = "standard") -> Path:
    """Collect ``demos_per_task`` successful expert demos of ``task`` into ``out_dir/<Task>.hdf5``.

    An existing finished file with the same settings is returned as is; a ``.part`` left by an
    interrupted run is resumed. ``max_attempts`` (default ``2 * demos_per_task + 20``) bounds the
    episodes tried before giving up with an error (the ``.part`` is kept). ``stop_after`` commits at
    most that many attempts in this call and returns without finalizing (for tests of resuming).
    ``render``: ``inline`` renders the frames while the expert acts; ``replay`` runs the experts
    physics-only and renders the frames from the recorded states afterwards, in parallel (the same
    pixels; for scenes where rendering dominates, LIBERO's, and where most attempts are kept).
    ``render_mode``: ``standard`` or ``lite`` (LIBERO's decimated meshes, recorded in the file's env_args).
    """
    if render not in RENDER_MODES:
        raise ValueError(f"render={render!r}; valid: {list(RENDER_MODES)}")
    from uvt.data.hdf5 import DemoWriter

    spec = get_task(task) if isinstance(task, str) else task
    _check_collectable([spec])
    if demos_per_task < 1:
        raise ValueError(f"demos_per_task must be >= 1, got {demos_per_task}")
    cameras = tuple(cameras)
    workers = default_workers() if workers is None else int(workers)
    if workers < 1:
        raise ValueError(f"workers must be >= 1 or None (one per core), got {workers}")
    max_attempts = 2 * demos_per_task + 20 if max_attempts is None else int(max_attempts)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{spec.name}.hdf5"
    env_args = make_env_args(spec, int(image_size), cameras, render=True, controller=controller, seed=seed,
                             render_mode=render_mode)
    if path.exists():
        _check_existing(path, env_args, demos_per_task)
        log.info("%s: already collected", path)
        return path

    writer = DemoWriter(path, task=spec.name, suite=spec.suite, instruction=spec.instruction,
                        env_args=env_args, resume=True)
    done = writer.done_attempts
    next_attempt = 0
    while next_attempt in done:
        next_attempt += 1
    if done and max(done) >= next_attempt:
        raise ValueError(f"{writer.part}: recorded attempts are not contiguous from 0; it was not written by "
                         f"collect_task; delete it to start over")
    committed_this_call = 0

    def commit(attempt: int, ep_seed: int, res: EpisodeResult) -> None:
        nonlocal committed_this_call
        if res.success:
            writer.add_demo(attempt, actions=res.actions, states=res.states, rewards=res.rewards, dones=res.dones,
                            obs=res.obs, model_file=res.model_file, seed=ep_seed, frames_later=render == "replay")
        else:
            writer.add_failure(attempt, ep_seed)
        committed_this_call += 1

    def finished() -> bool:
        return writer.num_demos >= demos_per_task or (stop_after is not None and committed_this_call >= stop_after)

    bar = _progress(spec.name, demos_per_task, writer.num_demos, progress)
    # workers look the task up by name (a registered spec pickles as its name); in-process takes the spec
    init_args = (spec, int(image_size), cameras, controller, int(seed), render == "inline", render_mode)
    try:
        if workers == 1:
            _init_worker(*init_args)
            try:
                while not finished():
                    _check_budget(spec, next_attempt, max_attempts, writer)
                    commit(*_run_attempt(next_attempt, episode_seed(seed, spec.name, next_attempt)))
                    next_attempt += 1
                    _update(bar, writer)
            finally:
                _WORKER_ENV.close()
        else:
            if _registered(spec):
                init_args = (spec.name, *init_args[1:])
            next_attempt = _collect_parallel(spec, seed, workers, init_args, next_attempt, max_attempts, writer,
                                             commit, finished, bar, demos_per_task)
    finally:
        if bar is not None:
            bar.close()
    if writer.num_demos < demos_per_task:
        writer.close()
        if stop_after is not None and committed_this_call >= stop_after:
            return writer.part
        _check_budget(spec, max_attempts, max_attempts, writer)
    render_frames(writer, spec, int(image_size), cameras, controller, int(seed), workers, progress, render_mode)
    return writer.finalize(train_fraction=train_fraction, split_seed=seed)


def _registered(spec: TaskSpec) -> bool:
    try:
        return get_task(spec.name) == spec
    except KeyError:
        return False


def _collect_parallel(spec, seed, workers, init_args, next_attempt, max_attempts, writer, commit, finished, bar,
                      demos_per_task) -> int:
    """Keep up to ``workers`` attempts in flight; commit results in attempt order (out-of-order ones
    wait). Never more in flight than successes still missing, so no worker runs an episode that
    cannot be used (the tail of a run would otherwise wait for it)."""
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    pending: dict[int, tuple[int, int, EpisodeResult]] = {}
    in_flight = set()
    to_commit = next_attempt
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=mp.get_context("spawn"),
                               initializer=_init_worker, initargs=init_args)
    try:
        while not finished():
            missing = demos_per_task - writer.num_demos - sum(r.success for _, _, r in pending.values())
            while len(in_flight) < min(workers, max(missing, 1)):
                _check_budget(spec, next_attempt, max_attempts, writer, in_flight)
                if next_attempt >= max_attempts:
                    break
                in_flight.add(pool.submit(_run_attempt, next_attempt, episode_seed(seed, spec.name, next_attempt)))
                next_attempt += 1
            if not in_flight:
                break
            done, in_flight = wait(in_flight, return_when=FIRST_COMPLETED)
            for fut in done:
                attempt, ep_seed, res = fut.result()
                pending[attempt] = (attempt, ep_seed, res)
            while to_commit in pending and not finished():
                commit(*pending.pop(to_commit))
                to_commit += 1
                _update(bar, writer)
    finally:
        # queued attempts are dropped; one still running (only after stop_after or an error) is waited for
        pool.shutdown(wait=True, cancel_futures=True)
    return to_commit


def _check_budget(spec, attempt, max_attempts, writer, in_flight=()) -> None:
    if attempt >= max_attempts and not in_flight:
        writer.close()
        raise RuntimeError(f"{spec.name}: only {writer.num_demos} successful demos in {max_attempts} attempts; "
                           f"the expert {spec.expert} fails too often (raise max_attempts or fix the expert). "
                           f"Progress is kept in {writer.part}")


def _progress(task: str, total: int, initial: int, enabled: bool):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc=f"collect {task}", unit="demo", dynamic_ncols=True)


def _update(bar, writer) -> None:
    if bar is not None:
        bar.n = writer.num_demos
        bar.set_postfix(attempts=len(writer.done_attempts), failures=writer.num_failures, refresh=False)
        bar.refresh()


def collect_suite(suite: str, out_dir: str | os.PathLike, tasks: Iterable[str] | None = None, **kwargs) -> list[Path]:
    """``collect_task`` for every task of ``suite`` (or the listed ``tasks``, which must belong to it)."""
    specs = get_suite(suite)
    if tasks is not None:
        names = {s.name for s in specs}
        tasks = list(tasks)
        unknown = [t for t in tasks if t not in names]
        if unknown:
            raise KeyError(f"tasks {unknown} are not in suite {suite!r}; valid: {sorted(names)}")
        specs = [s for s in specs if s.name in tasks]
    _check_collectable(specs)   # before any task is collected
    return [collect_task(s, out_dir, **kwargs) for s in specs]


def _check_collectable(specs: Iterable[TaskSpec]) -> None:
    """Refuse evaluation-only tasks (LIBERO-PRO's perturbed suites): no demo is ever collected on them."""
    refused = [s for s in specs if s.evaluation_only]
    if refused:
        s = refused[0]
        raise ValueError(f"{len(refused)} task(s) of suite {s.suite!r} are for evaluation only, e.g. {s.name!r}: "
                         f"{s.evaluation_only}")


def collect_data(data_cfg: Mapping, out_dir: str | os.PathLike, progress: bool = True) -> list[Path]:
    """Collect what a ``conf/data/*.yaml`` group describes (keys: suite, tasks, demos_per_task,
    image_size, cameras, seed, workers, train_fraction)."""
    missing = [k for k in ("suite", "demos_per_task", "image_size", "cameras", "seed") if k not in data_cfg]
    if missing:
        raise KeyError(f"data config is missing {missing}")
    tasks = data_cfg.get("tasks")
    return collect_suite(
        str(data_cfg["suite"]), out_dir, tasks=list(tasks) if tasks is not None else None,
        demos_per_task=int(data_cfg["demos_per_task"]), image_size=int(data_cfg["image_size"]),
        cameras=tuple(data_cfg["cameras"]), seed=int(data_cfg["seed"]),
        workers=None if data_cfg.get("workers") is None else int(data_cfg["workers"]),
        train_fraction=float(data_cfg.get("train_fraction", 0.9)), progress=progress,
        render=str(data_cfg.get("render") or "inline"), render_mode=str(data_cfg.get("render_mode") or "standard"))


def main(argv: Sequence[str] | None = None) -> list[Path]:
    from hydra import compose, initialize_config_dir
    from omegaconf import OmegaConf

    from uvt.core.config import to_plain

    overrides = list(sys.argv[1:] if argv is None else argv)
    if not (CONF_DIR / "collect.yaml").exists():
        raise FileNotFoundError(f"{CONF_DIR / 'collect.yaml'} not found (run from a source checkout)")
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = compose(config_name="collect", overrides=overrides)
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    print(OmegaConf.to_yaml(cfg.data), end="")
    paths = collect_data(to_plain(cfg.data), cfg.out_dir, progress=cfg.progress)
    for p in paths:
        print(p)
    return paths


if __name__ == "__main__":
    main()
