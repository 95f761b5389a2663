"""LeRobot datasets (v3.0 layout: parquet + mp4 videos, ``meta/info.json``) read as a ``DemoSet``.

``load_lerobot_demos(root, feature_map)`` turns every episode of a local LeRobot dataset into one
``Demo``, so the DataModule, the codes/targets joins and every stage after it work unchanged.
The metadata, the episode index and the frame table are read with LeRobot's own dataset code (the
``lerobot-dataset`` package, module ``ledataset``). Video frames are decoded with PyAV, which brings
its own FFmpeg. LeRobot's ``pyav`` path goes through ``torchvision.io.VideoReader``, which recent
torchvision removed, and its ``torchcodec`` path needs system FFmpeg libraries. docs/data.md#lerobot
says why the package is installed without its dependencies and what that costs.

Demo keys. Episode ``e`` of task ``name`` is ``"<name>/demo_<e>"``. ``e`` is LeRobot's
``episode_index``, which counts across the whole dataset, so codes and targets stay keyed by
(episode, frame). The task name is the one ``uvt.data.export`` recorded in ``meta/uvt.json``. A
dataset without that file gets ``slug(task string)``: lowercase, with runs of other characters
turned into ``_``. The instruction is always LeRobot's task string.
"""

from __future__ import annotations

import dataclasses
import functools
import importlib.machinery
import importlib.util
import json
import logging
import os
import re
import sys
import types
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from uvt.core.config import digest
from uvt.data.demos import SPLITS, Demo, DemoSet
from uvt.data.hdf5 import PART_SUFFIX, TMP_SUFFIX, demo_name, split_demos

log = logging.getLogger(__name__)

PACKAGE = "lerobot-dataset==0.4.4"       # the tested release; installed with --no-deps (docs/data.md#lerobot)
INFO = "meta/info.json"
TASKS = "meta/tasks.parquet"
EPISODES_DIR = "meta/episodes"
SIDECAR = "meta/uvt.json"                # task names, splits and action dims written by uvt.data.export
SIDECAR_VERSION = 1
IMAGE_PREFIX = "observation.images."
# LeRobot's own default (LeRobotDataset.tolerance_s): a frame's timestamp must match a decoded frame this closely
TOLERANCE_S = 1e-4
REQUIRED = ("timestamp", "frame_index", "episode_index", "index", "task_index")


class LeRobotDataError(ValueError):
    """A LeRobot dataset (or the feature map naming its features) cannot be read as demos."""


# ---------------------------------------------------------------------------------------------------
# The LeRobot package
# ---------------------------------------------------------------------------------------------------

def _torchvision_stand_in() -> dict[str, types.ModuleType]:
    """What ``ledataset`` takes from torchvision when it is imported. PyPI's torchvision wheels are CUDA
    builds and fail to import beside our CPU torch. Installed anyway, they also break transformers'
    PaliGemma import, because transformers imports torchvision once it finds it. ledataset imports
    ``transforms`` for ``ToTensor`` (PIL frames of image-dtype features) and ``set_video_backend`` for
    its pyav path, which needs ``torchvision.io.VideoReader``. torchvision no longer has that class."""
    tv = types.ModuleType("torchvision")
    tr = types.ModuleType("torchvision.transforms")
    # a spec, so importlib.util.find_spec does not raise while the stand-in is registered
    tv.__spec__ = importlib.machinery.ModuleSpec("torchvision", None)
    tr.__spec__ = importlib.machinery.ModuleSpec("torchvision.transforms", None)

    class ToTensor:
        """torchvision's ToTensor for what LeRobot stores: (H, W, C) uint8 -> (C, H, W) float in [0, 1]."""

        def __call__(self, pic):
            import torch

            a = np.asarray(pic)
            a = a[:, :, None] if a.ndim == 2 else a
            t = torch.from_numpy(np.ascontiguousarray(a.transpose(2, 0, 1)))
            return t.float().div(255) if a.dtype == np.uint8 else t.float()

    def set_video_backend(backend):
        raise RuntimeError(
            f"LeRobot's video_backend={backend!r} decodes through torchvision.io.VideoReader, which is not "
            "available here; use video_backend='torchcodec' (needs FFmpeg's shared libraries) or read the "
            "dataset with uvt.data.lerobot.load_lerobot_demos (PyAV)")

    tr.ToTensor = ToTensor
    tv.transforms = tr
    tv.set_video_backend = set_video_backend
    return {"torchvision": tv, "torchvision.transforms": tr}


