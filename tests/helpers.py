"""What many tests share: the repository's paths, config composition, and running train.py."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from uvt.core.config import to_plain

ROOT = Path(__file__).resolve().parents[1]
CONF = ROOT / "conf"
# Launcher variables of an outer distributed job: a test's train.py must not think it is a rank of one.
_LAUNCH_VARS = ("SLURM_", "TORCHELASTIC", "LOCAL_RANK", "NODE_RANK", "WORLD_SIZE", "RANK", "MASTER_", "PL_")


def compose(overrides: Sequence[str] = (), *, hydra: bool = False, plain: bool = False):
    """``conf/train.yaml`` composed with ``overrides`` (``hydra``: with the hydra node; ``plain``: as a
    fresh DictConfig of the unresolved values, what uvt.pipeline receives from train.py)."""
    from hydra import compose as hydra_compose
    from hydra import initialize_config_dir

    with initialize_config_dir(str(CONF), version_base="1.3"):
        cfg = hydra_compose("train", overrides=list(overrides), return_hydra_config=hydra)
    return OmegaConf.create(to_plain(cfg, resolve=False)) if plain else cfg


def train_env(cache: Path | None = None, **extra: str) -> dict[str, str]:
    """The environment of a train.py subprocess: no outer launcher's variables, unbuffered output,
    headless rendering, and its own artifact cache when ``cache`` is given."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(_LAUNCH_VARS)}
    env.update(PYTHONUNBUFFERED="1", MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    if cache is not None:
        env["UVT_CACHE"] = str(cache)
    env.update(extra)
    return env


def train(tmp: Path, *args: str, cache: Path | None | bool = True, timeout: float = 900, check: int | None = 0,
          env: dict[str, str] | None = None, **kw) -> subprocess.CompletedProcess:
    """``python train.py <args> paths.output_dir=<tmp>/out`` in ``tmp``. ``cache``: True gives the run
    ``<tmp>/cache``, a path that one, False/None the caller's environment. ``check``: the exit status
    to assert (None: do not check)."""
    cache = tmp / "cache" if cache is True else (cache or None)
    cmd = [sys.executable, str(ROOT / "train.py"), *args, f"paths.output_dir={tmp / 'out'}"]
    res = subprocess.run(cmd, cwd=tmp, env=env or train_env(cache), capture_output=True, text=True,
                         timeout=timeout, **kw)
    if check is not None:
        assert res.returncode == check, f"rc={res.returncode}\n{res.stdout[-4000:]}\n{res.stderr[-4000:]}"
    return res


# --- small demo files ----------------------------------------------------------------------------------

H = W = 8


def demo_arrays(T: int, rng: np.random.Generator, *, action_dim: int = 7, arms: int = 1,
                gripper: bool = True) -> dict:
    """Small random arrays in the form DemoWriter.add_demo takes (float64 like robosuite's obs)."""
    obs = {"agentview_image": rng.integers(0, 256, (T, H, W, 3), dtype=np.uint8),
           "robot0_eye_in_hand_image": rng.integers(0, 256, (T, H, W, 3), dtype=np.uint8)}
    for a in range(arms):
        obs[f"robot{a}_eef_pos"] = rng.normal(size=(T, 3))
        obs[f"robot{a}_eef_quat"] = rng.normal(size=(T, 4))
        if gripper:
            obs[f"robot{a}_gripper_qpos"] = rng.normal(size=(T, 2))
    dones = np.zeros(T, dtype=np.uint8)
    dones[-1] = 1
    return dict(actions=rng.normal(size=(T, action_dim)), states=rng.normal(size=(T, 11)),
                rewards=rng.random(T), dones=dones, obs=obs, model_file="<mujoco model='m'/>",
                seed=int(rng.integers(1 << 30)))


def write_task_file(directory: Path, task: str, lengths, *, seed: int = 0, train_fraction: float = 0.5,
                    **kw) -> tuple[Path, list[dict]]:
    """A finished demo file <directory>/<task>.hdf5 with one demo per entry of ``lengths``."""
    from uvt.data.hdf5 import DemoWriter

    rng = np.random.default_rng(seed)
    demos = [demo_arrays(T, rng, **kw) for T in lengths]
    with DemoWriter(directory / f"{task}.hdf5", task=task, suite="test", instruction=f"do {task}",
                    env_args={"env_name": task, "env_kwargs": {}}) as w:
        for i, d in enumerate(demos):
            w.add_demo(i, **d)
        path = w.finalize(train_fraction=train_fraction, split_seed=seed)
    return path, demos


def write_libero_file(path: Path, lengths, *, rng, combined: bool = True, separate: bool = True, size: int = H,
                      instruction: str = "put the bowl on the plate") -> list[dict]:
    """A file in the layout LIBERO's create_dataset.py writes (no /mask, no task attr); frames ``size`` px."""
    import h5py

    demos = []
    with h5py.File(path, "w") as f:
        g = f.create_group("data")
        g.attrs["problem_info"] = json.dumps({"problem_name": "libero_tabletop_manipulation",
                                              "language_instruction": instruction})
        g.attrs["env_args"] = json.dumps({"type": 1, "env_name": "Libero_Tabletop_Manipulation"})
        g.attrs["macros_image_convention"] = "opengl"
        for i, T in enumerate(lengths):
            aa = rng.normal(size=(T, 3))
            d = {"agentview_rgb": rng.integers(0, 256, (T, size, size, 3), dtype=np.uint8),
                 "eye_in_hand_rgb": rng.integers(0, 256, (T, size, size, 3), dtype=np.uint8),
                 "pos": rng.normal(size=(T, 3)), "aa": aa, "gripper_states": rng.normal(size=(T, 2)),
                 "joint_states": rng.normal(size=(T, 7)), "actions": rng.normal(size=(T, 7))}
            demos.append(d)
            e = g.create_group(f"demo_{i}")
            e.create_dataset("actions", data=d["actions"])          # float64, as LIBERO stores it
            e.create_dataset("states", data=rng.normal(size=(T, 9)))
            e.create_dataset("rewards", data=np.zeros(T, np.uint8))  # LIBERO's rewards are uint8
            e.create_dataset("dones", data=np.zeros(T, np.uint8))
            e.attrs["num_samples"] = T
            e.attrs["model_file"] = "<mujoco/>"
            o = e.create_group("obs")
            for k in ("agentview_rgb", "eye_in_hand_rgb", "gripper_states", "joint_states"):
                o.create_dataset(k, data=d[k])
            if combined:
                o.create_dataset("ee_states", data=np.concatenate([d["pos"], aa], 1))
            if separate:
                o.create_dataset("ee_pos", data=d["pos"])
                o.create_dataset("ee_ori", data=aa)
    return demos


# --- tiny policies --------------------------------------------------------------------------------------

def conf(group: str, name: str) -> dict:
    """``conf/<group>/<name>.yaml`` as a plain dict."""
    import yaml

    return yaml.safe_load((CONF / group / f"{name}.yaml").read_text())


def micro_backbone(name: str = "tiny_qwen", image_size: int = 32) -> dict:
    """A tiny backbone config shrunk further, so tests stay fast on the same code path (``image_size``:
    its vision tower's, which the policy's frames are resized to)."""
    cfg = conf("backbone", name)
    cfg["vision"].update(hidden_size=32, intermediate_size=64, num_hidden_layers=1, num_attention_heads=2,
                         image_size=image_size, patch_size=16)
    cfg["text"].update(hidden_size=32, intermediate_size=64, num_hidden_layers=2, num_attention_heads=2,
                       num_key_value_heads=1)
    if name == "tiny_paligemma":
        cfg["text"]["head_dim"] = 16
    return cfg


def micro_head(name: str = "regression") -> dict:
    cfg = conf("head", name)
    cfg.update(width=32, heads=2)
    if name == "regression":
        cfg.update(num_queries=4, num_latents=4)
    else:
        cfg["depth"] = 2
    return cfg


def tiny_policy(target: str | dict = "action", *, backbone: str = "tiny_qwen", head: str = "regression",
                image_size: int = 32, vision_size: int = 32, **build_kw):
    """The one test policy builder: ``uvt.policy.build_policy`` with the micro backbone and head and
    ``conf/target/<target>.yaml`` (or a target dict), taking ``image_size`` px frames; ``build_kw`` are
    build_policy's other arguments."""
    from uvt.policy import build_policy

    tgt = conf("target", target) if isinstance(target, str) else target
    return build_policy(micro_backbone(backbone, vision_size), micro_head(head), tgt, image_size=image_size,
                        **build_kw)


def save_policy_ckpt(policy, path: Path) -> Path:
    """A VLAModule checkpoint of ``policy`` (hyperparameters and weights, what load_policy reads)."""
    import torch

    torch.save({"hyper_parameters": dict(policy.hparams), "state_dict": policy.state_dict()}, path)
    return path
