"""Demo files in the robomimic HDF5 layout (docs/architecture.md): write, read, validate.

Writing is kill-safe. ``DemoWriter(path)`` records into ``<path>.part/``, a directory holding one
small HDF5 file per finished demo (written as ``*.tmp`` and renamed, so a demo is either complete or
absent) and one JSON marker per failed attempt. ``finalize()`` merges them, in attempt order, into
``<path>.tmp``, validates it and renames it onto ``path``. So a reader never sees a half file: the
finished name exists only once the whole file is written, and ``*.part`` / ``*.tmp`` are refused.
"""

from __future__ import annotations

import json
import logging
import os
import re
import shutil
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from uvt.core.fileio import atomic_path, write_text_atomic
from uvt.data.keymap import KeyMap, axis_angle_to_quat, make_key_map

log = logging.getLogger(__name__)

PART_SUFFIX = ".part"
TMP_SUFFIX = ".tmp"
DEMO_RE = re.compile(r"^demo_(\d+)$")
_SHARD_RE = re.compile(r"^attempt_(\d+)\.hdf5$")
_FAIL_RE = re.compile(r"^attempt_(\d+)\.failed\.json$")
_META = "meta.json"


class DemoFileError(ValueError):
    """A demo file (or the data given to the writer) does not follow the layout."""


def demo_name(i: int) -> str:
    return f"demo_{i}"


def demo_index(name: str) -> int:
    m = DEMO_RE.match(name)
    if not m:
        raise DemoFileError(f"demo name {name!r} is not 'demo_<i>'")
    return int(m.group(1))


def split_demos(names: list[str], train_fraction: float, seed: int) -> tuple[list[str], list[str]]:
    """Seeded train/valid split of demo names. With >= 2 demos and train_fraction < 1, at least one
    demo goes to valid and one to train. Both lists come back in demo order."""
    if not 0.0 < train_fraction <= 1.0:
        raise ValueError(f"train_fraction must be in (0, 1], got {train_fraction}")
    n = len(names)
    n_valid = int(round(n * (1.0 - train_fraction)))
    if n >= 2 and train_fraction < 1.0:
        n_valid = min(max(n_valid, 1), n - 1)
    perm = np.random.default_rng(seed).permutation(n)
    valid_idx = set(perm[:n_valid].tolist())
    train = [nm for i, nm in enumerate(names) if i not in valid_idx]
    valid = [nm for i, nm in enumerate(names) if i in valid_idx]
    return train, valid


# ---------------------------------------------------------------------------------------------------
# Writer
# ---------------------------------------------------------------------------------------------------

def _as_float(name: str, x: Any, dtype, ndim: int) -> np.ndarray:
    """Float arrays are cast to the layout dtype; anything else is refused."""
    a = np.asarray(x)
    if a.dtype.kind != "f":
        raise DemoFileError(f"add_demo: {name}: expected a float array, got dtype {a.dtype}")
    if a.ndim != ndim:
        raise DemoFileError(f"add_demo: {name}: expected {ndim}-d, got shape {a.shape}")
    if not np.isfinite(a).all():
        raise DemoFileError(f"add_demo: {name}: contains NaN or inf")
    return a.astype(dtype, copy=False)