@functools.cache
def lerobot_api() -> types.SimpleNamespace:
    """LeRobot's dataset classes: ``LeRobotDataset``, ``LeRobotDatasetMetadata``, ``CODEBASE_VERSION``."""
    try:  # imported before the stand-in, so their own torchvision probes see the real environment
        import av  # noqa: F401
        import datasets  # noqa: F401
        import pandas  # noqa: F401
        import PIL.Image  # noqa: F401
        import pyarrow  # noqa: F401
    except ImportError as e:
        raise ImportError(f"LeRobot datasets need the package {e.name!r}; install uvt's lerobot dependencies "
                          "(scripts/setup.sh, docs/data.md#lerobot)") from e
    if importlib.util.find_spec("ledataset") is None:
        raise ImportError(f"LeRobot datasets need LeRobot's dataset code: pip install --no-deps {PACKAGE} "
                          "(docs/data.md#lerobot says why --no-deps)")
    has_torchvision = importlib.util.find_spec("torchvision") is not None
    stand_in = {} if has_torchvision else _torchvision_stand_in()
    added = [k for k in stand_in if k not in sys.modules]
    sys.modules.update({k: stand_in[k] for k in added})
    try:
        from ledataset.datasets import lerobot_dataset as lrd
    except Exception as e:
        if has_torchvision:
            raise ImportError(f"importing LeRobot's dataset code failed in torchvision ({type(e).__name__}: {e}). "
                              "PyPI's torchvision is a CUDA build that does not load beside a CPU torch; "
                              "uninstall it (uvt does not need it)") from e
        raise
    finally:
        for k in added:  # nothing outside ledataset ever sees the stand-in
            sys.modules.pop(k, None)
    return types.SimpleNamespace(LeRobotDataset=lrd.LeRobotDataset, LeRobotDatasetMetadata=lrd.LeRobotDatasetMetadata,
                                 CODEBASE_VERSION=lrd.CODEBASE_VERSION)


# ---------------------------------------------------------------------------------------------------
# Feature map
# ---------------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class FeatureMap:
    """Which LeRobot features become which batch keys. The instruction is always the LeRobot task string."""

    cameras: tuple[str, ...] = ("observation.images.agentview", "observation.images.robot0_eye_in_hand")
    state: tuple[str, ...] = ("observation.state",)   # concatenated, in this order, into proprio (T, P)
    actions: str = "action"

    def __post_init__(self):
        if not self.cameras:
            raise ValueError("feature_map.cameras: need at least one image or video feature")
        if not self.state:
            raise ValueError("feature_map.state: need at least one state feature")
        for field, names in (("cameras", self.cameras), ("state", self.state)):
            if len(set(names)) != len(names):
                raise ValueError(f"feature_map.{field}: a feature is named twice: {list(names)}")

    def to_dict(self) -> dict[str, Any]:
        return {"cameras": list(self.cameras), "state": list(self.state), "actions": self.actions}


def camera_feature(camera: str) -> str:
    """The LeRobot feature of a robosuite camera (``agentview`` -> ``observation.images.agentview``)."""
    return IMAGE_PREFIX + camera


def make_feature_map(spec: FeatureMap | Mapping[str, Any] | None = None,
                     cameras: Sequence[str] | None = None) -> FeatureMap:
    """A FeatureMap from a config value: ``null`` (uvt's export names) or a dict overriding some fields.
    ``cameras`` (the data config's robosuite camera names) sets ``observation.images.<camera>`` when
    the spec names no cameras of its own. ``state`` may be one feature name or a list of them."""
    if isinstance(spec, FeatureMap):
        return spec
    if spec is not None and not isinstance(spec, Mapping):
        raise TypeError(f"feature_map: expected null or a dict, got {type(spec).__name__} {spec!r}")
    fields = dict(spec or {})
    valid = [f.name for f in dataclasses.fields(FeatureMap)]
    unknown = sorted(set(fields) - set(valid))
    if unknown:
        raise ValueError(f"feature_map: unknown field(s) {unknown}; valid: {valid}")
    if "cameras" not in fields and cameras is not None:
        fields["cameras"] = [camera_feature(c) for c in cameras]
    for key in ("cameras", "state"):
        if key in fields:
            v = fields[key]
            fields[key] = (v,) if isinstance(v, str) else tuple(v)
    if "actions" in fields and not isinstance(fields["actions"], str):
        raise ValueError(f"feature_map.actions: expected one feature name, got {fields['actions']!r}")
    return FeatureMap(**fields)


