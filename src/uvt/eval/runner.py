"""Rollout evaluation: run a policy on a task list in parallel robosuite workers and score it.

``run(policy, "single_arm", 20)`` evaluates a policy object (anything with ``reset()`` and
``predict_action(obs) -> (B, k, d)``, a ``VLAModule`` for one) living in this process: each worker
(``uvt.sim.vector_env``) steps one episode, the observations of every worker that needs an action
are stacked into one ``predict_action`` call, and the chunks go back. Workers advance in lock step
(the parent waits for all of them before the next batch), so a run is deterministic for a given
worker count, even for a sampling policy. ``run("expert", ...)`` instead builds each task's scripted
expert inside the worker (it reads the live sim), which checks the runner itself.

Trial ``i`` of a task always uses the scene ``episode_seed(seed, task, i)``, so two policies see the
same episodes whatever the worker count. ``run_config`` maps a ``conf/eval/*.yaml`` node onto ``run``;
``evaluate_checkpoint`` is the standalone command's body (``eval.py``).
"""

from __future__ import annotations

import logging
import time
from collections import Counter, deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from uvt.core.config import to_plain
from uvt.core.protocols import is_policy, require_policy
from uvt.eval.metrics import NO_PERTURBATION, EpisodeRecord, EvalResults
from uvt.eval.video import FPS, write_video
from uvt.sim.env import DEFAULT_CAMERAS
from uvt.sim.episode import fit_actions
from uvt.sim.runner import episode_seed
from uvt.sim.tasks import TaskSpec, get_suite, get_task, suite_names
from uvt.sim.vector_env import EnvSpec, EpisodeRequest, VectorEnv

log = logging.getLogger(__name__)

ACT_DECAY = 0.01          # ACT's temporal-ensemble weight exp(-m * i), i = 0 for the oldest prediction
MAX_REPEATED_ERRORS = 3   # the same worker exception this often means a broken setup: stop, do not score 0 %


# -- inputs ----------------------------------------------------------------------------------------
def resolve_tasks(suite_or_tasks: str | TaskSpec | Sequence[str | TaskSpec]) -> list[TaskSpec]:
    """A suite name, a task name, a TaskSpec, or a list of task names/specs."""
    if isinstance(suite_or_tasks, TaskSpec):
        return [suite_or_tasks]
    if isinstance(suite_or_tasks, str):
        if suite_or_tasks in suite_names():
            return get_suite(suite_or_tasks)
        try:
            return [get_task(suite_or_tasks)]
        except KeyError:
            raise KeyError(f"{suite_or_tasks!r} is neither a suite ({suite_names()}) "
                           f"nor a registered task") from None
    tasks = [t if isinstance(t, TaskSpec) else get_task(t) for t in suite_or_tasks]
    if not tasks:
        raise ValueError("no tasks to evaluate")
    names = [t.name for t in tasks]
    if len(set(names)) != len(names):
        raise ValueError(f"tasks listed twice: {sorted(n for n, c in Counter(names).items() if c > 1)}")
    return tasks


def _is_single(cfg: Mapping) -> bool:
    return any(k in cfg for k in ("kind", "_target_", "compose"))


def resolve_perturbations(perturbation: Any) -> list[tuple[str, dict | None]]:
    """``[(name, config)]`` from None (the unperturbed run, named "none"), one config (named by its
    kind), ``{name: config or None}``, or a list of configs. Each config is built once here so that a
    bad one fails before any worker starts."""
    from uvt.sim.perturb import Perturbation, build_perturbation

    perturbation = to_plain(perturbation)
    if perturbation is None:
        return [(NO_PERTURBATION, None)]
    if isinstance(perturbation, Perturbation):
        raise TypeError("pass perturbations as configs ({'kind': ..., 'strength': ...} or a _target_ node), not "
                        "objects: every worker process builds its own")
    if isinstance(perturbation, Mapping) and _is_single(perturbation):
        items = [(None, perturbation)]
    elif isinstance(perturbation, Mapping):
        items = list(perturbation.items())
    elif isinstance(perturbation, Sequence) and not isinstance(perturbation, str):
        items = [(None, c) for c in perturbation]
    else:
        raise TypeError(f"perturbation must be None, a config, a {{name: config}} mapping or a list of configs, "
                        f"got {type(perturbation).__name__}")
    out, seen = [], set()
    for name, cfg in items:
        if cfg is not None and not isinstance(cfg, Mapping):
            raise TypeError(f"perturbation {name!r}: config must be a mapping or null, got {cfg!r}")
        built = build_perturbation(cfg)
        if name is None:
            name = built.kind if cfg is not None else NO_PERTURBATION
            if name in seen:
                name = f"{built.kind}@{built.strength:g}"
        if name in seen:
            raise ValueError(f"perturbation name {name!r} appears twice; name them with a mapping")
        seen.add(name)
        out.append((str(name), None if cfg is None else dict(cfg)))
    return out


