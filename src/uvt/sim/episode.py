"""One episode in a ``SimEnv``: the end-of-episode rules that every runner shares.

The in-process runner (``uvt.sim.runner.rollout``: collection, expert checks) and the env workers of
the parallel evaluator (``uvt.sim.vector_env``) both drive an ``Episode``: start it (reset, an optional
fixed initial state, the protocol's no-op settle steps), ``execute`` chunks of actions, read ``done``
and ``result()``. An episode ends at the first success (unless ``stop_on_success=False``), when the
physics diverges, on a non-finite action, or at ``max_steps``: then it is a ``timeout``, or a
``dropped_object`` when a free body was lifted and is back on (or below) its start height.

Rendering is the expensive part of a step (LIBERO scenes: ~20x a physics step on a CPU), so an
episode renders only what is used: the observation after the last action of a chunk (what the policy
sees next), every step's frames only when they are recorded (``record_images``) or filmed (``video``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

# What ends an episode in the simulator (the evaluator adds worker_crash / worker_timeout).
REASONS = ("success", "timeout", "dropped_object", "sim_instability", "nonfinite_action")
VIDEO_CAMERA = "agentview"
# Dropped object: a free body raised this far above its start height, that ends the episode within
# DROP_END_M of (or below) the start height, without success (picked up, then let go or lost).
DROP_LIFT_M = 0.03
DROP_END_M = 0.01


@dataclass
class EpisodeResult:
    success: bool
    half_success: bool          # the task's half-success held at some step (always False if it has none)
    steps: int
    reason: str                 # one of REASONS
    seed: int | None = None
    instruction: str = ""
    # Filled when record=True, in the HDF5 layout of docs/architecture.md (T = steps):
    actions: np.ndarray | None = None     # (T, d) float32
    states: np.ndarray | None = None      # (T, S) float64, the state each action was taken from
    rewards: np.ndarray | None = None     # (T,) float32
    dones: np.ndarray | None = None       # (T,) uint8, 1 on the last step
    obs: dict[str, np.ndarray] = field(default_factory=dict)   # "<camera>_image" (T,H,W,3) uint8, proprio keys
    model_file: str = ""
    frames: np.ndarray | None = None      # (T + 1, H, W, 3) uint8 video frames (video=True)
    initial_state: np.ndarray | None = None   # the flattened state right after reset (before wait steps)


def unstable(sim) -> bool:
    """MuJoCo diverged: non-finite state or the bad-acceleration warning fired."""
    import mujoco

    d = sim.data._data
    if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
        return True
    return d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number > 0


def fit_actions(actions: np.ndarray, action_dim: int, task: str) -> np.ndarray:
    """(n, d) actions for an env taking ``action_dim``: wider ones (a policy trained on a padded
    multi-task dataset) are sliced, narrower ones are an error."""
    a = np.asarray(actions)
    if a.ndim != 2 or a.shape[0] < 1:
        raise ValueError(f"task {task!r}: expected actions (n, d) with n >= 1, got shape {a.shape}")
    if a.shape[1] < action_dim:
        raise ValueError(f"task {task!r} takes {action_dim}-d actions but the policy predicts {a.shape[1]}-d ones")
    return a[:, :action_dim]


def policy_obs(obs: dict, instruction: str) -> dict:
    """A single env observation as a batch of one, in the policy-protocol format."""
    return {"images": obs["images"][None], "proprio": obs["proprio"][None], "instruction": [instruction]}


class _Recorder:
    """The HDF5 arrays of an episode: the state, proprio (and frames) each action was taken from."""

    def __init__(self, env, images: bool):
        self.env = env
        self.actions, self.states, self.rewards = [], [], []
        # a missing gripper (None) has no obs key to record; readers fill its slots with zeros
        self.proprio_keys = [k for k in env.proprio_keys if k is not None]
        self.image_keys = list(env.image_keys) if images else []
        self.obs: dict[str, list] = {k: [] for k in (*self.image_keys, *self.proprio_keys)}

    def before_step(self, obs: dict) -> None:
        self.states.append(self.env.sim_state())
        for i, k in enumerate(self.image_keys):
            self.obs[k].append(obs["images"][i].transpose(1, 2, 0))   # stored (H, W, 3) as robomimic does
        for k in self.proprio_keys:
            self.obs[k].append(np.asarray(obs["raw"][k], dtype=np.float32))

    def after_step(self, action: np.ndarray, reward: float) -> None:
        self.actions.append(np.asarray(action, dtype=np.float32))
        self.rewards.append(reward)

    def fill(self, res: EpisodeResult) -> None:
        T = len(self.actions)
        res.actions = np.asarray(self.actions, dtype=np.float32).reshape(T, self.env.action_dim)
        res.states = np.asarray(self.states, dtype=np.float64).reshape(T, -1)
        res.rewards = np.asarray(self.rewards, dtype=np.float32)
        res.dones = np.zeros(T, dtype=np.uint8)
        if T:
            res.dones[-1] = 1
        res.obs = {}
        size = self.env.image_size
        for k, v in self.obs.items():
            if k in self.image_keys:
                res.obs[k] = np.asarray(v, dtype=np.uint8).reshape(T, size, size, 3)
            else:
                res.obs[k] = np.asarray(v, dtype=np.float32).reshape(T, -1)
        res.model_file = self.env.model_xml()


class Episode:
    """See the module docstring. ``env``: a ``uvt.sim.env.SimEnv``.

    seed: the scene (``env.reset(seed)``); init_state: a flattened MuJoCo state to start from (a
    benchmark's fixed initial state, e.g. LIBERO's) instead of the sampled scene; wait_steps: no-op
    actions run first, neither counted in ``steps`` nor judged (None: the task's own, LIBERO's 10);
    record: keep the HDF5 arrays (``record_images``: with every step's frames); video: keep the
    ``VIDEO_CAMERA`` frames."""

    def __init__(self, env, *, max_steps: int | None = None, seed: int | None = None,
                 init_state: np.ndarray | None = None, wait_steps: int | None = None, record: bool = False,
                 record_images: bool = True, video: bool = False, stop_on_success: bool = True):
        self.env = env
        self.max_steps = env.task.horizon if max_steps is None else int(max_steps)
        if self.max_steps < 1:
            raise ValueError(f"max_steps must be >= 1, got {self.max_steps}")
        wait = env.task.wait_steps if wait_steps is None else int(wait_steps)
        if wait < 0:
            raise ValueError(f"wait_steps must be >= 0, got {wait}")
        self.seed, self.stop_on_success = seed, stop_on_success
        self.steps, self.success, self.half, self.reason, self.done = 0, False, False, "timeout", False
        self._rec = _Recorder(env, record_images) if record else None
        cams = list(env.cameras)
        self._cam = cams.index(VIDEO_CAMERA) if VIDEO_CAMERA in cams else 0
        self.frames: list[np.ndarray] | None = [] if video and cams else None
        self._every_step_images = bool(self.frames is not None or (self._rec and self._rec.image_keys))

        obs = env.reset(seed=seed, init_state=init_state)
        self.initial_state = env.sim_state()
        if wait:
            noop = env.task.noop_action(env.action_dim)
            for i in range(wait):
                obs, _, _, _ = env.step(noop, observe=i == wait - 1)
        self.obs = obs
        m = env.raw.sim.model._model
        free = [j for j in range(m.njnt) if m.jnt_type[j] == 0]   # mjJNT_FREE
        self._z_adr = np.array([m.jnt_qposadr[j] + 2 for j in free], dtype=int)
        self._z0 = self._z()
        self._zmax = self._z0.copy()
        self._film(obs)

    @property
    def instruction(self) -> str:
        return self.env.instruction

    def _z(self) -> np.ndarray:
        return np.array(self.env.raw.sim.data.qpos[self._z_adr], dtype=np.float64)

    def _film(self, obs: dict) -> None:
        if self.frames is not None:
            self.frames.append(np.ascontiguousarray(obs["images"][self._cam].transpose(1, 2, 0)))

    def dropped(self) -> bool:
        z = self._z()
        lifted = self._zmax - self._z0 >= DROP_LIFT_M
        return bool(np.any(lifted & (z - self._z0 <= DROP_END_M)))

    def execute(self, actions: np.ndarray) -> None:
        """Run (n, d) actions (wider ones are sliced to the env's dim) until they run out or the episode
        ends; when they run out, ``obs`` is the current observation, rendered."""
        if self.done:
            raise RuntimeError("execute on an episode that has ended")
        env = self.env
        actions = fit_actions(actions, env.action_dim, env.task.name)
        n = len(actions)
        for i, a in enumerate(actions):
            if not np.all(np.isfinite(a)):
                self.reason, self.done = "nonfinite_action", True
                break
            if self._rec:
                self._rec.before_step(self.obs)
            # render when the next policy query, the recording or the video needs this step's frames
            observed = self._every_step_images or i == n - 1
            self.obs, reward, _, _ = env.step(a, observe=observed)
            self.steps += 1
            if self._rec:
                self._rec.after_step(a, reward)
            if observed:
                self._film(self.obs)
            if unstable(env.raw.sim):
                self.reason, self.done = "sim_instability", True
                break
            self._zmax = np.maximum(self._zmax, self._z())
            self.half = self.half or env.check_half_success()
            self.success = env.check_success()   # stop_on_success=False: judged at the last step
            if self.success and self.stop_on_success:
                self.reason, self.done = "success", True
                break
            if self.steps >= self.max_steps:
                self.done = True
                if self.success:
                    self.reason = "success"
                else:
                    self.reason = "dropped_object" if self.dropped() else "timeout"
                break

    def result(self) -> EpisodeResult:
        res = EpisodeResult(success=bool(self.success and self.reason == "success"), half_success=bool(self.half),
                            steps=self.steps, reason=self.reason, seed=self.seed, instruction=self.env.instruction,
                            initial_state=self.initial_state)
        if self._rec:
            self._rec.fill(res)
        if self.frames is not None:
            res.frames = np.stack(self.frames)
        return res


def drive(ep: Episode, policy, execute_steps: int | None, check_chunk: Callable[[Any], np.ndarray]) -> Episode:
    """The episode driver loop of every runner: reset the policy, then until ``ep`` is done ask it for a
    chunk (``check_chunk`` validates the (1, k, d) reply, each runner with its own message) and execute
    its first ``execute_steps`` actions (None: the whole chunk)."""
    policy.reset()
    while not ep.done:
        chunk = check_chunk(policy.predict_action(policy_obs(ep.obs, ep.instruction)))
        n = chunk.shape[1] if execute_steps is None else min(int(execute_steps), chunk.shape[1])
        ep.execute(chunk[0, :n])
    return ep