def _check_demo_arrays(actions, states, rewards, dones, obs, frames_later: bool = False) -> dict[str, np.ndarray]:
    """Validate what add_demo was given; return the arrays in layout dtypes, keyed by HDF5 path."""
    out = {"actions": _as_float("actions", actions, np.float32, 2)}
    T = out["actions"].shape[0]
    if T == 0:
        raise DemoFileError("add_demo: empty demo (actions has 0 steps)")
    out["states"] = _as_float("states", states, np.float64, 2)
    out["rewards"] = _as_float("rewards", rewards, np.float32, 1)
    d = np.asarray(dones)
    if d.ndim != 1 or d.dtype.kind not in "biu" or (d.size and not np.isin(d, (0, 1)).all()):
        raise DemoFileError(f"add_demo: dones: expected a 1-d bool/0-1 int array, got {d.dtype} {d.shape}")
    out["dones"] = d.astype(np.uint8)
    if not isinstance(obs, Mapping) or not obs:
        raise DemoFileError("add_demo: obs: expected a non-empty dict of arrays")
    for key, v in obs.items():
        a = np.asarray(v)
        if a.ndim == 4:  # images (T, H, W, 3)
            if a.dtype != np.uint8 or a.shape[-1] != 3:
                raise DemoFileError(f"add_demo: obs/{key}: expected uint8 (T, H, W, 3), got {a.dtype} {a.shape}")
            out[f"obs/{key}"] = a
        else:
            out[f"obs/{key}"] = _as_float(f"obs/{key}", a, np.float32, 2)
    for key, a in out.items():
        if a.shape[0] != T:
            raise DemoFileError(f"add_demo: {key}: length {a.shape[0]} != {T} steps of actions")
    if not _image_keys(obs) and not frames_later:
        raise DemoFileError("add_demo: obs: no camera frames (uint8 (T, H, W, 3)); got keys " + str(sorted(obs)))
    if _image_keys(obs) and frames_later:
        raise DemoFileError("add_demo: frames_later=True but obs has camera frames " + str(_image_keys(obs)))
    try:  # the proprio keys the reader needs, checked now rather than at finalize
        make_key_map(None).proprio_parts(list(obs))
    except KeyError as e:
        raise DemoFileError(f"add_demo: obs: {e.args[0]} (got keys {sorted(obs)})") from None
    return out


def _image_keys(obs: Mapping[str, Any]) -> list[str]:
    return [k for k, v in obs.items() if np.ndim(v) == 4]


def _write_demo_group(grp: h5py.Group, arrays: Mapping[str, np.ndarray], attrs: Mapping[str, Any]) -> None:
    for key, a in arrays.items():
        if a.ndim == 4:  # frames compress well; chunks of 16 frames keep random access cheap
            grp.create_dataset(key, data=a, chunks=(min(16, a.shape[0]), *a.shape[1:]),
                               compression="gzip", compression_opts=4)
        else:
            grp.create_dataset(key, data=a)
    for k, v in attrs.items():
        grp.attrs[k] = v


