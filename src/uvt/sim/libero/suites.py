"""LIBERO's task suites as data: task names, instructions, BDDL files, protocol step limits, init states.

A task's ``name`` is LIBERO's benchmark task name, which is also the stem of its released
``<name>_demo.hdf5`` file; names are unique across the five suites, so a name alone identifies a
task. Tasks are listed in LIBERO's benchmark order (task order 0), so ``index`` is the ``i`` of
``benchmark.get_benchmark_dict()[suite]().get_task(i)``.

Two instructions per task: ``instruction`` is the BDDL ``:language`` (what LIBERO's env reports as
``language_instruction`` and its demo files store); ``benchmark_language`` is the benchmark's
``Task.language`` (derived from the file name; what most published LIBERO evaluations give the
policy). They differ in libero_spatial ("pick the akita black bowl ..." vs "pick up the black bowl
...") and in five libero_goal tasks.

The standard evaluation protocol runs ``NUM_WAIT_STEPS`` no-op steps (``WAIT_ACTION``) after setting
an init state, then at most ``max_steps`` policy steps; the init states are the benchmark's 50 per
task (``init_states``).

LIBERO-PRO's perturbed suites (``PRO_SUITES``, ``uvt.sim.libero.pro``) are listed the same way, from
LIBERO-PRO's own benchmark, under the base suite's protocol (its step limit). Their tasks keep the base
task names in LIBERO-PRO, so here a task is ``<base task>__<perturbation>`` (``benchmark_name`` is the
shared name). Their instruction is the base task's benchmark language unless the perturbation changed
the BDDL's ``:language`` (``lan``, ``task``): a swap or a new object changes the scene only. Tasks
LIBERO-PRO ships without init states (``PRO_EMPTY``) cannot be evaluated and are left out.
"""

from __future__ import annotations

import contextlib
import io
import os
import pickle
import re
import warnings
from dataclasses import dataclass
from functools import cache, lru_cache

import numpy as np

from uvt.sim.libero.assets import ensure_libero
from uvt.sim.libero.pro import PERTURBATIONS, PRO_SUITES, ensure_liberopro, split_suite

SUITES = ("libero_spatial", "libero_object", "libero_goal", "libero_10", "libero_90")
# Max policy steps per episode in the standard protocol (OpenVLA / openpi LIBERO evaluation).
MAX_STEPS = {"libero_spatial": 220, "libero_object": 280, "libero_goal": 300, "libero_10": 520, "libero_90": 400}
NUM_WAIT_STEPS = 10   # no-op steps after an init state is set, while objects settle
WAIT_ACTION = np.array([0, 0, 0, 0, 0, 0, -1], dtype=np.float64)   # zero delta, gripper open
PRO_SEPARATOR = "__"   # <base task>__<perturbation>
# LIBERO-PRO 0.2.0 ships these tasks' init-state files empty (0 states): left out of their suites
PRO_EMPTY = {"libero_spatial_task": (3, 7), "libero_10_object": (4,), "libero_10_task": (2,)}


@dataclass(frozen=True)
class LiberoTask:
    suite: str
    index: int                # position in the benchmark's task order 0
    name: str                 # LIBERO's task name (stem of <name>_demo.hdf5)
    instruction: str          # the BDDL :language
    benchmark_language: str   # the benchmark's Task.language
    bddl_file: str            # absolute path
    init_states_file: str     # absolute path
    problem_name: str         # key of LIBERO's TASK_MAPPING (the robosuite env class)
    benchmark_name: str = ""  # the benchmark's task name (LIBERO-PRO's repeat the base task's); "": name
    package: str = "libero"   # whose problem classes build the scene: libero | liberopro

    @property
    def base_suite(self) -> str:
        return split_suite(self.suite)[0] if self.suite in PRO_SUITES else self.suite

    @property
    def max_steps(self) -> int:
        return MAX_STEPS[self.base_suite]


def _check_suite(suite: str) -> None:
    if suite not in SUITES and suite not in PRO_SUITES:
        raise KeyError(f"unknown LIBERO suite {suite!r}; valid: {list(SUITES)} and LIBERO-PRO's {list(PRO_SUITES)}")


