"""The one env factory: collection and evaluation both build their robosuite envs here.

``make_env(task)`` returns a ``SimEnv``: a thin wrapper over the robosuite env that

* emits observations in the contract format (docs/architecture.md): ``images`` uint8 (V, 3, H, W) in
  camera order, rendered only for the steps that are observed (``step(a, observe=False)`` skips the
  cameras, which cost 10-20x a physics step in LIBERO's scenes), ``proprio`` float32 (eef pos 3 +
  eef quat 4 + gripper qpos 2, per arm, concatenated over arms), and robosuite's own obs dict under
  ``raw`` (privileged state for experts);
* reseeds robosuite's generator on ``reset(seed)``, so one seed gives one initial scene;
* calls an optional perturbation object's hooks (duck typed: ``on_reset``, ``on_obs``,
  ``instruction``) so ``uvt.sim.perturb`` plugs in without this module importing it;
* applies fast offscreen render settings (no shadows/reflections/skybox, no MSAA), which keep
  64 px images usable and make rendering several times faster. ``fast_render=False`` restores
  robosuite's defaults.

Images are upright: ``robosuite.macros.IMAGE_CONVENTION`` is set to ``"opencv"`` on import of this
module (robosuite's default, OpenGL, stores them upside down). This holds for ``obs["raw"]`` too.
"""

from __future__ import annotations

import copy
import os
from collections.abc import Sequence
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")  # headless offscreen rendering; an explicit setting wins

import numpy as np  # noqa: E402

from uvt.sim.tasks import TaskSpec, get_task  # noqa: E402

DEFAULT_CAMERAS = ("agentview", "robot0_eye_in_hand")
# standard: the scene as shipped; lite: LIBERO's visual meshes decimated (uvt.sim.libero.lite; docs/libero.md),
# 2.5-4x faster rendered steps on a CPU, identical physics, slightly different frames
RENDER_MODES = ("standard", "lite")
ARM_CONTROLLERS = ("OSC_POSE", "OSC_POSITION", "IK_POSE", "JOINT_POSITION", "JOINT_VELOCITY", "JOINT_TORQUE")


def _robosuite():
    """Import robosuite once, quietly, with upright images."""
    import logging

    import robosuite
    import robosuite.macros as macros

    macros.IMAGE_CONVENTION = "opencv"  # read when camera observables are built (at env construction)
    logging.getLogger("robosuite_logs").setLevel(logging.WARNING)   # its INFO chatter off, warnings on
    return robosuite


def controller_config(robot: str, controller: str = "OSC_POSE") -> dict:
    """robosuite's composite config for ``robot`` with every arm driven by ``controller``.

    ``OSC_POSE`` is robosuite's Panda default (delta pose in the base frame, +-5 cm / +-0.5 rad per
    step at input +-1); other names swap the arm part for robosuite's default part config.
    """
    if controller not in ARM_CONTROLLERS:
        raise ValueError(f"controller {controller!r} is not an arm controller; valid: {ARM_CONTROLLERS}")
    _robosuite()
    from robosuite.controllers import load_composite_controller_config, load_part_controller_config

    cfg = load_composite_controller_config(robot=robot)
    if controller != "OSC_POSE":
        for part, part_cfg in cfg["body_parts"].items():
            if part in ("right", "left"):
                new = load_part_controller_config(default_controller=controller)
                new["gripper"] = part_cfg.get("gripper", {"type": "GRIP"})
                cfg["body_parts"][part] = new
    return cfg


def apply_fast_render(raw_env) -> None:
    """Turn off shadows, reflections, skybox and MSAA in the offscreen context.

    Needs ``hard_reset=False`` (set by ``make_env``) so the context, and these settings, survive
    ``reset()``. MSAA is a framebuffer property, so the GL buffers are rebuilt after changing it.
    """
    import mujoco

    ctx = raw_env.sim._render_context_offscreen
    if ctx is None:
        return
    for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION, mujoco.mjtRndFlag.mjRND_SKYBOX):
        ctx.scn.flags[flag] = 0
    if raw_env.sim.model.vis.quality.offsamples != 0:
        raw_env.sim.model.vis.quality.offsamples = 0
        ctx.gl_ctx.make_current()
        ctx.con.free()
        ctx._set_mujoco_context_and_buffers()


GRIPPER_FILL = 2  # proprio slots of a missing gripper


