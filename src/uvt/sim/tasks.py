"""Task registry: every task the simulator benchmark knows, grouped into suites.

A task is data (``TaskSpec``): which robosuite environment, which robots, the language instruction
and its paraphrases, the horizon, how success and half-success are judged, and where its scripted
expert lives. Adding a task means calling ``register_task`` in a module listed in ``_TASK_MODULES``
(or your own module, imported before use); no loop anywhere needs editing.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

# Modules whose import registers tasks. Loaded lazily so that `import uvt.sim.tasks` stays cheap.
_TASK_MODULES = ("uvt.sim.tasks_single_arm", "uvt.sim.tasks_bimanual")

SuccessFn = Callable[[Any], bool]  # called with the robosuite env


def robosuite_success(env) -> bool:
    """robosuite's own judge."""
    return bool(env._check_success())


@dataclass(frozen=True)
class TaskSpec:
    name: str                      # unique, e.g. "Lift"
    suite: str                     # e.g. "single_arm"
    env_name: str                  # robosuite environment name
    robots: tuple[str, ...]        # e.g. ("Panda",) or ("Panda", "Panda")
    instruction: str
    paraphrases: tuple[str, ...]   # at least three, used by augmentation and the paraphrase perturbation
    horizon: int                   # max env steps of an episode (collection and evaluation)
    expert: str                    # "module:ClassName" of the scripted expert
    action_dim: int = 7
    env_kwargs: dict = field(default_factory=dict)   # extra robosuite.make kwargs (env_configuration, ...)
    success: SuccessFn = robosuite_success
    half_success: SuccessFn | None = None             # None: the task has full success only
    half_success_doc: str = ""                         # the precise definition, for docs and reports

    def __post_init__(self):
        if len(self.paraphrases) < 3:
            raise ValueError(f"task {self.name!r}: needs at least 3 paraphrases, got {len(self.paraphrases)}")
        if self.half_success is not None and not self.half_success_doc:
            raise ValueError(f"task {self.name!r}: a half-success predicate needs its definition in half_success_doc")

    @property
    def instructions(self) -> tuple[str, ...]:
        return (self.instruction, *self.paraphrases)

    def make_expert(self, env, rng):
        """Instantiate the scripted expert for a live env."""
        module, _, cls = self.expert.partition(":")
        return getattr(importlib.import_module(module), cls)(env, rng)


_REGISTRY: dict[str, TaskSpec] = {}
_loaded = False


def register_task(spec: TaskSpec) -> TaskSpec:
    if spec.name in _REGISTRY and _REGISTRY[spec.name] != spec:
        raise ValueError(f"task {spec.name!r} is already registered")
    _REGISTRY[spec.name] = spec
    return spec


def _load() -> None:
    global _loaded
    if not _loaded:
        _loaded = True
        for m in _TASK_MODULES:
            importlib.import_module(m)


def get_task(name: str) -> TaskSpec:
    _load()
    if name not in _REGISTRY:
        raise KeyError(f"unknown task {name!r}; registered: {sorted(_REGISTRY)}")
    return _REGISTRY[name]


def suites() -> dict[str, list[str]]:
    _load()
    out: dict[str, list[str]] = {}
    for spec in _REGISTRY.values():
        out.setdefault(spec.suite, []).append(spec.name)
    return out


def get_suite(name: str) -> list[TaskSpec]:
    s = suites()
    if name not in s:
        raise KeyError(f"unknown suite {name!r}; valid: {sorted(s)}")
    return [_REGISTRY[n] for n in s[name]]


def all_tasks() -> list[TaskSpec]:
    _load()
    return list(_REGISTRY.values())