class DemoWriter:
    """Records one task's demos (see the module docstring for the kill-safety scheme)."""

    def __init__(self, path: str | os.PathLike, *, task: str, suite: str, instruction: str,
                 env_args: dict, resume: bool = True):
        self.path = Path(path)
        if self.path.exists():
            raise FileExistsError(f"{self.path}: already finalized; delete it to collect again")
        if not task or "/" in task:
            raise ValueError(f"DemoWriter: task must be a non-empty name without '/', got {task!r}")
        if not instruction or not instruction.strip():
            raise ValueError("DemoWriter: instruction is empty")
        if not isinstance(env_args, Mapping):
            raise TypeError(f"DemoWriter: env_args must be a dict, got {type(env_args).__name__}")
        self.meta = {"task": task, "suite": suite, "instruction": instruction,
                     "env_args": json.loads(json.dumps(dict(env_args)))}  # fails early if not JSON-able
        self.part = self.path.with_name(self.path.name + PART_SUFFIX)
        self._finalized = False
        if self.part.exists() and not resume:
            shutil.rmtree(self.part)
        if self.part.exists():
            self._resume()
        else:
            self.part.mkdir(parents=True)
            write_text_atomic(self.part / _META, json.dumps(self.meta))
            self._demos: dict[int, Path] = {}
            self._failures: dict[int, int] = {}

    def _resume(self) -> None:
        meta_file = self.part / _META
        if not meta_file.exists():
            raise DemoFileError(f"{self.part}: not a DemoWriter directory ({_META} missing)")
        old = json.loads(meta_file.read_text())
        for k, v in self.meta.items():
            if old.get(k) != v:
                raise ValueError(f"{self.part}: resuming with a different {k} ({old.get(k)!r} recorded, "
                                 f"{v!r} given); pass resume=False to start over")
        self._demos, self._failures = {}, {}
        for p in sorted(self.part.iterdir()):
            if p.name.endswith(TMP_SUFFIX):  # a demo (or marker) being written when the run was killed
                log.warning("%s: dropping half-written %s", self.part, p.name)
                p.unlink()
            elif m := _SHARD_RE.match(p.name):
                self._demos[int(m.group(1))] = p
            elif m := _FAIL_RE.match(p.name):
                self._failures[int(m.group(1))] = int(json.loads(p.read_text())["seed"])
        log.info("%s: resumed with %d demos, %d failures", self.part, len(self._demos), len(self._failures))

    # -- state -------------------------------------------------------------------------------
    @property
    def done_attempts(self) -> set[int]:
        return set(self._demos) | set(self._failures)

    @property
    def num_demos(self) -> int:
        return len(self._demos)

    @property
    def num_failures(self) -> int:
        return len(self._failures)

    def _check_attempt(self, attempt: int) -> int:
        if self._finalized:
            raise RuntimeError(f"{self.path}: writer already finalized")
        if isinstance(attempt, bool) or not isinstance(attempt, (int, np.integer)) or attempt < 0:
            raise ValueError(f"attempt must be an int >= 0, got {attempt!r}")
        if int(attempt) in self.done_attempts:
            raise ValueError(f"{self.part}: attempt {attempt} is already recorded")
        return int(attempt)

    # -- recording ---------------------------------------------------------------------------
    def add_demo(self, attempt: int, *, actions, states, rewards, dones, obs: dict[str, np.ndarray],
                 model_file: str, seed: int, frames_later: bool = False) -> None:
        """Record a successful attempt. ``frames_later=True``: ``obs`` holds proprio only, and the
        camera frames are rendered from ``states`` afterwards (``add_frames``) before ``finalize``."""
        attempt = self._check_attempt(attempt)
        arrays = _check_demo_arrays(actions, states, rewards, dones, obs, frames_later)
        if not isinstance(model_file, str) or not model_file:
            raise DemoFileError("add_demo: model_file must be a non-empty MJCF XML string")
        attrs = {"num_samples": int(arrays["actions"].shape[0]), "model_file": model_file,
                 "seed": int(seed), "attempt": attempt}
        final = self.part / f"attempt_{attempt:06d}.hdf5"
        with atomic_path(final) as tmp, h5py.File(tmp, "w") as f:
            _write_demo_group(f.create_group("demo"), arrays, attrs)
        self._demos[attempt] = final

    def frames_missing(self) -> list[int]:
        """Attempts recorded with ``frames_later=True`` whose frames are not rendered yet."""
        out = []
        for attempt, shard in sorted(self._demos.items()):
            with h5py.File(shard, "r") as f:
                if not _image_keys({k: v for k, v in f["demo/obs"].items()}):
                    out.append(attempt)
        return out

    def shard(self, attempt: int) -> Path:
        return self._demos[attempt]

    def add_frames(self, attempt: int, frames: Mapping[str, np.ndarray]) -> None:
        """Add the camera frames (``{"<camera>_image": uint8 (T, H, W, 3)}``) of a demo recorded with
        ``frames_later=True``: the shard is rewritten beside itself and renamed over (kill-safe)."""
        shard = self._demos[attempt]
        with atomic_path(shard) as tmp, h5py.File(shard, "r") as src, h5py.File(tmp, "w") as dst:
            T = int(src["demo"].attrs["num_samples"])
            src.copy(src["demo"], dst, name="demo")
            arrays = {}
            for key, v in frames.items():
                a = np.asarray(v)
                if a.dtype != np.uint8 or a.ndim != 4 or a.shape[0] != T or a.shape[-1] != 3:
                    raise DemoFileError(f"add_frames: {key}: expected uint8 ({T}, H, W, 3), got {a.dtype} {a.shape}")
                if key in dst["demo/obs"]:
                    raise DemoFileError(f"add_frames: attempt {attempt} already has obs/{key}")
                arrays[f"obs/{key}"] = a
            if not arrays:
                raise DemoFileError("add_frames: no frames given")
            _write_demo_group(dst["demo"], arrays, {})

    def add_failure(self, attempt: int, seed: int) -> None:
        attempt = self._check_attempt(attempt)
        write_text_atomic(self.part / f"attempt_{attempt:06d}.failed.json",
                           json.dumps({"attempt": attempt, "seed": int(seed)}))
        self._failures[attempt] = int(seed)

    def finalize(self, train_fraction: float = 0.9, split_seed: int = 0) -> Path:
        """Merge the recorded demos into ``path`` (demo_<i> in attempt order) with /mask/train|valid."""
        if self._finalized:
            raise RuntimeError(f"{self.path}: writer already finalized")
        if not self._demos:
            raise DemoFileError(f"{self.part}: no successful demo recorded; nothing to finalize")
        pending = self.frames_missing()
        if pending:
            raise DemoFileError(f"{self.part}: attempts {pending[:10]} have no camera frames yet (recorded with "
                                f"frames_later=True); render them (add_frames) before finalize")
        names = [demo_name(i) for i in range(len(self._demos))]
        train, valid = split_demos(names, train_fraction, split_seed)
        total = 0
        with atomic_path(self.path) as tmp:
            with h5py.File(tmp, "w") as out:
                data = out.create_group("data")
                for name, attempt in zip(names, sorted(self._demos)):
                    with h5py.File(self._demos[attempt], "r") as src:
                        src.copy(src["demo"], data, name=name)
                        total += int(src["demo"].attrs["num_samples"])
                data.attrs.update({
                    "env_args": json.dumps(self.meta["env_args"]), "total": total,
                    "task": self.meta["task"], "suite": self.meta["suite"],
                    "instruction": self.meta["instruction"],
                    "attempts": len(self.done_attempts), "failures": len(self._failures)})
                mask = out.create_group("mask")
                mask.create_dataset("train", data=np.array(train, dtype="S"))
                mask.create_dataset("valid", data=np.array(valid, dtype="S"))
            with h5py.File(tmp, "r") as f:  # validate against the cameras actually recorded
                cameras = _image_keys(f["data/demo_0/obs"])
            validate_file(tmp, {"cameras": cameras}, allow_partial_name=True)
        shutil.rmtree(self.part)
        self._finalized = True
        log.info("%s: %d demos, %d steps, %d failures", self.path, len(names), total, len(self._failures))
        return self.path

    def close(self) -> None:
        """Nothing is buffered (each demo is on disk when add_demo returns); kept for the protocol."""

    def __enter__(self) -> DemoWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