def check_policy_io(policy: Any, image_size: int, cameras: Sequence[str]) -> None:
    """Fail clearly when the rendered views cannot be what the policy was trained on (a policy
    exposing ``image_hw``/``num_views``, like ``VLAModule``)."""
    hw = getattr(policy, "image_hw", None)
    if hw is not None and tuple(int(x) for x in hw) != (int(image_size), int(image_size)):
        raise ValueError(f"the policy takes {tuple(hw)} images but the evaluation renders {image_size}x{image_size}: "
                         f"set eval.image_size to the training data's (or null to use the policy's)")
    nv = getattr(policy, "num_views", None)
    if nv is not None and int(nv) != len(cameras):
        raise ValueError(f"the policy takes {nv} views but the evaluation renders {len(cameras)} cameras "
                         f"{list(cameras)}: set eval.cameras to the training data's cameras")


def policy_image_size(policy: Any, image_size: int | None) -> int:
    """``image_size``, or the policy's own (square) size when None."""
    if image_size is not None:
        return int(image_size)
    hw = getattr(policy, "image_hw", None)
    if hw is None:
        return 64
    if hw[0] != hw[1]:
        raise ValueError(f"the policy takes {tuple(hw)} images; robosuite cameras here render square images only")
    return int(hw[0])


# -- episode bookkeeping ------------------------------------------------------------------------------
@dataclass
class _Trial:
    task: TaskSpec
    index: int
    seed: int
    perturbation: str
    perturbation_cfg: dict | None


@dataclass
class _Slot:
    trial: _Trial
    steps: int = 0
    used_s: float = 0.0          # worker time spent on this episode (the timeout budget)
    obs: dict | None = None
    instruction: str = ""
    chunks: list = field(default_factory=list)   # temporal ensembling: (start step, (k, d) chunk)

    def plan(self, chunk: np.ndarray, execute_steps: int | None, decay: float | None) -> np.ndarray:
        """The actions to execute before the next query, from the newest chunk (k, d)."""
        k = chunk.shape[0]
        if decay is None:
            return chunk[: k if execute_steps is None else min(execute_steps, k)]
        t = self.steps
        self.chunks = [(t0, c) for t0, c in self.chunks if t0 + len(c) > t] + [(t, chunk)]
        out = []
        for s in range(t, t + min(execute_steps or 1, k)):
            preds = np.stack([c[s - t0] for t0, c in self.chunks if t0 <= s < t0 + len(c)])   # oldest first
            w = np.exp(-decay * np.arange(len(preds)))
            out.append((w[:, None] * preds).sum(0) / w.sum())
        return np.stack(out)


def _policy_kind(policy: Any) -> tuple[Any, Any]:
    """(parent policy, local policy spec): exactly one is not None."""
    if isinstance(policy, str):
        if policy != "expert":
            raise ValueError(f"policy string must be 'expert' (the tasks' scripted experts), got {policy!r}")
        return None, "expert"
    if is_policy(policy):
        return policy, None
    if callable(getattr(policy, "predict_action", None)) and not isinstance(policy, type):
        require_policy(policy)   # names what the policy protocol misses
    if callable(policy):
        return None, policy   # a factory(env, seed) -> policy, called inside each worker
    raise TypeError(f"policy must have predict_action/reset, be 'expert', or be a factory(env, seed); "
                    f"got {type(policy).__name__}")


