"""Helpers of the serving tests: tiny uvt policies and checkpoints (the approach of tests/test_policy.py:
the tiny configs shrunk further, built in a second; nothing from a hub)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch
import yaml

from uvt.policy import build_policy

ROOT = Path(__file__).resolve().parents[1]
K, D, P, IMG = 4, 7, 9, 32            # Lift's action and proprio widths, so the eval test can use it
INSTR = ["lift the red cube", "open the door", "put the can in its bin"]
# Non-trivial robot-unit ranges, so actions left in normalised units would be caught.
ACTION_STATS = {"q01": [-0.5 - 0.1 * i for i in range(D)], "q99": [0.5 + 0.3 * i for i in range(D)]}
PROPRIO_STATS = {"q01": [-1.0] * P, "q99": [2.0] * P}


def conf(group: str, name: str) -> dict:
    return yaml.safe_load((ROOT / "conf" / group / f"{name}.yaml").read_text())


def tiny_policy(head: str = "regression", seed: int = 0):
    bb = conf("backbone", "tiny_qwen")
    bb["vision"].update(hidden_size=32, intermediate_size=64, num_hidden_layers=1, num_attention_heads=2,
                        image_size=IMG, patch_size=16)
    bb["text"].update(hidden_size=32, intermediate_size=64, num_hidden_layers=2, num_attention_heads=2,
                      num_key_value_heads=1)
    hd = conf("head", head)
    hd.update(width=32, heads=2)
    if head == "regression":
        hd.update(num_queries=4, num_latents=4)
    else:
        hd["depth"] = 2
    return build_policy(bb, hd, conf("target", "action"), action_stats=ACTION_STATS, proprio_stats=PROPRIO_STATS,
                        chunk=K, action_dim=D, proprio_dim=P, num_views=2, image_size=IMG, instructions=INSTR,
                        seed=seed).eval()


def save_ckpt(policy, path: Path) -> Path:
    torch.save({"hyper_parameters": dict(policy.hparams), "state_dict": policy.state_dict()}, path)
    return path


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