# ---------------------------------------------------------------------------------------------------
# Validation
# ---------------------------------------------------------------------------------------------------

@dataclass
class FileSummary:
    path: Path
    task: str
    suite: str | None
    instruction: str
    num_demos: int
    num_samples: int
    action_dim: int
    proprio_dim: int
    image_shape: tuple[int, int]                  # (H, W)
    cameras: tuple[str, ...]                      # obs keys, batch view order
    obs_shapes: dict[str, tuple[tuple[int, ...], str]]  # obs key -> (per-step shape, dtype)
    demo_lengths: dict[str, int] = field(default_factory=dict)
    has_mask: bool = False
    attempts: int | None = None
    failures: int | None = None


def _refuse_unfinished(path: Path, allow_partial_name: bool = False) -> None:
    if path.is_dir() or path.name.endswith(PART_SUFFIX):
        raise DemoFileError(f"{path}: an unfinished DemoWriter recording (.part), not a demo file; "
                            "finalize it first")
    if path.name.endswith(TMP_SUFFIX) and not allow_partial_name:
        raise DemoFileError(f"{path}: a temporary file of an unfinished write, not a demo file")
    if not path.is_file():
        raise DemoFileError(f"{path}: no such demo file")


def _open(path: Path) -> h5py.File:
    try:
        return h5py.File(path, "r")
    except OSError as e:
        raise DemoFileError(f"{path}: cannot open as HDF5 ({e})") from None


def _attr_str(v: Any) -> str:
    return v.decode() if isinstance(v, bytes) else str(v)


def sorted_demo_names(data: h5py.Group) -> list[str]:
    return sorted((k for k in data.keys() if DEMO_RE.match(k)), key=demo_index)


def _dataset(path: Path, grp: h5py.Group, demo: str, key: str) -> h5py.Dataset:
    obj = grp.get(key)
    if not isinstance(obj, h5py.Dataset):
        raise DemoFileError(f"{path}: {demo}: key {key!r} missing")
    return obj