# -- the run -------------------------------------------------------------------------------------
def run(policy: Any, suite_or_tasks: str | TaskSpec | Sequence[str | TaskSpec], trials_per_task: int, *,
        seed: int = 0, workers: int | VectorEnv | None = None, max_steps: int | None = None,
        execute_steps: int | None = None,
        temporal_ensemble: bool = False, ensemble_decay: float = ACT_DECAY, image_size: int | None = 64,
        cameras: Sequence[str] = DEFAULT_CAMERAS, perturbation: Any = None, video_dir: str | Path | None = None,
        episode_timeout_s: float = 600.0, progress: bool = True, env_seed: int = 0,
        controller: str = "OSC_POSE", render_mode: str = "standard") -> EvalResults:
    """Evaluate ``policy`` on ``trials_per_task`` episodes of every task (and every perturbation).

    policy: a policy object (``reset``, ``predict_action``), ``"expert"``, or a picklable
        ``factory(env, seed) -> policy`` run inside each worker.
    workers: worker processes (None: one per core; 0: in-process, no crash isolation or timeout), or
        a live ``VectorEnv`` to reuse (its envs stay built; it must render what this run asks for;
        the caller closes it).
    max_steps: episode length cap (None: each task's horizon).
    execute_steps: actions executed per predicted chunk before replanning (None: the whole chunk;
        1 with ``temporal_ensemble``).
    temporal_ensemble: ACT's ensembling; the action for step t is the mean of every stored
        prediction for t, weighted exp(-ensemble_decay * i), i = 0 for the oldest.
    image_size: rendered H = W (None: the policy's ``image_hw``); cameras: rendered views, in the
        policy's view order. env_seed: the env construction seed (collection's ``data.seed``).
    perturbation: see ``resolve_perturbations``; each one is evaluated on every trial.
    video_dir: when set, trial 0 of every task (and perturbation) is saved as an mp4 there.
    episode_timeout_s: worker time allowed per episode (env building included, the parent's
        inference excluded); past it the worker is killed and the episode is ``worker_timeout``.
    """
    parent_policy, local_policy = _policy_kind(policy)
    tasks = resolve_tasks(suite_or_tasks)
    if trials_per_task < 1:
        raise ValueError(f"trials_per_task must be >= 1, got {trials_per_task}")
    if max_steps is not None and max_steps < 1:
        raise ValueError(f"max_steps must be >= 1 or None (the task horizon), got {max_steps}")
    if execute_steps is not None and execute_steps < 1:
        raise ValueError(f"execute_steps must be >= 1 or None (the whole chunk), got {execute_steps}")
    if episode_timeout_s <= 0:
        raise ValueError(f"episode_timeout_s must be > 0, got {episode_timeout_s}")
    for t in tasks:
        if t.init_states is not None and trials_per_task > (n := len(t.init_states())):
            raise ValueError(f"task {t.name!r} has {n} fixed initial states (trial i starts from state i); "
                             f"trials_per_task={trials_per_task} asks for more")
    cameras = tuple(cameras)
    image_size = policy_image_size(parent_policy, image_size)
    if parent_policy is not None:
        check_policy_io(parent_policy, image_size, cameras)
    decay = (float(ensemble_decay) if temporal_ensemble else None)
    spec = EnvSpec(image_size=image_size, cameras=cameras, controller=controller, env_seed=int(env_seed),
                   render_mode=str(render_mode))
    if isinstance(workers, VectorEnv) and workers.spec != spec:
        raise ValueError(f"the VectorEnv passed as workers builds {workers.spec}, this run needs {spec}")
    if workers is None:
        from uvt.sim.collect import default_workers

        workers = default_workers()
    perts = resolve_perturbations(perturbation)
    trials = [_Trial(t, i, episode_seed(seed, t.name, i), pname, pcfg)
              for pname, pcfg in perts for t in tasks for i in range(int(trials_per_task))]
    video_dir = None if video_dir is None else Path(video_dir)

    loop = _Loop(parent_policy, local_policy, trials, spec, workers, max_steps, execute_steps, decay,
                 float(episode_timeout_s), video_dir, progress)
    return loop.run()