def _hw(name: str, ft: Mapping[str, Any]) -> tuple[int, int] | None:
    """(H, W) of an image/video feature; None when its shape is not a 3-channel frame."""
    shape, names = tuple(ft.get("shape") or ()), list(ft.get("names") or [])
    if len(shape) != 3:
        return None
    if names[:1] == ["channels"]:       # (C, H, W) order, as some converted datasets declare it
        return (shape[1], shape[2]) if shape[0] == 3 else None
    return (shape[0], shape[1]) if shape[2] == 3 else None


def check_features(where: str, features: Mapping[str, Mapping[str, Any]], fm: FeatureMap) -> dict[str, Any]:
    """Check the map against info.json's features; return image size, camera dtypes, state/action widths.
    Raises LeRobotDataError naming the feature, what was expected and what the dataset has."""
    have = sorted(features)
    missing = [k for k in REQUIRED if k not in features]
    if missing:
        raise LeRobotDataError(f"{where}: LeRobot's index features {missing} missing from {INFO}")

    def get(name: str, role: str) -> Mapping[str, Any]:
        if name not in features:
            raise LeRobotDataError(f"{where}: feature {name!r} ({role}) is not in the dataset; it has: {have}")
        return features[name]

    hw, kinds = None, {}
    for i, cam in enumerate(fm.cameras):
        ft = get(cam, f"feature_map.cameras[{i}]")
        size = _hw(cam, ft)
        if ft.get("dtype") not in ("video", "image") or size is None:
            raise LeRobotDataError(f"{where}: feature {cam!r} (feature_map.cameras[{i}]): expected a video or image "
                                   f"feature of shape (H, W, 3), got {ft.get('dtype')} {tuple(ft.get('shape') or ())}")
        if hw not in (None, size):
            raise LeRobotDataError(f"{where}: feature {cam!r}: frame size {size} != {hw} of {fm.cameras[0]!r}; "
                                   "all cameras of a batch must share one size")
        hw, kinds[cam] = size, ft["dtype"]

    def vector(name: str, role: str) -> int:
        ft = get(name, role)
        shape = tuple(ft.get("shape") or ())
        if not str(ft.get("dtype", "")).startswith("float") or len(shape) != 1:
            raise LeRobotDataError(f"{where}: feature {name!r} ({role}): expected a float vector of shape (n,), "
                                   f"got {ft.get('dtype')} {shape}")
        return int(shape[0])

    widths = [vector(s, f"feature_map.state[{i}]") for i, s in enumerate(fm.state)]
    return {"image_shape": hw, "camera_dtype": kinds, "state_widths": widths,
            "action_dim": vector(fm.actions, "feature_map.actions")}


# ---------------------------------------------------------------------------------------------------
# Dataset root, metadata, task names
# ---------------------------------------------------------------------------------------------------

def _check_root(root: str | os.PathLike) -> tuple[Path, dict[str, Any]]:
    """The root's info.json, after checking it is a finished LeRobot v3 dataset with its index files."""
    root = Path(root)
    if root.name.endswith((PART_SUFFIX, TMP_SUFFIX)):
        raise LeRobotDataError(f"{root}: an unfinished export (the name ends in {PART_SUFFIX} / {TMP_SUFFIX}); "
                               "run the export again")
    if not root.is_dir():
        raise LeRobotDataError(f"{root}: no such LeRobot dataset directory")
    info_path = root / INFO
    if not info_path.is_file():
        raise LeRobotDataError(f"{root}: not a LeRobot dataset: {INFO} missing")
    try:
        info = json.loads(info_path.read_text())
    except ValueError as e:
        raise LeRobotDataError(f"{info_path}: not valid JSON ({e})") from None
    for key in ("codebase_version", "fps", "features", "total_episodes", "data_path"):
        if key not in info:
            raise LeRobotDataError(f"{info_path}: key {key!r} missing")
    version = str(info["codebase_version"])
    if not version.startswith("v3."):
        raise LeRobotDataError(f"{info_path}: codebase_version {version!r}; uvt reads the v3.x layout (convert older "
                               "datasets with LeRobot's convert_dataset_v21_to_v30)")
    if not (root / TASKS).is_file():
        raise LeRobotDataError(f"{root}: {TASKS} missing")
    if not sorted((root / EPISODES_DIR).glob("*/*.parquet")):
        raise LeRobotDataError(f"{root}: no episode index {EPISODES_DIR}/chunk-*/file-*.parquet")
    if int(info["total_episodes"]) < 1:
        raise LeRobotDataError(f"{info_path}: the dataset has no episodes")
    return root, info


