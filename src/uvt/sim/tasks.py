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
# Suites registered on first use by a module that needs an optional install (LIBERO: the `libero` extra).
LIBERO_SUITES = ("libero_spatial", "libero_object", "libero_goal", "libero_10", "libero_90")
# LIBERO-PRO's perturbed copies of four of them (evaluation only; uvt.sim.tasks_liberopro), and per base
# suite a group of the base suite and its four perturbed ones: one evaluation gives the robustness table.
LIBERO_PRO_BASES = ("libero_spatial", "libero_object", "libero_goal", "libero_10")
LIBERO_PRO_PERTURBATIONS = ("swap", "object", "lan", "task")
LIBERO_PRO_SUITES = tuple(f"{b}_{p}" for b in LIBERO_PRO_BASES for p in LIBERO_PRO_PERTURBATIONS)
SUITE_GROUPS = {f"{b}_pro": (b, *(f"{b}_{p}" for p in LIBERO_PRO_PERTURBATIONS)) for b in LIBERO_PRO_BASES}
_SUITE_MODULES = {**{s: "uvt.sim.tasks_libero" for s in LIBERO_SUITES},
                  **{s: "uvt.sim.tasks_liberopro" for s in LIBERO_PRO_SUITES}}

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
    # The evaluation protocol beyond the horizon (LIBERO's: 10 no-op steps, then 50 fixed initial states).
    wait_steps: int = 0                                # no-op steps before the policy acts; not counted or judged
    noop: tuple[float, ...] | None = None              # the wait action (None: zeros)
    init_states: Callable[[], Any] | None = None       # () -> (N, S) fixed initial states; trial i uses state i
    # (raw env, state) -> raw obs: how a fixed initial state is applied (None: set the state and forward)
    apply_init_state: Callable[[Any, Any], dict] | None = None
    # (raw env, seed) -> raw obs: how a seed draws a scene (None: reseed env.rng, reset). LIBERO redraws
    # scenes whose objects were placed overlapping and do not settle in place.
    scene_reset: Callable[[Any, int | None], dict] | None = None
    # How the env is built: None is robosuite.make(env_name, ...); else
    # builder(spec, image_size=, cameras=, render=, seed=, controller=) -> a robosuite env without camera obs.
    builder: Callable[..., Any] | None = None
    mirror_images: bool = False                        # frames flipped left-right (LIBERO's convention, docs/libero.md)
    evaluation_only: str = ""                          # why no demo may be collected on it ("": collectable)

    def __post_init__(self):
        if len(self.paraphrases) < 3:
            raise ValueError(f"task {self.name!r}: needs at least 3 paraphrases, got {len(self.paraphrases)}")
        if self.half_success is not None and not self.half_success_doc:
            raise ValueError(f"task {self.name!r}: a half-success predicate needs its definition in half_success_doc")

    @property
    def instructions(self) -> tuple[str, ...]:
        return (self.instruction, *self.paraphrases)

    def noop_action(self, action_dim: int):
        import numpy as np

        a = np.zeros(action_dim) if self.noop is None else np.asarray(self.noop, dtype=np.float64)
        if a.shape != (action_dim,):
            raise ValueError(f"task {self.name!r}: noop has {a.shape[0]} values, the env takes {action_dim}")
        return a

    def init_state(self, index: int):
        """Fixed initial state ``index`` (a flattened MuJoCo state) of a task that has them."""
        if self.init_states is None:
            raise ValueError(f"task {self.name!r} has no fixed initial states; its scenes are sampled from seeds")
        states = self.init_states()
        if not 0 <= int(index) < len(states):
            raise IndexError(f"task {self.name!r}: init state {index} requested, it has {len(states)} "
                             f"(0..{len(states) - 1})")
        return states[int(index)]

    def make_expert(self, env, rng):
        """Instantiate the scripted expert for a live env."""
        if not self.expert:
            raise ValueError(f"task {self.name!r} ({self.suite}) has no scripted expert: its demos cannot be "
                             f"collected here (use your own demos: data.demos_dir)")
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


def _load_suite_module(module: str, required: bool) -> bool:
    """Import a suite module (it registers its tasks). ``required``: an ImportError (the optional
    install is missing) propagates with its message naming the fix; else it is a quiet False."""
    try:
        importlib.import_module(module)
        return True
    except ImportError:
        if required:
            raise
        return False


def get_task(name: str) -> TaskSpec:
    _load()
    if name not in _REGISTRY:
        for module in dict.fromkeys(_SUITE_MODULES.values()):   # a LIBERO task name, once that suite loads
            _load_suite_module(module, required=False)
    if name not in _REGISTRY:
        raise KeyError(f"unknown task {name!r}; registered: {sorted(_REGISTRY)} (and the tasks of the suites "
                       f"{sorted(_SUITE_MODULES)}, when installed)")
    return _REGISTRY[name]


def suite_names() -> list[str]:
    """Every suite, the ones registered on first use and the suite groups included (nothing is loaded
    for them here)."""
    _load()
    return sorted({spec.suite for spec in _REGISTRY.values()} | set(_SUITE_MODULES) | set(SUITE_GROUPS))


def suites() -> dict[str, list[str]]:
    """Suite -> task names of the suites registered so far (see ``suite_names`` for all of them)."""
    _load()
    out: dict[str, list[str]] = {}
    for spec in _REGISTRY.values():
        out.setdefault(spec.suite, []).append(spec.name)
    return out


def get_suite(name: str) -> list[TaskSpec]:
    """The tasks of a suite, or of every suite of a group (``SUITE_GROUPS``), in order."""
    if name in SUITE_GROUPS:
        return [t for member in SUITE_GROUPS[name] for t in get_suite(member)]
    if name in _SUITE_MODULES:
        _load_suite_module(_SUITE_MODULES[name], required=True)
    s = suites()
    if name not in s:
        raise KeyError(f"unknown suite {name!r}; valid: {suite_names()}")
    return [_REGISTRY[n] for n in s[name]]


def all_tasks() -> list[TaskSpec]:
    """The tasks registered so far (the always-available suites; a LIBERO suite once it is used)."""
    _load()
    return list(_REGISTRY.values())