class _Loop:
    """The scheduler of ``run``: assign trials to free workers, batch the policy, collect results."""

    def __init__(self, policy, local_policy, trials, spec, workers, max_steps, execute_steps, decay, timeout_s,
                 video_dir, progress):
        self.policy, self.local = policy, local_policy
        self.trials, self.spec, self.workers = trials, spec, workers
        self.max_steps, self.execute_steps, self.decay = max_steps, execute_steps, decay
        self.timeout_s, self.video_dir, self.progress = timeout_s, video_dir, progress
        self.order = {id(t): n for n, t in enumerate(trials)}
        self.records: list[tuple[int, EpisodeRecord]] = []   # (trial order, record)
        self.videos: dict[str, str] = {}
        self.errors: Counter = Counter()
        self.policy_s = 0.0
        self.env_steps = 0

    def request(self, tr: _Trial) -> EpisodeRequest:
        # a benchmark with fixed initial states (LIBERO): trial i starts from state i, as published numbers do
        init = tr.index if tr.task.init_states is not None else None
        return EpisodeRequest(task=tr.task.name, seed=tr.seed,
                              max_steps=tr.task.horizon if self.max_steps is None else int(self.max_steps),
                              perturbation=tr.perturbation, perturbation_cfg=tr.perturbation_cfg,
                              video=self.video_dir is not None and tr.index == 0,
                              local_policy=self.local, execute_steps=self.execute_steps, init_state=init)

    def run(self) -> EvalResults:
        t0 = time.monotonic()
        bar = _progress(len(self.trials), self.progress)
        own = not isinstance(self.workers, VectorEnv)
        # no more processes than trials; 0 stays 0 (in-process)
        venv = VectorEnv(min(int(self.workers), len(self.trials)), self.spec) if own else self.workers
        restarts0 = venv.restarts()
        try:
            self._prepare(venv)
            ready_s = time.monotonic() - t0
            self._schedule(venv, bar)
        finally:
            if own:
                venv.close()
            if bar is not None:
                bar.close()
        records = [r for _, r in sorted(self.records, key=lambda x: x[0])]
        wall = time.monotonic() - t0
        timing = {"wall_s": wall, "ready_s": ready_s, "policy_s": self.policy_s, "env_steps": float(self.env_steps),
                  "workers": float(len(venv)), "restarts": float(venv.restarts() - restarts0),
                  "steps_per_s": self.env_steps / max(wall - ready_s, 1e-9)}
        return EvalResults(records, self.videos, timing)

    def _prepare(self, venv: VectorEnv) -> None:
        """Start every worker and build its first task's env before the clock of any episode runs."""
        # slot i starts with trial i: build that task's env (spare slots of a reused VectorEnv: the last one)
        first = [self.trials[min(i, len(self.trials) - 1)].task.name for i in range(len(venv))]
        for i in range(len(venv)):
            venv.submit(i, "prepare", first[i])
        deadline = time.monotonic() + self.timeout_s
        for i, r in sorted(venv.wait(range(len(venv)), {i: deadline for i in range(len(venv))}).items()):
            if r.status != "ok":
                raise RuntimeError(f"env worker {i} failed to start ({r.status}) building {first[i]!r}:\n{r.payload}")

    def _schedule(self, venv: VectorEnv, bar) -> None:
        queue = deque(self.trials)
        slots: dict[int, _Slot] = {}
        while queue or slots:
            for i in range(len(venv)):
                if i not in slots and queue:
                    tr = queue.popleft()
                    slots[i] = _Slot(tr)
                    venv.submit(i, "reset" if self.local is None else "episode", self.request(tr))
            now = time.monotonic()
            deadlines = {i: now + self.timeout_s - s.used_s for i, s in slots.items()}
            replies = venv.wait(sorted(slots), deadlines, return_when="all" if self.local is None else "any")
            need = []
            for i in sorted(replies):
                s, r = slots[i], replies[i]
                s.used_s += r.elapsed_s
                if r.status == "ok":
                    self.env_steps += r.payload["steps"] - s.steps
                    s.steps, s.instruction = r.payload["steps"], r.payload["instruction"]
                    if not r.payload["done"]:
                        s.obs = r.payload["obs"]
                        need.append(i)
                        continue
                    self._finish(s, r.payload["result"], r.payload.get("frames"))
                else:
                    self._fail(s, r)
                del slots[i]
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(success=f"{np.mean([e.score for _, e in self.records]):.2f}", refresh=False)
            if need:
                self._act(venv, [(i, slots[i]) for i in need])

    def _act(self, venv: VectorEnv, need: list[tuple[int, _Slot]]) -> None:
        """One predict_action per group of same-shaped observations (tasks of a suite may differ)."""
        if any(s.steps == 0 for _, s in need):
            self.policy.reset()   # as the single-env runner does at every episode start
        groups: dict[tuple, list[tuple[int, _Slot]]] = {}
        for i, s in need:
            groups.setdefault((s.obs["images"].shape, s.obs["proprio"].shape), []).append((i, s))
        for group in groups.values():
            batch = {"images": np.stack([s.obs["images"] for _, s in group]),
                     "proprio": np.stack([s.obs["proprio"] for _, s in group]).astype(np.float32),
                     "instruction": [s.instruction for _, s in group]}
            t = time.monotonic()
            chunks = np.asarray(self.policy.predict_action(batch))
            self.policy_s += time.monotonic() - t
            if chunks.ndim != 3 or chunks.shape[0] != len(group) or chunks.shape[1] < 1:
                raise ValueError(f"policy.predict_action must return (B={len(group)}, k, d) chunks, got {chunks.shape}")
            for (i, s), chunk in zip(group, chunks):
                chunk = fit_actions(chunk, s.trial.task.action_dim, s.trial.task.name)
                venv.submit(i, "step", s.plan(chunk, self.execute_steps, self.decay))

    def _record(self, s: _Slot, **kw) -> None:
        tr = s.trial
        rec = EpisodeRecord(task=tr.task.name, suite=tr.task.suite, index=tr.index, seed=tr.seed,
                            perturbation=tr.perturbation, wall_s=s.used_s, **kw)
        self.records.append((self.order[id(tr)], rec))

    def _finish(self, s: _Slot, res: dict, frames) -> None:
        self._record(s, success=res["success"], half_success=res["half_success"], steps=res["steps"],
                     reason=res["reason"], instruction=res["instruction"])
        if frames is not None and self.video_dir is not None and len(frames):
            tr = s.trial
            sub = self.video_dir if tr.perturbation == NO_PERTURBATION else self.video_dir / tr.perturbation
            path = write_video(frames, sub / f"{tr.task.name}.mp4", fps=FPS)
            self.videos[f"{tr.perturbation}/{tr.task.name}"] = str(path)

    def _fail(self, s: _Slot, r) -> None:
        reason = "worker_timeout" if r.status == "timeout" else "worker_crash"
        msg = str(r.payload)
        log.warning("%s trial %d (%s): %s: %s", s.trial.task.name, s.trial.index, s.trial.perturbation, reason,
                    msg.strip().splitlines()[-1] if msg.strip() else "")
        self._record(s, success=False, half_success=False, steps=s.steps, reason=reason,
                     instruction=s.instruction, error=msg)
        if r.status == "error":
            last = msg.strip().splitlines()[-1] if msg.strip() else msg
            self.errors[last] += 1
            if self.errors[last] >= MAX_REPEATED_ERRORS:
                raise RuntimeError(f"env workers failed {self.errors[last]} times with the same error; the setup is "
                                   f"broken, not one episode:\n{msg}")