@cache
def _suite_tasks(suite: str) -> tuple[LiberoTask, ...]:
    if suite in PRO_SUITES:
        return _pro_suite_tasks(suite)
    ensure_libero()
    from libero.libero import benchmark, get_libero_path
    from libero.libero.envs.bddl_utils import get_problem_info

    with contextlib.redirect_stdout(io.StringIO()):   # it prints "[info] using task orders ..."
        bench = benchmark.get_benchmark_dict()[suite]()
    out = []
    for i in range(bench.get_num_tasks()):
        t = bench.get_task(i)
        bddl = bench.get_task_bddl_file_path(i)
        info = get_problem_info(bddl)
        init = os.path.join(get_libero_path("init_states"), t.problem_folder, t.init_states_file)
        out.append(LiberoTask(suite=suite, index=i, name=t.name, instruction=info["language_instruction"],
                              benchmark_language=t.language, bddl_file=os.path.abspath(bddl),
                              init_states_file=os.path.abspath(init), problem_name=info["problem_name"]))
    return tuple(out)


def _pro_suite_tasks(suite: str) -> tuple[LiberoTask, ...]:
    ensure_liberopro()
    from liberopro.liberopro import benchmark, get_libero_path
    from liberopro.liberopro.envs.bddl_utils import get_problem_info

    base_suite, perturbation = split_suite(suite)
    base = {t.name: t for t in _suite_tasks(base_suite)}
    with contextlib.redirect_stdout(io.StringIO()):   # it prints "[info] Using default task order ..."
        bench = benchmark.get_benchmark_dict()[suite]()
    out = []
    for i in range(bench.get_num_tasks()):
        if i in PRO_EMPTY.get(suite, ()):
            continue
        t = bench.get_task(i)
        b = base[t.name]
        bddl = bench.get_task_bddl_file_path(i)
        info = get_problem_info(bddl)
        own = info["language_instruction"]
        language = b.benchmark_language if own.strip().lower() == b.instruction.strip().lower() else own
        init = os.path.join(get_libero_path("init_states"), t.problem_folder, t.init_states_file)
        out.append(LiberoTask(suite=suite, index=i, name=f"{t.name}{PRO_SEPARATOR}{perturbation}", instruction=own,
                              benchmark_language=language, bddl_file=os.path.abspath(bddl),
                              init_states_file=os.path.abspath(init), problem_name=info["problem_name"],
                              benchmark_name=t.name, package="liberopro"))
    return tuple(out)


def suite_tasks(suite: str) -> list[LiberoTask]:
    """The tasks of ``suite`` in benchmark order."""
    _check_suite(suite)
    return list(_suite_tasks(suite))


def task_names(suite: str) -> list[str]:
    return [t.name for t in suite_tasks(suite)]


@cache
def _by_name() -> dict[str, LiberoTask]:
    return {t.name: t for s in SUITES for t in _suite_tasks(s)}


def _pro_by_name(name: str) -> LiberoTask | None:
    """A LIBERO-PRO task by its uvt name (``<base task>__<perturbation>``), or None."""
    base_name, sep, perturbation = name.rpartition(PRO_SEPARATOR)
    if not sep or perturbation not in PERTURBATIONS or base_name not in _by_name():
        return None
    suite = f"{_by_name()[base_name].suite}_{perturbation}"
    return next((t for t in _suite_tasks(suite) if t.name == name), None) if suite in PRO_SUITES else None


def get_task(task: str | int | LiberoTask, suite: str | None = None) -> LiberoTask:
    """A task by name (any suite, or checked against ``suite``), or by index within ``suite`` (LIBERO-PRO's
    benchmark index: the left-out tasks keep their numbers)."""
    if isinstance(task, LiberoTask):
        return task
    if suite is not None:
        _check_suite(suite)
    if isinstance(task, (int, np.integer)) and not isinstance(task, bool):
        if suite is None:
            raise KeyError(f"task index {task} needs a suite; valid suites: {list(SUITES)}")
        by_index = {t.index: t for t in _suite_tasks(suite)}
        if int(task) not in by_index:
            ids = sorted(by_index)
            valid = f"{ids[0]}..{ids[-1]}" if ids == list(range(ids[0], ids[-1] + 1)) else str(ids)
            raise KeyError(f"{suite} has tasks {valid}, not {task}")
        return by_index[int(task)]
    by_name = dict(_by_name())
    if PRO_SEPARATOR in task and (t := _pro_by_name(task)) is not None:
        by_name[task] = t
    if task not in by_name or (suite is not None and by_name[task].suite != suite):
        valid = task_names(suite) if suite is not None else sorted(by_name)
        raise KeyError(f"unknown LIBERO task {task!r}" + (f" in {suite}" if suite else "") + f"; valid: {valid}")
    return by_name[task]