def proprio_keys(raw_env) -> list[str | None]:
    """robosuite obs keys that make up ``proprio``, in order: per robot, per arm, pos/quat/gripper.

    An arm without a gripper (robosuite's TwoArmPegInHole) has no gripper key; ``None`` stands in for
    it and reads as two zeros, the same rule the data reader applies (``KeyMap.gripper_fill``), so
    proprio is always [pos 3, quat 4, gripper 2] per arm in training and in evaluation."""
    keys: list[str | None] = []
    for robot in raw_env.robots:
        prefix = robot.robot_model.naming_prefix
        for arm in robot.arms:
            arm_pf = f"{arm}_" if len(robot.arms) > 1 else ""
            keys += [f"{prefix}{arm_pf}eef_pos", f"{prefix}{arm_pf}eef_quat"]
            has_gripper = getattr(robot.gripper[arm], "dof", 0) > 0
            keys.append(f"{prefix}{arm_pf}gripper_qpos" if has_gripper else None)
    return keys


class SimEnv:
    """A robosuite env that speaks the project's observation contract. See the module docstring."""

    def __init__(self, task: TaskSpec, raw_env, *, cameras: Sequence[str], image_size: int, render: bool,
                 perturbation: Any = None, fast_render: bool = True):
        self.task = task
        self.raw = raw_env
        self.cameras = tuple(cameras) if render else ()
        self.image_size = int(image_size)
        self.render = render
        self.perturbation = perturbation
        self.fast_render = fast_render
        self.instruction = task.instruction
        self.proprio_keys = proprio_keys(raw_env)
        self.image_keys = [f"{c}_image" for c in self.cameras]
        self.action_dim = int(raw_env.action_dim)
        self.steps = 0
        self._pert_rng = np.random.default_rng()
        if task.action_dim != self.action_dim:
            raise ValueError(f"task {task.name!r} declares action_dim={task.action_dim} "
                             f"but robosuite env {task.env_name!r} takes {self.action_dim}")

    # -- episode ---------------------------------------------------------------------------------
    def reset(self, seed: int | None = None, init_state: np.ndarray | None = None) -> dict:
        """Start an episode. With ``seed`` the initial scene (and any perturbation) is reproducible;
        ``init_state`` (a flattened MuJoCo state, e.g. one of LIBERO's fixed initial states) replaces
        the sampled scene."""
        if seed is not None:
            self._pert_rng = np.random.default_rng([int(seed), 0x5EED])
        if self.task.scene_reset is not None and init_state is None:
            raw_obs = self.task.scene_reset(self.raw, seed)
        else:
            if seed is not None:
                # The placement samplers hold a reference to env.rng: reseed it in place.
                self.raw.rng.bit_generator.state = np.random.default_rng(seed).bit_generator.state
            raw_obs = self.raw.reset()
        if self.fast_render and self.render:
            apply_fast_render(self.raw)  # no-op after the first call; covers a context rebuilt by robosuite
        if init_state is not None:
            raw_obs = self._set_init_state(init_state)
        self.steps = 0
        self.instruction = self.task.instruction
        p = self.perturbation
        if p is not None:
            if hasattr(p, "on_reset"):
                p.on_reset(self, self._pert_rng)
                self.raw.sim.forward()
                raw_obs = self.raw._get_observations(force_update=True)
            if hasattr(p, "instruction"):
                self.instruction = p.instruction(self.task, self._pert_rng)
        return self._obs(raw_obs)

    def _set_init_state(self, state: np.ndarray) -> dict:
        state = np.asarray(state, dtype=np.float64).reshape(-1)
        size = self.sim_state().shape[0]
        if state.shape != (size,):
            raise ValueError(f"task {self.task.name!r}: init state has {state.shape[0]} values, the scene's "
                             f"state has {size}")
        if self.task.apply_init_state is not None:
            return self.task.apply_init_state(self.raw, state)
        self.raw.sim.set_state_from_flattened(state)
        self.raw.sim.forward()
        return self.raw._get_observations(force_update=True)

    def step(self, action: np.ndarray, observe: bool = True) -> tuple[dict, float, bool, dict]:
        """One control step. ``done`` is True once the task's horizon is reached (success is checked
        by the caller with ``check_success``). ``observe=False`` renders nothing: ``obs["images"]`` is
        None (proprio and ``raw`` are filled); ``observe()`` renders the current state later."""
        action = np.asarray(action, dtype=np.float64).reshape(-1)
        if action.shape != (self.action_dim,):
            raise ValueError(f"task {self.task.name!r}: action must have shape ({self.action_dim},), "
                             f"got {action.shape}")
        if not np.all(np.isfinite(action)):
            raise ValueError(f"task {self.task.name!r}: action has non-finite values: {action}")
        raw_obs, reward, _, info = self.raw.step(action)
        self.steps += 1
        return self._obs(raw_obs, observe), float(reward), self.steps >= self.task.horizon, info

    def observe(self) -> dict:
        """The observation of the current state, rendered (after steps taken with ``observe=False``)."""
        return self._obs(self.raw._get_observations(), True)

    def render_images(self) -> np.ndarray:
        """The cameras at the current state: uint8 (V, 3, H, W), upright (``mirror_images``: flipped
        left-right too). The same pixels robosuite's camera observables give in the opencv convention."""
        if not self.cameras:
            return np.zeros((0, 3, self.image_size, self.image_size), dtype=np.uint8)
        sim, n = self.raw.sim, self.image_size
        # robosuite never makes an env's GL context current before rendering: with several envs in one
        # process (an env worker holds one per task) the last one built would draw every scene
        sim._render_context_offscreen.gl_ctx.make_current()
        # MuJoCo's buffer is bottom-up: [::-1] is the opencv convention robosuite applies
        views = [sim.render(camera_name=c, width=n, height=n, depth=False)[::-1] for c in self.cameras]
        images = np.stack(views)
        if self.task.mirror_images:
            images = images[:, :, ::-1]
        return np.ascontiguousarray(images.transpose(0, 3, 1, 2), dtype=np.uint8)

    def _obs(self, raw_obs: dict, observe: bool = True) -> dict:
        proprio = np.concatenate([np.asarray(raw_obs[k], dtype=np.float32).reshape(-1) if k is not None
                                  else np.zeros(GRIPPER_FILL, np.float32) for k in self.proprio_keys])
        obs = {"images": self.render_images() if observe else None, "proprio": proprio, "raw": raw_obs}
        p = self.perturbation
        if observe and p is not None and hasattr(p, "on_obs"):
            obs = p.on_obs(obs, self._pert_rng)
        return obs

    # -- state -----------------------------------------------------------------------------------
    def sim_state(self) -> np.ndarray:
        """Flattened MuJoCo state (time, qpos, qvel): what the HDF5 ``states`` rows hold."""
        return np.asarray(self.raw.sim.get_state().flatten(), dtype=np.float64)

    def set_sim_state(self, state: np.ndarray) -> None:
        self.raw.sim.set_state_from_flattened(np.asarray(state, dtype=np.float64))
        self.raw.sim.forward()

    def model_xml(self) -> str:
        # this env's own MJCF (sim.model.get_xml() saves MuJoCo's *last compiled* model: another env's
        # when several live in one process)
        return self.raw.model.get_xml()

    def check_success(self) -> bool:
        return bool(self.task.success(self.raw))

    def check_half_success(self) -> bool:
        return self.task.half_success is not None and bool(self.task.half_success(self.raw))

    def env_args(self) -> dict:
        """robomimic-style ``env_args`` (JSON-able); ``make_env(**env_args()["uvt"])`` rebuilds this env."""
        return copy.deepcopy(self._env_args)

    def close(self) -> None:
        self.raw.close()

    def __repr__(self) -> str:
        return f"SimEnv({self.task.name}, cameras={self.cameras}, image_size={self.image_size})"