def _progress(total: int, enabled: bool):
    if not enabled:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc="eval", unit="ep", dynamic_ncols=True)


# -- config glue -------------------------------------------------------------------------------------
RUN_KEYS = ("suite", "tasks", "trials_per_task", "seed", "workers", "max_steps", "execute_steps",
            "temporal_ensemble", "ensemble_decay", "image_size", "cameras", "env_seed", "controller",
            "perturbations", "video", "episode_timeout_s", "progress", "render_mode")
CALLBACK_KEYS = ("enabled", "name", "every_steps", "at_end", "fast_dev_max_steps")


def config_tasks(cfg: Mapping) -> list[TaskSpec]:
    """The tasks an eval config names: ``suite``, narrowed to ``tasks`` when given."""
    if cfg.get("suite") is None and not cfg.get("tasks"):
        raise KeyError("eval config needs `suite` (and optionally `tasks`)")
    if cfg.get("suite") is None:
        return resolve_tasks(list(cfg["tasks"]))
    specs = resolve_tasks(str(cfg["suite"]))
    if cfg.get("tasks") is None:
        return specs
    names = {s.name for s in specs}
    wanted = [str(t) for t in cfg["tasks"]]
    unknown = [t for t in wanted if t not in names]
    if unknown:
        raise KeyError(f"eval tasks {unknown} are not in suite {cfg['suite']!r}; valid: {sorted(names)}")
    return [get_task(t) for t in wanted]


