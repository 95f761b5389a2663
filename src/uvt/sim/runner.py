"""The in-process episode runner: one env, one policy, one episode.

Collection runs a scripted expert through ``rollout(..., record=True)``; evaluation runs a learned
policy through it and reads ``success``/``half_success``. A policy is anything with ``reset()`` and
``predict_action(obs) -> (B, k, d)`` (B = 1 here); this module never imports ``uvt.policy``.
The policy sees ``obs = {"images": uint8 (1, V, 3, H, W), "proprio": float32 (1, P),
"instruction": [str]}``; the first ``execute_steps`` of each predicted chunk are executed, then it
replans.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field

import numpy as np

REASONS = ("success", "timeout", "sim_instability", "nonfinite_action")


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


def episode_seed(seed: int, task: str, index: int) -> int:
    """The seed of episode ``index`` of ``task`` under base ``seed``: independent of worker count and
    order, so any process can run any episode and get the same one."""
    digest = hashlib.sha256(f"{int(seed)}/{task}/{int(index)}".encode()).digest()
    return int.from_bytes(digest[:4], "little")


def expert_rng(episode_seed_: int) -> np.random.Generator:
    """The scripted expert's generator for an episode (separate stream from the scene's)."""
    return np.random.default_rng([int(episode_seed_), 1])


def batch_obs(obs: dict, instruction: str) -> dict:
    """A single env observation as a batch of one, in the policy-protocol format."""
    return {"images": obs["images"][None], "proprio": obs["proprio"][None], "instruction": [instruction]}


def _unstable(sim) -> bool:
    """MuJoCo diverged: non-finite state or the bad-acceleration warning fired."""
    import mujoco

    d = sim.data._data
    if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
        return True
    return d.warning[mujoco.mjtWarning.mjWARN_BADQACC].number > 0


class _Recorder:
    def __init__(self, env):
        self.env = env
        self.actions, self.states, self.rewards = [], [], []
        # a missing gripper (None) has no obs key to record; readers fill its slots with zeros
        self.proprio_keys = [k for k in env.proprio_keys if k is not None]
        self.obs: dict[str, list] = {k: [] for k in (*env.image_keys, *self.proprio_keys)}

    def before_step(self, obs: dict) -> None:
        self.states.append(self.env.sim_state())
        for i, k in enumerate(self.env.image_keys):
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
        for k, v in self.obs.items():
            if k in self.env.image_keys:
                res.obs[k] = np.asarray(v, dtype=np.uint8).reshape(T, self.env.image_size, self.env.image_size, 3)
            else:
                res.obs[k] = np.asarray(v, dtype=np.float32).reshape(T, -1)
        res.model_file = self.env.model_xml()


def _check_chunk(chunk, action_dim: int) -> np.ndarray:
    chunk = np.asarray(chunk)
    if chunk.ndim != 3 or chunk.shape[0] != 1 or chunk.shape[2] != action_dim or chunk.shape[1] < 1:
        raise ValueError(f"policy.predict_action must return (1, k, {action_dim}) for one env, got {chunk.shape}")
    return chunk


def rollout(env, policy, max_steps: int | None = None, execute_steps: int | None = None, record: bool = False,
            seed: int | None = None, stop_on_success: bool = True) -> EpisodeResult:
    """Run one episode of ``policy`` in ``env`` (a ``uvt.sim.env.SimEnv``).

    ``max_steps`` defaults to the task's horizon; ``execute_steps`` (default: the whole chunk) is
    how many of each predicted chunk run before the policy is asked again. The episode ends at
    the first success (unless ``stop_on_success=False``), at ``max_steps``, or when the physics
    diverges.
    """
    max_steps = env.task.horizon if max_steps is None else int(max_steps)
    if max_steps < 1:
        raise ValueError(f"max_steps must be >= 1, got {max_steps}")
    if execute_steps is not None and execute_steps < 1:
        raise ValueError(f"execute_steps must be >= 1 or None, got {execute_steps}")
    obs = env.reset(seed=seed)
    policy.reset()
    rec = _Recorder(env) if record else None
    steps, success, half, reason = 0, False, False, "timeout"
    while steps < max_steps and reason == "timeout":
        chunk = _check_chunk(policy.predict_action(batch_obs(obs, env.instruction)), env.action_dim)
        n = chunk.shape[1] if execute_steps is None else min(execute_steps, chunk.shape[1])
        for action in chunk[0, :n]:
            if not np.all(np.isfinite(action)):
                reason = "nonfinite_action"
                break
            if rec:
                rec.before_step(obs)
            obs, reward, _, _ = env.step(action)
            steps += 1
            if rec:
                rec.after_step(action, reward)
            if _unstable(env.raw.sim):
                reason = "sim_instability"
                break
            success = env.check_success()
            half = half or env.check_half_success()
            if success and stop_on_success:
                reason = "success"
                break
            if steps >= max_steps:
                break
    if not stop_on_success and success and reason == "timeout":
        reason = "success"
    res = EpisodeResult(success=bool(success and reason == "success"), half_success=bool(half), steps=steps,
                        reason=reason, seed=seed, instruction=env.instruction)
    if rec:
        rec.fill(res)
    return res