def _metadata(root: Path):
    # Every file LeRobot reads for the metadata exists (_check_root), so it never falls back to the hub.
    api = lerobot_api()
    return api.LeRobotDatasetMetadata(_repo_id(root), root=root)


def _repo_id(root: Path) -> str:
    return f"local/{root.name}"     # LeRobot wants one; only its hub methods use it


def slug(text: str) -> str:
    """The task name of a task string without a recorded name: 'Lift the cube.' -> 'lift_the_cube'."""
    s = re.sub(r"[^0-9a-z]+", "_", text.lower()).strip("_")
    return s or "task"


def _episode_table(meta) -> dict[str, list]:
    return meta.episodes.with_format(None)[:]


def _read_sidecar(root: Path, num_episodes: int) -> list[dict] | None:
    path = root / SIDECAR
    if not path.is_file():
        return None
    hint = f"(delete {SIDECAR} to read the dataset as a plain LeRobot dataset)"
    try:
        side = json.loads(path.read_text())
    except ValueError as e:
        raise LeRobotDataError(f"{path}: not valid JSON ({e}) {hint}") from None
    if side.get("uvt_format") != SIDECAR_VERSION or not isinstance(side.get("episodes"), list):
        raise LeRobotDataError(f"{path}: expected uvt_format={SIDECAR_VERSION} with an 'episodes' list {hint}")
    eps = side["episodes"]
    if len(eps) != num_episodes:
        raise LeRobotDataError(f"{path}: {len(eps)} episodes recorded, the dataset has {num_episodes} {hint}")
    for i, e in enumerate(eps):
        task = e.get("task") if isinstance(e, dict) else None
        if not isinstance(task, str) or not task or "/" in task:
            raise LeRobotDataError(f"{path}: episodes[{i}].task: expected a name without '/', got {task!r}")
        if e.get("split") not in (*SPLITS, None):
            raise LeRobotDataError(f"{path}: episodes[{i}].split: expected one of {[*SPLITS, None]}, "
                                   f"got {e.get('split')!r}")
    return eps


def _episode_tasks(root: Path, meta, table: Mapping[str, list], sidecar: list[dict] | None) -> list[tuple[str, str]]:
    """(task name, instruction) per episode, in episode order."""
    out, multi = [], []
    for i, tasks in enumerate(table["tasks"]):
        if not tasks:
            raise LeRobotDataError(f"{root}: episode {table['episode_index'][i]} has no task string")
        if len(tasks) > 1:
            multi.append(table["episode_index"][i])
        out.append(tasks[0])
    if multi:
        log.warning("%s: episodes %s have several task strings; their instruction is the first", root, multi[:5])
    if sidecar is not None:
        names = [e["task"] for e in sidecar]
    else:
        names = [slug(s) for s in out]
    # one instruction per task name: the DataModule keys instructions by task
    seen: dict[str, str] = {}
    for (ep, name, ins) in zip(table["episode_index"], names, out):
        if seen.setdefault(name, ins) != ins:
            src = f"{SIDECAR} names" if sidecar is not None else "the slugs of"
            raise LeRobotDataError(f"{root}: task name {name!r} ({src} episode {ep}) stands for two task strings, "
                                   f"{seen[name]!r} and {ins!r}")
    return list(zip(names, out))


def lerobot_task_names(root: str | os.PathLike) -> list[str]:
    """The task names of a dataset's episodes (sorted), e.g. for paraphrase lookup; reads metadata only."""
    root, info = _check_root(root)
    meta = _metadata(root)
    table = _episode_table(meta)
    sidecar = _read_sidecar(root, len(table["episode_index"]))
    return sorted({n for n, _ in _episode_tasks(root, meta, table, sidecar)})