def _expect(path, demo, key, ds, *, kinds: str, ndim: int, T: int | None, what: str, width=None):
    """One array's dtype kind, rank, length and (optionally) last-dim width."""
    ok = ds.dtype.kind in kinds and ds.ndim == ndim and (T is None or ds.shape[0] == T)
    if ok and width is not None:
        ok = ds.shape[-1] == width if isinstance(width, int) else ds.shape[-1] >= width[0]
    if not ok:
        raise DemoFileError(f"{path}: {demo}: key {key!r}: expected {what}, got {ds.dtype} {ds.shape}")


def validate_file(path: str | os.PathLike, key_map: KeyMap | str | Mapping | None = None,
                  *, allow_partial_name: bool = False) -> FileSummary:
    """Check a demo file against the layout and the key map; return what it holds. Raises
    DemoFileError naming the file, the demo, the key and what was expected."""
    path = Path(path)
    km = make_key_map(key_map)
    _refuse_unfinished(path, allow_partial_name)
    with _open(path) as f:
        data = f.get("data")
        if not isinstance(data, h5py.Group):
            raise DemoFileError(f"{path}: group '/data' missing")
        attrs = dict(data.attrs)
        if km.require_env_args:
            if "env_args" not in attrs:
                raise DemoFileError(f"{path}: /data attribute 'env_args' (JSON) missing")
            try:
                if not isinstance(json.loads(_attr_str(attrs["env_args"])), dict):
                    raise ValueError("not a JSON object")
            except ValueError as e:
                raise DemoFileError(f"{path}: /data attribute 'env_args': expected a JSON object ({e})") from None
        try:
            instruction = km.instruction(attrs)
        except (KeyError, ValueError) as e:
            raise DemoFileError(f"{path}: {e.args[0]}") from None
        names = sorted_demo_names(data)
        if not names:
            raise DemoFileError(f"{path}: /data holds no 'demo_<i>' groups")
        summary = FileSummary(path=path, task=file_task(path, attrs), suite=_opt_str(attrs.get("suite")),
                              instruction=instruction, num_demos=len(names), num_samples=0,
                              action_dim=-1, proprio_dim=-1, image_shape=(-1, -1), cameras=km.cameras,
                              obs_shapes={}, attempts=_opt_int(attrs.get("attempts")),
                              failures=_opt_int(attrs.get("failures")))
        for name in names:
            _validate_demo(path, km, data[name], name, summary)
        _validate_mask(path, f, set(names), summary)
    return summary


_ROLE_WIDTH = {"pos": 3, "quat": 4, "axis_angle": 3, "gripper": None}


def _validate_demo(path: Path, km: KeyMap, grp: h5py.Group, name: str, s: FileSummary) -> None:
    acts = _dataset(path, grp, name, km.actions)
    _expect(path, name, km.actions, acts, kinds="f", ndim=2, T=None, what="float (T, d)")
    T = acts.shape[0]
    if T == 0:
        raise DemoFileError(f"{path}: {name}: empty demo (key {km.actions!r} has 0 steps)")
    a = acts[()]
    if not np.isfinite(a).all():
        bad = int(np.argwhere(~np.isfinite(a))[0, 0])
        raise DemoFileError(f"{path}: {name}: key {km.actions!r}: NaN or inf at step {bad}")
    if s.action_dim not in (-1, a.shape[1]):
        raise DemoFileError(f"{path}: {name}: key {km.actions!r}: action dim {a.shape[1]} != {s.action_dim} "
                            "of earlier demos")
    s.action_dim = a.shape[1]
    for key, kinds, ndim, what in (("states", "f", 2, "float (T, S)"), ("rewards", "fiub", 1, "numeric (T,)"),
                                   ("dones", "iub", 1, "uint8/bool (T,)")):
        _expect(path, name, key, _dataset(path, grp, name, key), kinds=kinds, ndim=ndim, T=T,
                what=what.replace("T", str(T), 1))
    if "num_samples" in grp.attrs and int(grp.attrs["num_samples"]) != T:
        raise DemoFileError(f"{path}: {name}: attribute num_samples={int(grp.attrs['num_samples'])} != {T} steps")
    obs = grp.get("obs")
    if not isinstance(obs, h5py.Group):
        raise DemoFileError(f"{path}: {name}: group 'obs' missing")
    for key, ds in obs.items():  # every obs key, also the ones the key map does not read
        if isinstance(ds, h5py.Dataset) and (ds.ndim == 0 or ds.shape[0] != T):
            raise DemoFileError(f"{path}: {name}: key 'obs/{key}': length {ds.shape[:1]} != {T} steps of actions")
    _validate_cameras(path, km, obs, name, T, s)
    P = _validate_proprio(path, km, obs, name, T)
    if s.proprio_dim not in (-1, P):
        raise DemoFileError(f"{path}: {name}: proprio dim {P} != {s.proprio_dim} of earlier demos")
    s.proprio_dim = P
    for key, ds in obs.items():
        if isinstance(ds, h5py.Dataset):
            s.obs_shapes.setdefault(key, (tuple(ds.shape[1:]), str(ds.dtype)))
    s.demo_lengths[name] = T
    s.num_samples += T