def _numpy_globals() -> dict[str, object]:
    """What a pickled numeric numpy array refers to, by the names a pickle uses (numpy 1 and 2 name
    the array rebuilder differently; a file written by either loads under both)."""
    rebuild = np.ndarray.__reduce__(np.zeros(0))[0]
    names = {"numpy.core.multiarray._reconstruct": rebuild, "numpy._core.multiarray._reconstruct": rebuild,
             "numpy.ndarray": np.ndarray, "numpy.dtype": np.dtype}
    for code in np.typecodes["AllInteger"] + np.typecodes["AllFloat"] + "?":
        cls = type(np.dtype(code))      # the dtype's own class (numpy.dtypes.Float64DType): pickles BUILD it
        names[f"{cls.__module__}.{cls.__qualname__}"] = cls
    return names


class _NumpyOnlyUnpickler(pickle.Unpickler):
    """Unpickles numpy arrays and nothing else: any other global is refused before it is looked up."""

    def find_class(self, module: str, name: str):
        obj = _numpy_globals().get(f"{module}.{name}")
        if obj is None:
            raise pickle.UnpicklingError(f"Unsupported global: GLOBAL {module}.{name} was not an allowed global")
        return obj


class _NumpyOnlyPickle:
    """A ``pickle_module`` for torch.load (its ``Unpickler`` is all torch takes from it)."""

    Unpickler = _NumpyOnlyUnpickler
    load = staticmethod(lambda f, **kw: _NumpyOnlyUnpickler(f, **kw).load())


@lru_cache(maxsize=32)
def _load_init_states(path: str) -> np.ndarray:
    """LIBERO's init states: a numpy array saved with torch.save. Loaded with ``weights_only=True`` and
    numpy-only safe globals, so no other pickled object is built and no pickled code runs."""
    import torch

    allowed = [(obj, name) for name, obj in _numpy_globals().items()]
    try:
        try:
            with torch.serialization.safe_globals(allowed), warnings.catch_warnings():
                warnings.filterwarnings("ignore", "Detected pickle protocol", UserWarning)  # handled below
                states = torch.load(path, map_location="cpu", weights_only=True)
        except pickle.UnpicklingError as e:
            if "Unsupported operand" not in str(e):
                raise
            # LIBERO-PRO saved most of its files with pickle protocol 4, whose framing torch's weights-only
            # unpickler does not read: the same numpy-only allowlist, applied by pickle's own unpickler.
            states = torch.load(path, map_location="cpu", weights_only=False, pickle_module=_NumpyOnlyPickle)
    except pickle.UnpicklingError as e:
        found = re.search(r"GLOBAL (\S+) was not an allowed global", str(e))
        what = f"a pickled {found.group(1)}" if found else "something other than a numpy array"
        raise ValueError(f"LIBERO init states file {path} holds {what}: refused (init states are a numpy array "
                         f"saved with torch.save; nothing else is unpickled)") from None
    if not isinstance(states, (np.ndarray, torch.Tensor)) or np.asarray(states).dtype.kind not in "biuf":
        raise ValueError(f"LIBERO init states file {path} holds a {type(states).__name__}, not a numeric array")
    return np.asarray(states, dtype=np.float64)


def init_states(suite: str, task: str | int) -> np.ndarray:
    """The benchmark's init states of a task, (50, S) float64 flattened MuJoCo states (a copy)."""
    return _load_init_states(get_task(task, suite).init_states_file).copy()


def init_state(suite: str, task: str | int, index: int) -> np.ndarray:
    """Init state ``index`` of a task; IndexError names the valid range."""
    states = _load_init_states(get_task(task, suite).init_states_file)
    if isinstance(index, bool) or not isinstance(index, (int, np.integer)) or not 0 <= index < len(states):
        raise IndexError(f"{suite} task {task!r} has init states 0..{len(states) - 1}, not {index!r}")
    return states[int(index)].copy()