def _dataset_files(root: Path) -> list[Path]:
    files = [root / INFO, root / TASKS, *(root / EPISODES_DIR).glob("*/*.parquet"), root / SIDECAR]
    files += (root / "data").glob("*/*.parquet")
    files += (root / "videos").glob("*/*/*.mp4")
    return sorted(p for p in files if p.is_file())


def lerobot_demos_key(root: str | os.PathLike, feature_map: Any = None, cameras: Sequence[str] | None = None) -> str:
    """Cache key of a LeRobot dataset used as ``data.demos_dir``: the relative paths, sizes and mtimes
    of its metadata, parquet and video files (what ``stages.external_demos_key`` does for HDF5 files).
    Pass the data config's ``feature_map`` and ``cameras`` too, so that reading other features is a new key."""
    root, _ = _check_root(root)
    sig: list[Any] = [(str(p.relative_to(root)), p.stat().st_size, int(p.stat().st_mtime))
                      for p in _dataset_files(root)]
    if feature_map is not None or cameras is not None:
        sig.append(make_feature_map(feature_map, cameras).to_dict())
    return digest(sig, stable=False)   # as these keys were always made: cached demos keep their keys


# ---------------------------------------------------------------------------------------------------
# Frames
# ---------------------------------------------------------------------------------------------------

def _decode_at(path: Path, times: np.ndarray, hw: tuple[int, int], where: str) -> np.ndarray:
    """The frames of the video at ``times`` (seconds, any order): (n, H, W, 3) uint8. One pass from a
    seek to the earliest time; each time must match a frame's timestamp within TOLERANCE_S."""
    import av

    order = np.argsort(times, kind="stable")
    st = times[order]
    out = np.empty((len(times), hw[0], hw[1], 3), np.uint8)
    filled = np.zeros(len(times), bool)
    with av.open(str(path)) as container:
        stream = container.streams.video[0]
        if (stream.height, stream.width) != tuple(hw):
            raise LeRobotDataError(f"{where}: {path}: frames are {stream.height}x{stream.width}, "
                                   f"{INFO} says {hw[0]}x{hw[1]}")
        stream.thread_type = "AUTO"
        if st[0] > 0:
            container.seek(int(st[0] / stream.time_base), stream=stream, backward=True, any_frame=False)
        j = 0
        for frame in container.decode(stream):
            if frame.time is None:
                continue
            t = float(frame.time)
            lo = np.searchsorted(st, t - TOLERANCE_S, "left")
            hi = np.searchsorted(st, t + TOLERANCE_S, "right")
            if hi > lo:
                rgb = frame.to_ndarray(format="rgb24")
                out[order[lo:hi]] = rgb
                filled[order[lo:hi]] = True
            j = max(j, hi)
            if j == len(st) or t > st[-1] + TOLERANCE_S:
                break
    if not filled.all():
        bad = float(times[np.flatnonzero(~filled)[0]])
        raise LeRobotDataError(f"{where}: {path}: no frame at timestamp {bad:.4f}s (tolerance {TOLERANCE_S}s); "
                               "the video and the parquet timestamps disagree")
    return out


def _as_hwc(x: Any, cam: str, hw: tuple[int, int], where: str) -> np.ndarray:
    a = np.asarray(x)
    if a.ndim == 3 and a.shape[0] == 3 and a.shape[-1] != 3:
        a = a.transpose(1, 2, 0)
    if a.shape != (*hw, 3):
        raise LeRobotDataError(f"{where}: feature {cam!r}: frame of shape {a.shape}, expected ({hw[0]}, {hw[1]}, 3)")
    if a.dtype != np.uint8:  # float frames in [0, 1]
        a = np.clip(np.round(a * 255.0), 0, 255).astype(np.uint8)
    return a


# ---------------------------------------------------------------------------------------------------
# Reading
# ---------------------------------------------------------------------------------------------------