def _validate_cameras(path: Path, km: KeyMap, obs: h5py.Group, name: str, T: int, s: FileSummary) -> None:
    for cam in km.cameras:
        if not isinstance(obs.get(cam), h5py.Dataset):
            raise DemoFileError(f"{path}: {name}: key 'obs/{cam}' missing (camera; present: {sorted(obs.keys())})")
        ds = obs[cam]
        if ds.dtype != np.uint8 or ds.ndim != 4 or ds.shape[0] != T or ds.shape[-1] != 3:
            raise DemoFileError(f"{path}: {name}: key 'obs/{cam}': expected uint8 ({T}, H, W, 3), "
                                f"got {ds.dtype} {ds.shape}")
        hw = tuple(ds.shape[1:3])
        if s.image_shape not in ((-1, -1), hw):
            raise DemoFileError(f"{path}: {name}: key 'obs/{cam}': frame size {hw} != {s.image_shape} "
                                "of the other cameras/demos")
        s.image_shape = hw


def _validate_proprio(path: Path, km: KeyMap, obs: h5py.Group, name: str, T: int) -> int:
    """Checks the proprio keys; returns the proprio width P."""
    try:
        parts = km.proprio_parts(list(obs.keys()))
    except KeyError as e:
        raise DemoFileError(f"{path}: {name}: proprio: {e.args[0]} (present: {sorted(obs.keys())})") from None
    P = 0
    for key, role, sl in parts:
        if role == "zeros":
            P += sl.stop
            continue
        ds = obs[key]
        if not isinstance(ds, h5py.Dataset):
            raise DemoFileError(f"{path}: {name}: key 'obs/{key}' is not a dataset")
        if sl is not None:  # a slice of a combined key (LIBERO ee_states = pos + axis-angle)
            width, shape = (sl.stop,), f"float ({T}, >={sl.stop})"
        else:
            width = _ROLE_WIDTH[role]
            shape = f"float ({T}, {width if width is not None else 'G'})"
        _expect(path, name, f"obs/{key}", ds, kinds="f", ndim=2, T=T, width=width, what=shape)
        if not np.isfinite(ds[()]).all():
            raise DemoFileError(f"{path}: {name}: key 'obs/{key}': NaN or inf")
        P += 4 if role in ("quat", "axis_angle") else (3 if role == "pos" else ds.shape[1])
    return P


def _validate_mask(path: Path, f: h5py.File, names: set[str], s: FileSummary) -> None:
    mask = f.get("mask")
    if mask is None:
        return
    for split in ("train", "valid"):
        if not isinstance(mask.get(split), h5py.Dataset):
            raise DemoFileError(f"{path}: key 'mask/{split}' missing")
        unknown = sorted(set(_attr_str(x) for x in mask[split][()]) - names)
        if unknown:
            raise DemoFileError(f"{path}: key 'mask/{split}': names no demo in /data: {unknown[:5]}")
    s.has_mask = True


def _opt_str(v: Any) -> str | None:
    return None if v is None else _attr_str(v)


def _opt_int(v: Any) -> int | None:
    return None if v is None else int(v)


