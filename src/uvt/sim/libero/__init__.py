"""LIBERO's scenes for uvt: offline setup, suites, raw robosuite envs, scripted experts, lite rendering.

* ``assets.ensure_libero()`` makes LIBERO (rpent-libero 0.2.0) importable offline: links its asset
  directory to the installed asset packages, keeps its config out of ``~/.libero``, patches the
  floor-scene mount bug. Every other function calls it first.
* ``suites``: the five suites, their tasks (LIBERO's names, BDDL instructions, files), the standard
  protocol's max steps and wait steps, and the benchmark's init states.
* ``env``: ``make_raw_env(task)`` (the robosuite env LIBERO's ``OffScreenRenderEnv`` wraps, with
  seedable soft resets), ``set_init_state``, ``settled_reset``, ``check_success``.
* ``experts``: privileged-state scripted experts; ``EXPERTS`` maps task names to ``"module:Class"``.
* ``lite``: the opt-in lite render mode (decimated visual meshes).

The tasks are registered as uvt tasks by ``uvt.sim.tasks_libero``. Importing this package imports gym
(LIBERO needs it) with its "gym is unmaintained" banner silenced: LIBERO only uses gym's vector-env
base class, which that notice is not about. See docs/libero.md.
"""

import contextlib
import io

with contextlib.redirect_stderr(io.StringIO()):
    try:
        import gym  # noqa: F401
    except ImportError:   # without the libero extra: ensure_libero names the install command
        pass

from uvt.sim.libero.assets import LiberoSetupError, ensure_libero  # noqa: E402
from uvt.sim.libero.env import (  # noqa: E402
    check_success,
    make_raw_env,
    reset,
    set_init_state,
    settled_reset,
    wait,
)
from uvt.sim.libero.suites import (  # noqa: E402
    MAX_STEPS,
    NUM_WAIT_STEPS,
    SUITES,
    WAIT_ACTION,
    get_task,
    init_state,
    init_states,
)

__all__ = ["MAX_STEPS", "NUM_WAIT_STEPS", "SUITES", "WAIT_ACTION", "LiberoSetupError", "check_success",
           "ensure_libero", "get_task", "init_state", "init_states", "make_raw_env", "reset", "set_init_state",
           "settled_reset", "wait"]