def load_lerobot_demos(root: str | os.PathLike, feature_map: Any = None, *, cameras: Sequence[str] | None = None,
                       tasks: Sequence[str] | None = None, load_images: bool = True, train_fraction: float = 0.9,
                       split_seed: int = 0) -> DemoSet:
    """Every episode of the LeRobot dataset at ``root`` as a Demo (see the module docstring for keys and
    names). The split comes from ``meta/uvt.json`` where the export recorded one. Otherwise each task's
    episodes are split with ``split_demos(train_fraction, split_seed)``, like a mask-less HDF5 file.
    The metadata, the features, the shapes and the files are checked before any frame is read."""
    fm = make_feature_map(feature_map, cameras)
    root, info = _check_root(root)
    where = str(root)
    spec = check_features(where, info["features"], fm)
    fps = float(info["fps"])
    meta = _metadata(root)
    table = _episode_table(meta)
    episodes = [int(e) for e in table["episode_index"]]
    sidecar = _read_sidecar(root, len(episodes))
    ep_tasks = _episode_tasks(root, meta, table, sidecar)
    names = sorted({n for n, _ in ep_tasks})
    if tasks is not None:
        missing = sorted(set(tasks) - set(names))
        if missing:
            raise LeRobotDataError(f"{where}: tasks {missing} not found; the dataset holds {names}")
        names = list(tasks)
    task_id = {n: i for i, n in enumerate(names)}
    instructions = {n: ins for n, ins in ep_tasks}
    row_of = {e: i for i, e in enumerate(episodes)}
    chosen = [e for e, (n, _) in zip(episodes, ep_tasks) if n in task_id]
    d = spec["action_dim"]
    task_dims = {n: d for n in names}
    if sidecar is not None:  # the export pads smaller action dims (bimanual 12-d beside 14-d) with zeros
        recorded: dict[str, int] = {}
        for e in chosen:
            dim, name = sidecar[row_of[e]].get("action_dim", d), ep_tasks[row_of[e]][0]
            if isinstance(dim, bool) or not isinstance(dim, int) or not 1 <= dim <= d:
                raise LeRobotDataError(f"{root / SIDECAR}: episodes[{row_of[e]}].action_dim={dim!r}: expected 1..{d}")
            if recorded.setdefault(name, dim) != dim:
                raise LeRobotDataError(f"{root / SIDECAR}: task {name!r} has episodes of action dim "
                                       f"{recorded[name]} and {dim}")
        task_dims.update(recorded)
    for e in chosen:  # every file the frames come from, before reading any of them
        files = [meta.get_data_file_path(row_of[e])]
        files += [meta.get_video_file_path(row_of[e], c) for c, k in spec["camera_dtype"].items() if k == "video"]
        for f in files:
            if not (root / f).is_file():
                raise LeRobotDataError(f"{where}: episode {e}: file {f} missing")

    api = lerobot_api()
    subset = None if len(chosen) == len(episodes) else chosen
    lds = api.LeRobotDataset(_repo_id(root), root=root, episodes=subset, download_videos=False)
    image_cams = [c for c, k in spec["camera_dtype"].items() if k == "image" and load_images]
    cols = list(dict.fromkeys(["episode_index", "frame_index", "timestamp", fm.actions, *fm.state, *image_cams]))
    frame_table = lds.hf_dataset.select_columns(cols).with_format("numpy")[:]
    ep_col = np.asarray(frame_table["episode_index"])
    order = np.lexsort((np.asarray(frame_table["frame_index"]), ep_col))
    starts = np.searchsorted(ep_col[order], chosen, "left")
    ends = np.searchsorted(ep_col[order], chosen, "right")

    demos: dict[int, dict[str, Any]] = {}
    for e, s0, s1 in zip(chosen, starts, ends):
        rows = order[s0:s1]
        T = int(table["length"][row_of[e]])
        frame_index = np.asarray(frame_table["frame_index"])[rows]
        if len(rows) != T or not np.array_equal(frame_index, np.arange(T)):
            raise LeRobotDataError(f"{where}: episode {e}: the frame table holds frames {frame_index[:5].tolist()}... "
                                   f"({len(rows)}), the episode index says 0..{T - 1}")
        name = ep_tasks[row_of[e]][0]
        acts = np.asarray(frame_table[fm.actions])[rows].astype(np.float32)
        real = task_dims[name]
        if real < d:
            if np.any(acts[:, real:] != 0):
                raise LeRobotDataError(f"{where}: episode {e}: {SIDECAR} says action dim {real}, but columns "
                                       f"{real}..{d - 1} of {fm.actions!r} are not zero padding")
            acts = np.ascontiguousarray(acts[:, :real])
        prop = np.concatenate([np.asarray(frame_table[s])[rows].reshape(T, -1) for s in fm.state],
                              axis=1).astype(np.float32)
        for what, a in (("actions", acts), ("state", prop)):
            if not np.isfinite(a).all():
                bad = int(np.argwhere(~np.isfinite(a))[0, 0])
                raise LeRobotDataError(f"{where}: episode {e}: {what}: NaN or inf at frame {bad}")
        demos[e] = {"name": name, "actions": acts, "proprio": prop,
                    "timestamps": np.asarray(frame_table["timestamp"], dtype=np.float64)[rows], "rows": rows}

    if load_images:
        _attach_frames(root, meta, table, row_of, demos, fm, spec, frame_table, fps, where)

    out = DemoSet(files=[root], tasks=names, instructions=[instructions[n] for n in names],
                  splits={s: [] for s in SPLITS}, action_dim=max(task_dims.values()),
                  task_action_dims=[task_dims[n] for n in names], proprio_dim=int(sum(spec["state_widths"])))
    split_of = _splits(root, sidecar, row_of, demos, names, train_fraction, split_seed)
    for e in chosen:
        dm = demos[e]
        out.splits[split_of[e]].append(Demo(key=f"{dm['name']}/{demo_name(e)}", task_id=task_id[dm["name"]],
                                            actions=dm["actions"], proprio=dm["proprio"], images=dm.get("images")))
    image_mb = sum(x.images.nbytes for x in out.demos() if x.images is not None) / 2**20
    log.info("%s: LeRobot dataset, %d tasks, %d train / %d valid episodes, %d frames; images in memory: %.1f MB",
             root, len(names), len(out.splits["train"]), len(out.splits["valid"]),
             sum(x.length for x in out.demos()), image_mb)
    return out