def robosuite_kwargs(spec: TaskSpec, image_size: int = 64, cameras: Sequence[str] = DEFAULT_CAMERAS,
                     render: bool = True, controller: str = "OSC_POSE") -> dict:
    """The ``robosuite.make`` keyword arguments ``make_env`` uses (without ``seed``)."""
    return dict(
        env_name=spec.env_name,
        robots=list(spec.robots) if len(spec.robots) > 1 else spec.robots[0],
        controller_configs=controller_config(spec.robots[0], controller),
        has_renderer=False,
        has_offscreen_renderer=render,
        use_camera_obs=render,
        camera_names=list(cameras) if render else [],
        camera_heights=int(image_size),
        camera_widths=int(image_size),
        camera_depths=False,
        reward_shaping=False,
        control_freq=20,
        horizon=spec.horizon,
        ignore_done=True,     # the runner owns episode length; robosuite would raise past its horizon
        hard_reset=False,     # keep the sim and render context (and fast render settings) across resets
        **spec.env_kwargs,
    )


def env_args(task: str | TaskSpec, image_size: int = 64, cameras: Sequence[str] = DEFAULT_CAMERAS,
             render: bool = True, controller: str = "OSC_POSE", fast_render: bool = True, seed: int = 0,
             render_mode: str = "standard") -> dict:
    """robomimic-style ``env_args`` (JSON-able): ``env_name``, ``type`` (1 = robosuite),
    ``env_kwargs`` for ``robosuite.make``, and under ``uvt`` the ``make_env`` arguments that rebuild
    the same env (``make_env(**env_args["uvt"])``)."""
    spec = get_task(task) if isinstance(task, str) else task
    kwargs = robosuite_kwargs(spec, image_size, cameras, render, controller)
    return {
        "env_name": kwargs.pop("env_name"),
        "type": 1,  # robomimic EnvType.ROBOSUITE_TYPE
        "env_kwargs": kwargs,
        "uvt": {"task": spec.name, "image_size": int(image_size), "cameras": list(cameras), "render": bool(render),
                "controller": controller, "fast_render": bool(fast_render), "seed": int(seed),
                **({"render_mode": render_mode} if render_mode != "standard" else {})},
    }