def file_task(path: Path, attrs: Mapping[str, Any]) -> str:
    """The task name of a file: its 'task' attribute, else the file name without extension
    (LIBERO: without the trailing '_demo')."""
    if "task" in attrs:
        return _attr_str(attrs["task"])
    stem = path.name.split(".")[0]
    return stem[: -len("_demo")] if stem.endswith("_demo") else stem


# ---------------------------------------------------------------------------------------------------
# Reading
# ---------------------------------------------------------------------------------------------------

class DemoFile:
    """Read access to one validated demo file through a key map.

    ``DemoFile(path, key_map)`` validates first, so every accessor returns arrays of the documented
    shapes: ``actions(d)`` float32 (T, d), ``proprio(d)`` float32 (T, P), ``images(d)`` uint8
    (T, V, 3, H, W) in key-map camera order (rotated 180 degrees where the key map says so).
    """

    def __init__(self, path: str | os.PathLike, key_map: KeyMap | str | Mapping | None = None):
        self.path = Path(path)
        self.key_map = make_key_map(key_map)
        self.summary = validate_file(self.path, self.key_map)
        self._f = _open(self.path)
        self._data = self._f["data"]
        self.demo_names: list[str] = sorted_demo_names(self._data)

    task = property(lambda self: self.summary.task)
    suite = property(lambda self: self.summary.suite)
    instruction = property(lambda self: self.summary.instruction)

    @property
    def env_args(self) -> dict | None:
        raw = self._data.attrs.get("env_args")
        return None if raw is None else json.loads(_attr_str(raw))

    def __len__(self) -> int:
        return len(self.demo_names)

    def _grp(self, demo: str) -> h5py.Group:
        if demo not in self._data or not DEMO_RE.match(demo):
            raise KeyError(f"{self.path}: no demo {demo!r}; demos: {self.demo_names[:5]}... ({len(self)})")
        return self._data[demo]

    def num_samples(self, demo: str) -> int:
        return self.summary.demo_lengths[self._grp(demo).name.rsplit("/", 1)[-1]]

    def actions(self, demo: str) -> np.ndarray:
        return self._grp(demo)[self.key_map.actions][()].astype(np.float32)

    def states(self, demo: str) -> np.ndarray:
        return self._grp(demo)["states"][()]

    def rewards(self, demo: str) -> np.ndarray:
        return self._grp(demo)["rewards"][()]

    def dones(self, demo: str) -> np.ndarray:
        return self._grp(demo)["dones"][()]

    def demo_attrs(self, demo: str) -> dict[str, Any]:
        return {k: (_attr_str(v) if isinstance(v, bytes) else v) for k, v in self._grp(demo).attrs.items()}

    def proprio(self, demo: str) -> np.ndarray:
        obs = self._grp(demo)["obs"]
        cols = []
        T = self.num_samples(demo)
        for key, role, sl in self.key_map.proprio_parts(list(obs.keys())):
            if role == "zeros":  # absent gripper
                cols.append(np.zeros((T, sl.stop)))
                continue
            x = obs[key][()].astype(np.float64)
            x = x[:, sl] if sl is not None else x
            cols.append(axis_angle_to_quat(x) if role == "axis_angle" else x)
        return np.concatenate(cols, axis=1).astype(np.float32)

    def images(self, demo: str) -> np.ndarray:
        obs = self._grp(demo)["obs"]
        views = []
        for cam in self.key_map.cameras:
            x = obs[cam][()]                       # (T, H, W, 3)
            if self.key_map.flip_images:
                x = x[:, ::-1, ::-1]
            views.append(x.transpose(0, 3, 1, 2))  # (T, 3, H, W)
        return np.ascontiguousarray(np.stack(views, axis=1))

    def split(self, which: str) -> list[str] | None:
        """Demo names of /mask/<which> ('train' or 'valid') in demo order; None when the file has no mask."""
        if which not in ("train", "valid"):
            raise ValueError(f"split: expected 'train' or 'valid', got {which!r}")
        if "mask" not in self._f:
            return None
        names = {_attr_str(x) for x in self._f["mask"][which][()]}
        return [n for n in self.demo_names if n in names]

    def close(self) -> None:
        self._f.close()

    def __enter__(self) -> DemoFile:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
