"""Run a scripted expert on a LIBERO task under the standard protocol, from a seeded fresh scene.

An episode: ``settled_reset(raw, seed)`` (a freshly sampled scene, never a benchmark init state,
and the protocol's ``NUM_WAIT_STEPS`` no-op steps; a scene whose objects did not settle in place is
redrawn), then expert steps until the BDDL goal holds. The step
budget counts the wait steps: success must come within ``max_steps`` env steps in all (the
suite's protocol limit), which is stricter than the protocol's "wait, then max_steps".
"""

from __future__ import annotations

import importlib
import time
from dataclasses import dataclass

import numpy as np

from uvt.sim.libero.env import check_success, settled_reset
from uvt.sim.libero.suites import NUM_WAIT_STEPS, get_task


@dataclass
class EpisodeStats:
    seed: int           # the episode's seed
    scene_seed: int     # the seed of the scene it ran on (differs when a scene had to be redrawn)
    success: bool
    steps: int          # env steps including the wait steps (at success, or the budget)
    seconds: float


class RawHolder:
    """The smallest env an expert accepts: ``.raw`` is the robosuite env."""

    def __init__(self, raw):
        self.raw = raw


def expert_class(task: str):
    """The expert class of a task (of a LIBERO-PRO task: its base task's; it reads the perturbed goal)."""
    from uvt.sim.libero.experts import EXPERTS

    name = get_task(task).benchmark_name or get_task(task).name
    if name not in EXPERTS:
        raise KeyError(f"no scripted expert for LIBERO task {task!r}; covered: {sorted(EXPERTS)}")
    module, _, cls = EXPERTS[name].partition(":")
    return getattr(importlib.import_module(module), cls)


def run_episode(raw, task: str, seed: int, max_steps: int | None = None) -> EpisodeStats:
    """One expert episode on ``raw`` (built for ``task``, e.g. by ``make_raw_env(task, render=False)``)."""
    t = get_task(task)
    max_steps = t.max_steps if max_steps is None else int(max_steps)
    t0 = time.perf_counter()
    _, scene_seed = settled_reset(raw, seed)
    expert = expert_class(t.name)(RawHolder(raw), np.random.default_rng([int(seed), 1]))
    steps = NUM_WAIT_STEPS
    while steps < max_steps:
        raw.step(expert.predict_action(None)[0, 0])
        steps += 1
        if check_success(raw):
            return EpisodeStats(int(seed), scene_seed, True, steps, time.perf_counter() - t0)
    return EpisodeStats(int(seed), scene_seed, False, steps, time.perf_counter() - t0)
