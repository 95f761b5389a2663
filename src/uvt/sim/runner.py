"""The in-process episode runner: one env, one policy, one episode.

Collection runs a scripted expert through ``rollout(..., record=True)``; expert checks and tests run
policies through it and read ``success``/``half_success``. A policy follows ``uvt.core.protocols.Policy``
(``reset()``, ``predict_action(obs) -> (B, k, d)``, B = 1 here); this module never imports
``uvt.policy``. The first ``execute_steps`` of each predicted chunk are executed, then it replans.
The end-of-episode rules are ``uvt.sim.episode.Episode``'s, shared with the parallel evaluator.
"""

from __future__ import annotations

import hashlib

import numpy as np

from uvt.core.protocols import require_policy
from uvt.sim.episode import REASONS, Episode, EpisodeResult, drive

__all__ = ["REASONS", "EpisodeResult", "episode_seed", "expert_rng", "rollout"]


def episode_seed(seed: int, task: str, index: int) -> int:
    """The seed of episode ``index`` of ``task`` under base ``seed``: independent of worker count and
    order, so any process can run any episode and get the same one."""
    digest = hashlib.sha256(f"{int(seed)}/{task}/{int(index)}".encode()).digest()
    return int.from_bytes(digest[:4], "little")


def expert_rng(episode_seed_: int) -> np.random.Generator:
    """The scripted expert's generator for an episode (separate stream from the scene's)."""
    return np.random.default_rng([int(episode_seed_), 1])


def _check_chunk(chunk, action_dim: int) -> np.ndarray:
    chunk = np.asarray(chunk)
    if chunk.ndim != 3 or chunk.shape[0] != 1 or chunk.shape[2] != action_dim or chunk.shape[1] < 1:
        raise ValueError(f"policy.predict_action must return (1, k, {action_dim}) for one env, got {chunk.shape}")
    return chunk


def rollout(env, policy, max_steps: int | None = None, execute_steps: int | None = None, record: bool = False,
            seed: int | None = None, stop_on_success: bool = True, init_state: np.ndarray | None = None,
            wait_steps: int | None = None, record_images: bool = True) -> EpisodeResult:
    """Run one episode of ``policy`` in ``env`` (a ``uvt.sim.env.SimEnv``).

    ``max_steps`` defaults to the task's horizon; ``execute_steps`` (default: the whole chunk) is how
    many of each predicted chunk run before the policy is asked again. ``init_state`` / ``wait_steps``:
    see ``Episode``. ``record_images=False`` records states and proprio only (the frames are rendered
    from the states afterwards, ``uvt.sim.collect``).
    """
    if execute_steps is not None and execute_steps < 1:
        raise ValueError(f"execute_steps must be >= 1 or None, got {execute_steps}")
    require_policy(policy)
    ep = Episode(env, max_steps=max_steps, seed=seed, init_state=init_state, wait_steps=wait_steps, record=record,
                 record_images=record_images, stop_on_success=stop_on_success)
    return drive(ep, policy, execute_steps, lambda chunk: _check_chunk(chunk, env.action_dim)).result()
