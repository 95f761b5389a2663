"""Build a LIBERO task's robosuite env directly (no LIBERO wrapper), seedable and protocol-ready.

``make_raw_env(task)`` returns the object LIBERO's ``OffScreenRenderEnv(...).env`` is: the problem
env ``TASK_MAPPING[problem_name]`` builds from the task's BDDL file, with the Panda under robosuite's
default OSC_POSE controller (7-d action: eef delta pos/rot in the base frame, +-5 cm / +-0.5 rad at
+-1, and gripper -1 open / +1 close), 20 Hz control, ``hard_reset=False`` (LIBERO's default hard
reset rebuilds the model and sim every time: ~0.8 s physics-only, 30x a soft reset) and
``ignore_done=True`` (the caller owns episode length).

Seeding. LIBERO's placement samplers (and its open/close and on/off property samplers) draw from
numpy's *global* generator, not robosuite's ``env.rng``; so reseeding ``env.rng`` alone would not fix
the scene. The env class built here draws one seed from ``env.rng`` per reset and runs LIBERO's
sampling under a temporary global numpy state seeded with it (the caller's global state is restored
afterwards). Reseeding ``env.rng`` in place, as ``uvt.sim.env.SimEnv.reset(seed)`` does, then gives
one scene per seed. A placement that fails (robosuite's ``RandomizationError``) is redrawn, as
LIBERO's ``ControlEnv.reset`` does.

Soft resets. LIBERO places fixtures (cabinet, stove, rack) by writing ``model.body_pos/body_quat``,
and places objects that start in or on a fixture (a bowl in a drawer, on a cabinet, on a stove) at
"fixture's sampled pose + the site's *world* position", which is only right while the fixture is at
its as-loaded pose, i.e. after a hard reset. With ``hard_reset=False`` the second reset would add
the fixture's offset twice (the bowl of "pick up the black bowl in the top drawer ..." starts 0.9 m
above the cabinet). So every reset first restores the as-loaded body poses: the same scenes as a
hard reset, at ~0.03 s instead of ~0.8 s.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from uvt.sim.libero.assets import ensure_libero
from uvt.sim.libero.suites import NUM_WAIT_STEPS, WAIT_ACTION, LiberoTask, get_task

DEFAULT_CAMERAS = ("agentview", "robot0_eye_in_hand")
PLACEMENT_TRIES = 50   # redraws after a RandomizationError before giving up
SCENE_TRIES = 20       # redraws of a scene that did not settle in place (settled_reset)
SETTLE_TOLERANCE = 0.03   # m an object may move sideways while a fresh scene settles

_SEEDED_CLASSES: dict[type, type] = {}


class _EnvRngPlacements:
    """Mixin: LIBERO's scene sampling draws from ``self.rng``, and sees the model as loaded (see the
    module docstring)."""

    def _reset_internal(self):
        from robosuite.utils.errors import RandomizationError

        model = self.sim.model._model
        loaded = getattr(self, "_uvt_loaded_poses", None)
        if loaded is None or loaded[0] is not model:   # first reset of this MjModel: record it as loaded
            self._uvt_loaded_poses = (model, model.body_pos.copy(), model.body_quat.copy())
        else:
            model.body_pos[:] = loaded[1]
            model.body_quat[:] = loaded[2]
        for _ in range(PLACEMENT_TRIES):
            saved = np.random.get_state()
            np.random.seed(int(self.rng.integers(2**32)))
            try:
                return super()._reset_internal()
            except RandomizationError:
                continue
            finally:
                np.random.set_state(saved)
        raise RuntimeError(f"{type(self).__name__}: no valid object placement in {PLACEMENT_TRIES} tries")


def _seeded_class(cls: type) -> type:
    """``cls`` with env-rng placements, same name (LIBERO asserts the class name is the BDDL problem name)."""
    if cls not in _SEEDED_CLASSES:
        from robosuite.environments.base import REGISTERED_ENVS

        prev = REGISTERED_ENVS.get(cls.__name__)
        sub = type(cls.__name__, (_EnvRngPlacements, cls), {"__module__": __name__, "__doc__": cls.__doc__})
        if prev is not None:   # robosuite's metaclass registered the subclass under LIBERO's name: undo
            REGISTERED_ENVS[cls.__name__] = prev
        _SEEDED_CLASSES[cls] = sub
    return _SEEDED_CLASSES[cls]


def make_raw_env(task: str | LiberoTask, *, image_size: int = 128, cameras: Sequence[str] = DEFAULT_CAMERAS,
                 render: bool = True, seed: int = 0, controller: str = "OSC_POSE", suite: str | None = None,
                 camera_obs: bool | None = None):
    """The robosuite env of a LIBERO task (a name, or an index with ``suite``). See the module docstring.

    ``render=False`` builds no renderer and no camera observables (physics only, ~30 ms a step).
    ``seed`` seeds ``env.rng``, which draws every reset's scene. ``camera_obs=False`` keeps the
    renderer but no camera observables (``uvt.sim.env.SimEnv`` renders the cameras itself, only on the
    steps that are observed); None: as ``render``.
    """
    camera_obs = render if camera_obs is None else bool(camera_obs)
    ensure_libero()
    from uvt.sim.env import _robosuite, controller_config

    _robosuite()   # upright (opencv) images and quiet logs, as for every uvt env
    t = get_task(task, suite)
    if t.package == "liberopro":   # a LIBERO-PRO scene: its own problem and object classes
        from uvt.sim.libero.pro import task_mapping

        TASK_MAPPING = task_mapping()
    else:
        from libero.libero.envs import TASK_MAPPING

    if isinstance(image_size, bool) or not isinstance(image_size, (int, np.integer)) or image_size <= 0:
        raise ValueError(f"image_size must be a positive int, got {image_size!r}")
    cameras = list(cameras)
    if render and not cameras:
        raise ValueError("render=True needs at least one camera name")
    cls = _seeded_class(TASK_MAPPING[t.problem_name])
    try:
        return cls(
            t.bddl_file,
            robots=["Panda"],   # the problem class mounts it (MountedPanda / OnTheGroundPanda)
            controller_configs=controller_config("Panda", controller),
            gripper_types="default",
            initialization_noise=None,   # as LIBERO's ControlEnv
            use_camera_obs=camera_obs,
            has_renderer=False,
            has_offscreen_renderer=render,
            render_camera="frontview",
            control_freq=20,
            horizon=t.max_steps + NUM_WAIT_STEPS,
            ignore_done=True,
            hard_reset=False,
            camera_names=cameras if render else [],
            camera_heights=int(image_size),
            camera_widths=int(image_size),
            camera_depths=False,
            renderer="mujoco",
            seed=int(seed),
        )
    except ValueError as e:
        if render and "camera" in str(e).lower():
            raise ValueError(f"LIBERO task {t.name!r}: bad camera list {cameras}: {e}") from e
        raise


def reset(raw_env, seed: int | None = None) -> dict:
    """``raw_env.reset()``, first reseeding ``env.rng`` in place when ``seed`` is given (the samplers
    keep a reference to it): one scene per seed."""
    if seed is not None:
        raw_env.rng.bit_generator.state = np.random.default_rng(seed).bit_generator.state
    return raw_env.reset()


def state_dim(raw_env) -> int:
    return int(raw_env.sim.get_state().flatten().shape[0])


def set_init_state(raw_env, state: np.ndarray) -> dict:
    """Set a flattened MuJoCo state as LIBERO's ``ControlEnv.set_init_state`` does and return the
    observations of it: set, forward, evaluate the goal once (as LIBERO does), run LIBERO's
    post-step hook (tracked object states, e.g. a stove's flame site) and refresh the observables."""
    state = np.asarray(state, dtype=np.float64).reshape(-1)
    if state.shape[0] != state_dim(raw_env):
        raise ValueError(f"init state has {state.shape[0]} values; this env's MuJoCo state has {state_dim(raw_env)}")
    raw_env.sim.set_state_from_flattened(state)
    raw_env.sim.forward()
    raw_env._check_success()
    raw_env._post_process()
    raw_env._update_observables(force=True)
    return raw_env._get_observations()


def wait(raw_env, steps: int = NUM_WAIT_STEPS) -> dict:
    """The protocol's settle steps: ``steps`` no-op actions (zero delta, gripper open)."""
    obs = None
    for _ in range(steps):
        obs, _, _, _ = raw_env.step(WAIT_ACTION)
    return obs


def movable_positions(raw_env) -> np.ndarray:
    """(n, 3) positions of the scene's movable objects (fixtures excluded)."""
    return np.array([raw_env.sim.data.body_xpos[raw_env.obj_body_id[n]] for n in raw_env.objects_dict])


def scene_seeds(seed: int, tries: int):
    """``seed`` itself, then a fixed sequence of fallback seeds derived from it."""
    yield int(seed)
    for k in range(1, tries):
        yield int(np.random.SeedSequence([int(seed), k]).generate_state(1)[0])


def settled_reset(raw_env, seed: int, tries: int = SCENE_TRIES) -> tuple[dict, int]:
    """A seeded fresh scene after the protocol's wait steps, and the seed that made it.

    LIBERO's samplers can place two objects overlapping (in "pick up the black bowl between the plate
    and the ramekin ..." about a third of the scenes): the overlap throws one of them, sometimes off
    the table. A scene whose objects moved more than ``SETTLE_TOLERANCE`` sideways while settling,
    or whose goal already holds, is redrawn with the next of ``scene_seeds(seed)``, so a seed still
    names one scene.
    """
    for s in scene_seeds(seed, tries):
        reset(raw_env, s)
        raw_env.sim.forward()
        before = movable_positions(raw_env)
        obs = wait(raw_env)
        moved = np.linalg.norm((movable_positions(raw_env) - before)[:, :2], axis=1)
        if np.all(moved <= SETTLE_TOLERANCE) and not check_success(raw_env):
            return obs, s
    raise RuntimeError(f"{type(raw_env).__name__}: no scene settled in place in {tries} tries from seed {seed}")


def check_success(raw_env) -> bool:
    """The task's BDDL goal: the conjunction of its predicates (LIBERO's ``_check_success``)."""
    return bool(raw_env._check_success())