def make_env(task: str | TaskSpec, image_size: int = 64, cameras: Sequence[str] = DEFAULT_CAMERAS,
             render: bool = True, perturbation: Any = None, seed: int = 0,
             controller: str = "OSC_POSE", fast_render: bool = True, render_mode: str = "standard") -> SimEnv:
    """Build the env for ``task`` (a registered name or a TaskSpec).

    ``seed`` is the construction seed: robosuite draws some of the model when it builds it (Lift's
    cube size, for one) and ``hard_reset=False`` keeps that model for the env's life, so envs built
    with the same seed are identical, which makes an episode depend on ``reset(seed)`` only.

    ``render=False`` builds no renderer and no camera observables (physics-only speed, for expert
    checks); ``obs["images"]`` is then an empty (0, 3, H, W) array.
    """
    spec = get_task(task) if isinstance(task, str) else task
    if isinstance(image_size, bool) or not isinstance(image_size, int | np.integer) or image_size <= 0:
        raise ValueError(f"image_size must be a positive int, got {image_size!r}")
    cameras = tuple(cameras)
    if render and not cameras:
        raise ValueError("render=True needs at least one camera name")
    if render_mode not in RENDER_MODES:
        raise ValueError(f"render_mode={render_mode!r}; valid: {list(RENDER_MODES)}")
    if render_mode != "standard" and spec.builder is None:
        raise ValueError(f"render_mode={render_mode} decimates LIBERO's scene meshes; task {spec.name!r} is a "
                         f"robosuite task (render_mode=standard)")
    robosuite = _robosuite()
    kwargs = robosuite_kwargs(spec, int(image_size), cameras, render, controller)
    # SimEnv renders the cameras itself, only on the steps that are observed (render_images)
    live = {**kwargs, "use_camera_obs": False}
    try:
        if spec.builder is None:
            raw = robosuite.make(seed=int(seed), **live)
        else:
            raw = spec.builder(spec, image_size=int(image_size), cameras=cameras, render=render, seed=int(seed),
                               controller=controller, render_mode=render_mode)
    except Exception as e:
        if render and "camera" in str(e).lower():
            raise ValueError(f"task {spec.name!r}: bad camera list {cameras}: {e}") from e
        raise
    if render:
        known = set(raw.sim.model.camera_names)
        unknown = [c for c in cameras if c not in known]
        if unknown:
            raw.close()
            raise ValueError(f"task {spec.name!r}: bad camera list {cameras}: no camera {unknown} in the scene; "
                             f"valid: {sorted(known)}")
    env = SimEnv(spec, raw, cameras=cameras, image_size=int(image_size), render=render,
                 perturbation=perturbation, fast_render=fast_render)
    env._env_args = env_args(spec, int(image_size), cameras, render, controller, fast_render, int(seed), render_mode)
    env.render_mode = render_mode
    if render and fast_render:
        apply_fast_render(raw)
    return env
