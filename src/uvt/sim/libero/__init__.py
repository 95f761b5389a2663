"""LIBERO's scenes for uvt: offline setup, suites, raw robosuite envs, scripted experts.

* ``assets.ensure_libero()`` makes LIBERO (rpent-libero 0.2.0) importable offline: links its asset
  directory to the installed asset packages, keeps its config out of ``~/.libero``, patches the
  floor-scene mount bug. Every other function calls it first.
* ``suites``: the five suites, their tasks (LIBERO's names, BDDL instructions, files), the standard
  protocol's max steps and wait steps, and the benchmark's init states.
* ``env``: ``make_raw_env(task)`` (the robosuite env LIBERO's ``OffScreenRenderEnv`` wraps, with
  seedable soft resets), ``set_init_state``, ``settled_reset``, ``check_success``.
* ``experts``: privileged-state scripted experts; ``EXPERTS`` maps task names to ``"module:Class"``.

See docs/libero.md.
"""

from uvt.sim.libero.assets import LiberoSetupError, ensure_libero
from uvt.sim.libero.env import check_success, make_raw_env, reset, set_init_state, settled_reset, wait
from uvt.sim.libero.suites import MAX_STEPS, NUM_WAIT_STEPS, SUITES, WAIT_ACTION, get_task, init_state, init_states

__all__ = ["LiberoSetupError", "ensure_libero", "check_success", "make_raw_env", "reset", "set_init_state",
           "settled_reset", "wait", "MAX_STEPS", "NUM_WAIT_STEPS", "SUITES", "WAIT_ACTION", "get_task",
           "init_state", "init_states"]
