"""Helpers of the serving tests: tiny uvt policies and checkpoints (the approach of tests/test_policy.py:
the tiny configs shrunk further, built in a second; nothing from a hub)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from helpers import ROOT, save_policy_ckpt  # noqa: F401  (ROOT: for the serving tests)
from helpers import tiny_policy as tiny_policy_of

K, D, P, IMG = 4, 7, 9, 32            # Lift's action and proprio widths, so the eval test can use it
INSTR = ["lift the red cube", "open the door", "put the can in its bin"]
# Non-trivial robot-unit ranges, so actions left in normalised units would be caught.
ACTION_STATS = {"q01": [-0.5 - 0.1 * i for i in range(D)], "q99": [0.5 + 0.3 * i for i in range(D)]}
PROPRIO_STATS = {"q01": [-1.0] * P, "q99": [2.0] * P}


def tiny_policy(head: str = "regression", seed: int = 0):
    return tiny_policy_of("action", head=head, image_size=IMG, action_stats=ACTION_STATS, proprio_stats=PROPRIO_STATS,
                          chunk=K, action_dim=D, proprio_dim=P, num_views=2, instructions=INSTR, seed=seed).eval()


def save_ckpt(policy, path: Path) -> Path:
    return save_policy_ckpt(policy, path)


def openpi_obs(rng: np.random.Generator, hw=(IMG, IMG), prompt: str = INSTR[0]) -> dict:
    """One observation as openpi's LIBERO example sends it (float64 state)."""
    return {"observation/image": rng.integers(0, 256, (*hw, 3), dtype=np.uint8),
            "observation/wrist_image": rng.integers(0, 256, (*hw, 3), dtype=np.uint8),
            "observation/state": rng.uniform(-1, 2, P), "prompt": prompt}


def as_policy_obs(obs: dict) -> dict:
    """The same observation in predict_action's layout (images already at the policy's size)."""
    ims = np.stack([obs["observation/image"], obs["observation/wrist_image"]]).transpose(0, 3, 1, 2)
    return {"images": ims[None], "proprio": np.asarray(obs["observation/state"], np.float32)[None],
            "instruction": [obs["prompt"]]}