def _attach_frames(root, meta, table, row_of, demos, fm, spec, frame_table, fps, where) -> None:
    """demos[e]['images'] = (T, V, 3, H, W) uint8, decoding each video file once for all its episodes."""
    hw = spec["image_shape"]
    per_cam: dict[str, dict[int, np.ndarray]] = {}
    for cam in fm.cameras:
        frames: dict[int, np.ndarray] = {}
        if spec["camera_dtype"][cam] == "image":
            col = frame_table[cam]
            for e, dm in demos.items():
                frames[e] = np.stack([_as_hwc(col[r], cam, hw, f"{where}: episode {e}") for r in dm["rows"]])
        else:
            by_file: dict[Path, list[int]] = {}
            for e in demos:
                by_file.setdefault(root / meta.get_video_file_path(row_of[e], cam), []).append(e)
            for path, eps in by_file.items():
                starts = [float(table[f"videos/{cam}/from_timestamp"][row_of[e]]) for e in eps]
                times = np.concatenate([s + demos[e]["timestamps"] for s, e in zip(starts, eps)])
                got = _decode_at(path, times, hw, f"{where}: feature {cam!r}")
                pos = 0
                for e in eps:
                    T = len(demos[e]["timestamps"])
                    frames[e], pos = got[pos:pos + T], pos + T
        per_cam[cam] = frames
    for e, dm in demos.items():
        dm["images"] = np.ascontiguousarray(np.stack([per_cam[c][e] for c in fm.cameras],
                                                     axis=1).transpose(0, 1, 4, 2, 3))


def _splits(root, sidecar, row_of, demos, names, train_fraction, split_seed) -> dict[int, str]:
    """Episode -> 'train' | 'valid': recorded by the export, else seeded per task."""
    out: dict[int, str] = {}
    unsplit: dict[str, list[int]] = {n: [] for n in names}
    for e, dm in demos.items():
        s = sidecar[row_of[e]].get("split") if sidecar is not None else None
        if s is None:
            unsplit[dm["name"]].append(e)
        else:
            out[e] = s
    for _name, eps in unsplit.items():
        if eps:
            train, _ = split_demos([demo_name(e) for e in eps], train_fraction, split_seed)
            keep = set(train)
            out.update({e: "train" if demo_name(e) in keep else "valid" for e in eps})
    if len(unsplit) and any(unsplit.values()):
        log.info("%s: no recorded split for %d episodes; split per task with train_fraction=%s, seed=%s",
                 root, sum(len(v) for v in unsplit.values()), train_fraction, split_seed)
    return out