def run_kwargs(cfg: Mapping) -> dict:
    """``run`` keyword arguments from an eval config (unknown keys are an error: typos fail loudly)."""
    cfg = dict(to_plain(cfg))
    unknown = sorted(set(cfg) - set(RUN_KEYS) - set(CALLBACK_KEYS))
    if unknown:
        raise KeyError(f"unknown eval config keys {unknown}; valid: {sorted(RUN_KEYS + CALLBACK_KEYS)}")
    kw: dict[str, Any] = {"trials_per_task": int(cfg.get("trials_per_task", 20))}
    for k in ("seed", "workers", "max_steps", "execute_steps", "image_size", "env_seed"):
        if cfg.get(k) is not None:
            kw[k] = int(cfg[k])
    if "workers" in cfg and cfg["workers"] is None:
        kw["workers"] = None
    if "image_size" in cfg and cfg["image_size"] is None:
        kw["image_size"] = None
    for k, cast in (("temporal_ensemble", bool), ("ensemble_decay", float), ("episode_timeout_s", float),
                    ("progress", bool), ("controller", str), ("render_mode", str)):
        if cfg.get(k) is not None:
            kw[k] = cast(cfg[k])
    if cfg.get("cameras") is not None:
        kw["cameras"] = tuple(cfg["cameras"])
    kw["perturbation"] = cfg.get("perturbations")
    return kw


def run_config(policy: Any, cfg: Mapping, video_dir: str | Path | None = None, **overrides) -> EvalResults:
    """Evaluate as the eval config says (``conf/eval/*.yaml``). Videos go to ``video_dir`` when the
    config's ``video`` is true; ``overrides`` replace ``run`` arguments (``tasks`` replaces the task
    list; the callback's fast_dev_run uses them)."""
    cfg = dict(to_plain(cfg))
    kw = run_kwargs(cfg)
    kw.update(overrides)
    tasks = kw.pop("tasks") if "tasks" in kw else config_tasks(cfg)
    return run(policy, tasks, video_dir=video_dir if cfg.get("video", True) else None, **kw)


def evaluate_checkpoint(ckpt_path: str | Path, cfg: Mapping, output_dir: str | Path,
                        device: str = "auto") -> EvalResults:
    """Load a checkpoint with ``uvt.policy.build.load_policy``, evaluate it as ``cfg`` says and write
    ``results.md``, ``results.csv``, ``results_episodes.csv`` and ``videos/`` under ``output_dir``.
    ``image_size: null`` takes the policy's; a set one, or cameras that do not match its views, fail."""
    import torch

    from uvt.policy.build import load_policy

    ckpt_path = Path(ckpt_path)
    if not ckpt_path.is_file():
        raise FileNotFoundError(f"checkpoint {ckpt_path} not found")
    module = load_policy(ckpt_path)
    dev = ("cuda" if torch.cuda.is_available() else "cpu") if device == "auto" else device
    module = module.to(dev).eval()
    out = Path(output_dir)
    with torch.inference_mode():
        res = run_config(module, cfg, video_dir=out / "videos")
    res.write(out, "results")
    return res
