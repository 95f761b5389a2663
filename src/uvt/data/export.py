"""Write our demo files as a LeRobot dataset (v3.0), for LeRobot / openpi training.

``python -m uvt.data.export format=lerobot demos_dir=<dir of *.hdf5> out_dir=<new dataset root>
repo_id=<user>/<name>`` (more keys in conf/export.yaml). Every demo becomes one episode, written with
LeRobot's own ``LeRobotDataset.create / add_frame / save_episode``:

* each camera ``<cam>_image`` (or LIBERO's ``<cam>_rgb``) becomes the video feature
  ``observation.images.<cam>``, or an image feature with ``use_videos=false`` (lossless PNG);
* ``observation.state`` is our proprio, per arm ``[eef pos 3, eef quat xyzw 4, gripper 2]``;
* ``action`` is the robot-unit action. Smaller action dims (bimanual 12-d beside 14-d) are padded
  with zero columns, since a LeRobot feature has one shape;
* the task string is the file's instruction, and fps is 20 (robosuite's control_freq).

``meta/uvt.json`` records each episode's task name, split, action dim and source demo.
``uvt.data.lerobot`` reads it back, so the round trip keeps the names, the splits and the dims.
LeRobot itself ignores the file.

Kill-safe: the dataset is built in ``<out_dir>.part`` and renamed onto ``out_dir`` only when it is
complete. A dataset under the final name is therefore always whole, and readers refuse ``*.part``.
A killed export leaves the ``.part`` directory, which the next run deletes before it starts over.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from uvt.core.config import to_plain
from uvt.core.fileio import fsync_tree, swap_dir, write_text_atomic
from uvt.data.dataset import find_demo_files
from uvt.data.hdf5 import PART_SUFFIX, TMP_SUFFIX, DemoFile, DemoFileError
from uvt.data.keymap import make_key_map
from uvt.data.lerobot import SIDECAR, SIDECAR_VERSION, camera_feature, lerobot_api

log = logging.getLogger(__name__)

CONF_DIR = Path(__file__).resolve().parents[3] / "conf"
FORMATS = ("lerobot",)
VCODECS = ("libsvtav1", "h264", "hevc")   # what LeRobot's encoder accepts; libsvtav1 is its default
STATE = "observation.state"
ACTION = "action"


@dataclass
class ExportSummary:
    root: Path
    tasks: dict[str, int]        # task -> episodes
    episodes: int
    frames: int
    seconds: float

    @property
    def frames_per_second(self) -> float:
        return self.frames / self.seconds if self.seconds > 0 else float("inf")


def camera_name(obs_key: str) -> str:
    """robosuite camera of an obs key: 'agentview_image' -> 'agentview' (LIBERO: 'agentview_rgb')."""
    for suffix in ("_image", "_rgb"):
        if obs_key.endswith(suffix) and len(obs_key) > len(suffix):
            return obs_key[: -len(suffix)]
    return obs_key


def state_names(f: DemoFile) -> list[str]:
    """Names of the proprio columns, from the key map's parts for the file's obs keys."""
    obs = f.summary.obs_shapes          # obs key -> (per-step shape, dtype)
    names: list[str] = []
    for i, (key, role, sl) in enumerate(f.key_map.proprio_parts(list(obs))):
        arm = i // 3             # proprio_parts gives 3 parts per arm: pos, orientation, gripper
        if role == "pos":
            names += [f"robot{arm}_eef_pos_{c}" for c in "xyz"]
        elif role in ("quat", "axis_angle"):   # axis-angle is read as a quaternion
            names += [f"robot{arm}_eef_quat_{c}" for c in "xyzw"]
        else:
            width = sl.stop if role == "zeros" else int(obs[key][0][0])
            names += [f"robot{arm}_gripper_qpos_{j}" for j in range(width)]
    return names


def _robot_type(env_args: Mapping[str, Any] | None) -> str | None:
    robots = ((env_args or {}).get("env_kwargs") or {}).get("robots")
    if isinstance(robots, str):
        return robots.lower()
    if isinstance(robots, list) and robots:
        return "+".join(str(r).lower() for r in robots)
    return None


def _open_sources(demos_dir, key_map, tasks, fps) -> list[DemoFile]:
    """Every source file, validated and checked against each other and fps, before anything is written."""
    km = make_key_map(key_map)
    files = [DemoFile(p, km) for p in find_demo_files(demos_dir)]
    try:
        names = [f.task for f in files]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise DemoFileError(f"{demos_dir}: task(s) {dup} appear in more than one file")
        if tasks is not None:
            have = {f.task: f for f in files}
            missing = sorted(set(tasks) - set(have))
            if missing:
                raise DemoFileError(f"{demos_dir}: tasks {missing} not found; files hold {sorted(have)}")
            keep = [have[t] for t in tasks]
            for f in files:
                if f not in keep:
                    f.close()
            files = keep
        for attr, what in (("proprio_dim", "proprio dim"), ("image_shape", "image size (H, W)")):
            values = {f.path.name: getattr(f.summary, attr) for f in files}
            if len(set(values.values())) > 1:
                raise DemoFileError(f"{demos_dir}: files disagree on {what}: {values}; a LeRobot feature has one shape")
        for f in files:
            freq = (((f.env_args or {}).get("env_kwargs")) or {}).get("control_freq")
            if freq is not None and float(freq) != float(fps):
                raise ValueError(f"{f.path}: recorded at control_freq={freq} but fps={fps}; pass fps={freq}")
        return files
    except BaseException:
        for f in files:
            f.close()
        raise


def export_lerobot(demos_dir: str | os.PathLike, out_dir: str | os.PathLike, repo_id: str, *,
                   key_map: Any = None, tasks: Sequence[str] | None = None, fps: int = 20,
                   use_videos: bool = True, vcodec: str = "libsvtav1", overwrite: bool = False) -> ExportSummary:
    """Write every demo of the HDF5 files in ``demos_dir`` as one episode of a new LeRobot dataset at
    ``out_dir`` (see the module docstring). Everything is checked before the first frame is written."""
    out = Path(out_dir)
    if not isinstance(repo_id, str) or not repo_id.strip():
        raise ValueError(f"repo_id: expected a dataset name such as 'user/uvt_single_arm', got {repo_id!r}")
    if isinstance(fps, bool) or not isinstance(fps, int) or fps < 1:
        raise ValueError(f"fps: expected a positive int, got {fps!r}")
    if vcodec not in VCODECS:
        raise ValueError(f"vcodec={vcodec!r}; valid: {list(VCODECS)}")
    if out.name.endswith((PART_SUFFIX, TMP_SUFFIX)):
        raise ValueError(f"out_dir={out}: names ending in {PART_SUFFIX} / {TMP_SUFFIX} are for unfinished writes")
    if out.exists() and not overwrite:
        raise FileExistsError(f"{out}: already exists; delete it or pass overwrite=true")
    api = lerobot_api()
    files = _open_sources(demos_dir, key_map, tasks, fps)
    os.environ.setdefault("SVT_LOG", "1")   # SVT-AV1 prints its config per video at info level; errors only
    part = out.with_name(out.name + PART_SUFFIX)
    if part.exists():
        log.warning("%s: removing the leftover of a killed export", part)
        shutil.rmtree(part)
    part.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    from datasets.utils import logging as ds_logging

    bars = ds_logging.is_progress_bar_enabled()
    ds_logging.disable_progress_bar()   # LeRobot converts each episode with a progress bar of its own
    try:
        summary = _write(api, files, part, repo_id, fps, use_videos, vcodec)
    except BaseException:
        shutil.rmtree(part, ignore_errors=True)   # an exception leaves nothing; a kill leaves only .part
        raise
    finally:
        for f in files:
            f.close()
        if bars:
            ds_logging.enable_progress_bar()
    fsync_tree(part)
    swap_dir(part, out)   # overwrite: the old dataset is moved aside first, so one of the two is always whole
    summary.root, summary.seconds = out, time.time() - t0
    log.info("%s: %d episodes, %d frames of %d tasks in %.1f s (%.0f frames/s)", out, summary.episodes,
             summary.frames, len(summary.tasks), summary.seconds, summary.frames_per_second)
    return summary


def _write(api, files: list[DemoFile], part: Path, repo_id: str, fps: int, use_videos: bool,
           vcodec: str) -> ExportSummary:
    first = files[0]
    H, W = first.summary.image_shape
    cams = [camera_feature(camera_name(c)) for c in first.key_map.cameras]
    if len(set(cams)) != len(cams):
        raise ValueError(f"cameras {list(first.key_map.cameras)} map to repeated feature names {cams}")
    d = max(f.summary.action_dim for f in files)
    features = {c: {"dtype": "video" if use_videos else "image", "shape": (H, W, 3),
                    "names": ["height", "width", "channels"]} for c in cams}
    features[STATE] = {"dtype": "float32", "shape": (first.summary.proprio_dim,), "names": state_names(first)}
    features[ACTION] = {"dtype": "float32", "shape": (d,), "names": None}
    ds = api.LeRobotDataset.create(repo_id, fps=fps, features=features, root=part,
                                   robot_type=_robot_type(first.env_args), use_videos=use_videos, vcodec=vcodec)
    try:
        return _write_episodes(api, ds, files, part, repo_id, cams, d)
    except BaseException:
        # LeRobot buffers episode metadata and flushes it when the objects are collected, which would
        # re-create the .part directory after export_lerobot has removed it: drop the buffer first
        ds.meta.metadata_buffer.clear()
        ds.meta._close_writer()
        ds._close_writer()
        raise


def _write_episodes(api, ds, files: list[DemoFile], part: Path, repo_id: str, cams: list[str], d: int) -> ExportSummary:
    episodes: list[dict[str, Any]] = []
    per_task: dict[str, int] = {}
    frames = 0
    for f in files:
        train, valid = f.split("train"), f.split("valid")
        split_of = None if train is None else {**{n: "train" for n in train}, **{n: "valid" for n in valid}}
        names = f.demo_names if split_of is None else [n for n in f.demo_names if n in split_of]
        if len(names) < len(f.demo_names):
            log.warning("%s: %d demos are in neither mask/train nor mask/valid and are not exported",
                        f.path, len(f.demo_names) - len(names))
        t_file = time.time()
        for name in names:
            acts, prop, imgs = f.actions(name), f.proprio(name), f.images(name)
            if acts.shape[1] < d:
                acts = np.concatenate([acts, np.zeros((len(acts), d - acts.shape[1]), np.float32)], axis=1)
            hwc = imgs.transpose(0, 1, 3, 4, 2)   # (T, V, H, W, 3), what LeRobot stores
            for t in range(len(acts)):
                frame = {c: hwc[t, v] for v, c in enumerate(cams)}
                frame.update({STATE: prop[t], ACTION: acts[t], "task": f.instruction})
                ds.add_frame(frame)
            ds.save_episode(parallel_encoding=False)   # one encoder at a time: the cores are shared
            episodes.append({"episode_index": len(episodes), "task": f.task,
                             "split": None if split_of is None else split_of[name],
                             "action_dim": f.summary.action_dim, "source": f"{f.path.name}:{name}"})
            frames += len(acts)
        per_task[f.task] = len(names)
        log.info("%s: %d episodes in %.1f s", f.path.name, len(names), time.time() - t_file)
    ds.finalize()
    write_text_atomic(part / SIDECAR, json.dumps({"uvt_format": SIDECAR_VERSION, "episodes": episodes}, indent=1))
    images = part / "images"     # LeRobot's scratch PNGs: emptied per episode, the folders stay
    if images.is_dir() and not any(p.is_file() for p in images.rglob("*")):
        shutil.rmtree(images)
    meta = api.LeRobotDatasetMetadata(repo_id, root=part)   # what LeRobot reads back must be what we wrote
    if (meta.total_episodes, meta.total_frames) != (len(episodes), frames):
        raise RuntimeError(f"{part}: LeRobot reads {meta.total_episodes} episodes / {meta.total_frames} frames back, "
                           f"{len(episodes)} / {frames} were written")
    return ExportSummary(root=part, tasks=per_task, episodes=len(episodes), frames=frames, seconds=0.0)


def main(argv: Sequence[str] | None = None) -> ExportSummary:
    from hydra import compose, initialize_config_dir

    overrides = list(sys.argv[1:] if argv is None else argv)
    if not (CONF_DIR / "export.yaml").exists():
        raise FileNotFoundError(f"{CONF_DIR / 'export.yaml'} not found (run from a source checkout)")
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        cfg = to_plain(compose(config_name="export", overrides=overrides))
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    if cfg["format"] not in FORMATS:
        raise ValueError(f"format={cfg['format']!r}; valid: {list(FORMATS)}")
    for key in ("demos_dir", "out_dir", "repo_id"):
        if not cfg.get(key):
            raise ValueError(f"{key} is required: python -m uvt.data.export format=lerobot demos_dir=<dir of *.hdf5> "
                             "out_dir=<new dataset dir> repo_id=<user>/<name>")
    s = export_lerobot(cfg["demos_dir"], cfg["out_dir"], cfg["repo_id"], key_map=cfg.get("key_map"),
                       tasks=cfg.get("tasks"), fps=cfg["fps"], use_videos=bool(cfg["use_videos"]),
                       vcodec=cfg["vcodec"], overwrite=bool(cfg["overwrite"]))
    print(f"wrote {s.root}: {s.episodes} episodes, {s.frames} frames, tasks {s.tasks} "
          f"in {s.seconds:.1f} s ({s.frames_per_second:.0f} frames/s)")
    return s


if __name__ == "__main__":
    main()
