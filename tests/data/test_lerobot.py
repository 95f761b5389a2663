"""LeRobot datasets (v3.0): export of our HDF5 demos, reading back through the DataModule, LeRobot's
own loader on what we wrote, plain LeRobot datasets through a feature map, and the errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest
import torch

from uvt.data.datamodule import DemoDataModule
from uvt.data.export import export_lerobot
from uvt.data.export import main as export_main
from uvt.data.hdf5 import DemoFile, DemoFileError, DemoWriter
from uvt.data.lerobot import (
    SIDECAR,
    LeRobotDataError,
    lerobot_api,
    lerobot_demos_key,
    lerobot_task_names,
    load_lerobot_demos,
    make_feature_map,
)

ROOT = Path(__file__).resolve().parents[2]
H = W = 32           # the smoke image size; the smallest frames the pipeline trains on
# AV1 (LeRobot's libsvtav1, crf 30, yuv420p) on the frames below, measured: mean abs error <= 3.4 per
# demo at 20 fps (3.9 at 10 fps), p99 <= 24, PSNR 33.8 dB; a frame off by one is >= 8.9 off on average
MEAN_TOL, P99_TOL, PSNR_MIN = 4.5, 32, 30.0


@pytest.fixture(autouse=True)
def _datasets_cache(tmp_path, monkeypatch):
    """LeRobot loads parquet through `datasets`, which caches an Arrow copy; keep it in the test's tmp."""
    import datasets

    monkeypatch.setattr(datasets.config, "HF_DATASETS_CACHE", tmp_path / "hf_datasets")


def frames(T: int, rng: np.random.Generator, views: int = 2) -> list[np.ndarray]:
    """(T, H, W, 3) uint8 per view, like a rendered scene: smooth shading and a soft blob that moves
    4 px a frame, not noise (a video codec is judged on what it is for, and a frame off by one shows)."""
    yy, xx = np.mgrid[0:H, 0:W].astype(np.float32)
    out = []
    for v in range(views):
        base = np.stack([xx * 5 + 40 * v, yy * 4 + 30, (xx + yy) * 2 + 60], -1)
        x0, y0 = rng.uniform(6, W - 6, 2)
        clip = []
        for t in range(T):
            cx, cy = 6 + (x0 + 4 * t) % (W - 12), 6 + (y0 + 3 * t) % (H - 12)
            blob = np.exp(-((xx - cx) ** 2 + (yy - cy) ** 2) / (2 * 3.5 ** 2))[..., None]
            clip.append(base * (1 - blob) + blob * np.array([230, 80 + 60 * v, 50]))
        out.append(np.clip(np.round(clip), 0, 255).astype(np.uint8))
    return out


def write_task(directory: Path, task: str, lengths, *, seed=0, action_dim=7, arms=1, control_freq=20,
               instruction=None) -> Path:
    rng = np.random.default_rng(seed)
    with DemoWriter(directory / f"{task}.hdf5", task=task, suite="test", instruction=instruction or f"do {task}",
                    env_args={"env_name": task, "env_kwargs": {"robots": ["Panda"] * arms,
                                                               "control_freq": control_freq}}) as w:
        for i, T in enumerate(lengths):
            agent, wrist = frames(T, rng)
            obs = {"agentview_image": agent, "robot0_eye_in_hand_image": wrist}
            for a in range(arms):
                obs |= {f"robot{a}_eef_pos": rng.normal(size=(T, 3)), f"robot{a}_eef_quat": rng.normal(size=(T, 4)),
                        f"robot{a}_gripper_qpos": rng.normal(size=(T, 2))}
            dones = np.zeros(T, np.uint8)
            dones[-1] = 1
            w.add_demo(i, actions=rng.normal(size=(T, action_dim)), states=rng.normal(size=(T, 5)),
                       rewards=np.zeros(T), dones=dones, obs=obs, model_file="<mujoco/>", seed=i)
        return w.finalize(train_fraction=0.6, split_seed=seed)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """Two task files (Lift 3 demos, Stack 2) and their LeRobot export."""
    tmp = tmp_path_factory.mktemp("lerobot")
    src = tmp / "demos"
    src.mkdir()
    write_task(src, "Lift", [7, 11, 9], seed=0)
    write_task(src, "Stack", [6, 10], seed=1)
    import datasets

    old = datasets.config.HF_DATASETS_CACHE
    datasets.config.HF_DATASETS_CACHE = tmp / "hf_datasets"
    try:
        summary = export_lerobot(src, tmp / "ds", "uvt/test_export")
    finally:
        datasets.config.HF_DATASETS_CACHE = old
    return src, tmp / "ds", summary


def _source_demos(src: Path) -> dict[str, dict]:
    """'<file>:<demo>' -> the arrays and split of our HDF5 demo."""
    out = {}
    for p in sorted(src.glob("*.hdf5")):
        with DemoFile(p) as f:
            valid = set(f.split("valid"))
            for n in f.demo_names:
                out[f"{p.name}:{n}"] = {"task": f.task, "instruction": f.instruction, "actions": f.actions(n),
                                        "proprio": f.proprio(n), "images": f.images(n),
                                        "split": "valid" if n in valid else "train"}
    return out


def _dm(root, **kw) -> DemoDataModule:
    dm = DemoDataModule(root, format="lerobot", chunk=4, frame_gap=2, batch_size=4,
                        cameras=["agentview", "robot0_eye_in_hand"], **kw)
    dm.setup("fit")
    return dm


# --- round trip ----------------------------------------------------------------------------------------

def test_round_trip_keeps_actions_instructions_splits_and_images_within_codec_tolerance(exported):
    src, root, summary = exported
    assert summary.episodes == 5 and summary.frames == 7 + 11 + 9 + 6 + 10 and summary.tasks == {"Lift": 3, "Stack": 2}
    assert root.is_dir() and not root.with_name(root.name + ".part").exists()
    source = _source_demos(src)
    sidecar = json.loads((root / SIDECAR).read_text())["episodes"]
    dm = _dm(root)
    assert dm.tasks == ["Lift", "Stack"] and dm.instructions == ["do Lift", "do Stack"]
    assert (dm.action_dim, dm.proprio_dim) == (7, 9)
    seen = set()
    for split in ("train", "valid"):
        for demo in dm.demo_set.splits[split]:
            task, name = demo.key.split("/")
            ep = int(name.removeprefix("demo_"))   # the key carries LeRobot's episode_index
            s = source[sidecar[ep]["source"]]
            seen.add(sidecar[ep]["source"])
            assert task == s["task"] and dm.instructions[demo.task_id] == s["instruction"]
            assert s["split"] == split, demo.key
            np.testing.assert_array_equal(demo.actions, s["actions"])
            np.testing.assert_array_equal(demo.proprio, s["proprio"])
            assert demo.images.shape == s["images"].shape and demo.images.dtype == np.uint8
            got, want = demo.images.astype(np.float32), s["images"].astype(np.float32)
            err = np.abs(got - want)
            assert err.mean() < MEAN_TOL and np.percentile(err, 99) <= P99_TOL, (demo.key, err.mean())
            assert 10 * np.log10(255**2 / (err**2).mean()) > PSNR_MIN, demo.key
            for t in range(demo.length):   # each decoded frame is its own, not a neighbour's
                near = [u for u in (t - 1, t + 1) if 0 <= u < demo.length]
                assert all(np.abs(got[t] - want[t]).mean() < np.abs(got[t] - want[u]).mean()
                           for u in near), (demo.key, t)
    assert seen == set(source)          # every demo came back exactly once
    b = next(iter(dm.train_dataloader()))
    assert b["images"].dtype == torch.uint8 and tuple(b["images"].shape) == (4, 2, 3, H, W)
    assert all(d.split("/")[0] in ("Lift", "Stack") for d in b["demo"])
    assert b["actions"].shape == (4, 4, 7) and b["proprio"].shape == (4, 9)


def test_lerobot_itself_loads_the_export_offline(exported):
    src, root, _ = exported
    source = _source_demos(src)
    sidecar = json.loads((root / SIDECAR).read_text())["episodes"]
    ds = lerobot_api().LeRobotDataset("uvt/test_export", root=root)
    assert (ds.num_episodes, len(ds), ds.fps) == (5, 43, 20)
    assert sorted(ds.meta.tasks.index) == ["do Lift", "do Stack"]
    feats = ds.meta.features
    assert feats["observation.images.agentview"]["dtype"] == "video"
    assert tuple(feats["observation.images.agentview"]["shape"]) == (H, W, 3)
    assert feats["observation.state"]["names"][:4] == ["robot0_eef_pos_x", "robot0_eef_pos_y", "robot0_eef_pos_z",
                                                      "robot0_eef_quat_x"]
    assert ds.meta.robot_type == "panda"
    # LeRobot's own rows: task string, action and state of the source demo at that frame
    hf = ds.hf_dataset.with_format("numpy")[:]
    for i in (0, 8, 42):
        ep, t = int(hf["episode_index"][i]), int(hf["frame_index"][i])
        s = source[sidecar[ep]["source"]]
        np.testing.assert_array_equal(hf["action"][i], s["actions"][t])
        np.testing.assert_array_equal(hf["observation.state"][i], s["proprio"][t])
        assert ds.meta.tasks.iloc[int(hf["task_index"][i])].name == s["instruction"]
        assert abs(float(hf["timestamp"][i]) - t / 20) < 1e-6


def test_lerobot_decodes_the_frames_we_decode(exported):
    """LeRobotDataset[i] decodes with torchcodec (it needs FFmpeg's shared libraries); our reader with
    PyAV. Both must pick the same frame for each (episode, t)."""
    try:
        from torchcodec.decoders import VideoDecoder  # noqa: F401
    except (ImportError, OSError, RuntimeError) as e:
        pytest.skip(f"torchcodec does not load here ({type(e).__name__}); scripts/setup.sh installs it")
    _, root, _ = exported
    ds = lerobot_api().LeRobotDataset("uvt/test_export", root=root, video_backend="torchcodec")
    ours = {d.key: d for d in load_lerobot_demos(root).demos()}
    names = {0: "Lift", 1: "Lift", 2: "Lift", 3: "Stack", 4: "Stack"}
    for i in (0, 12, 30, 42):
        item = ds[i]
        ep, t = int(item["episode_index"]), int(item["frame_index"])
        theirs = (item["observation.images.robot0_eye_in_hand"].numpy() * 255).round().astype(np.uint8)
        mine = ours[f"{names[ep]}/demo_{ep}"].images[t, 1]
        assert np.abs(theirs.astype(int) - mine.astype(int)).max() <= 1, (ep, t)
        assert item["task"] == f"do {names[ep]}"


def test_images_instead_of_videos_are_lossless(exported, tmp_path):
    src, _, _ = exported
    export_lerobot(src, tmp_path / "png", "uvt/png", use_videos=False, tasks=["Stack"])
    info = json.loads((tmp_path / "png" / "meta" / "info.json").read_text())
    assert info["features"]["observation.images.agentview"]["dtype"] == "image"
    assert not (tmp_path / "png" / "videos").exists()
    source = _source_demos(src)
    got = load_lerobot_demos(tmp_path / "png")
    assert got.tasks == ["Stack"]
    for d in got.demos():
        s = source[f"Stack.hdf5:demo_{int(d.key.split('_')[-1])}"]
        np.testing.assert_array_equal(d.images, s["images"])


def test_mixed_action_dims_are_padded_and_sliced_back(tmp_path):
    src = tmp_path / "demos"
    src.mkdir()
    write_task(src, "TwoArmLift", [5, 6], action_dim=14, arms=2, seed=0)
    write_task(src, "TwoArmPegInHole", [4, 5], action_dim=12, arms=2, seed=1)
    export_lerobot(src, tmp_path / "ds", "uvt/bimanual")
    info = json.loads((tmp_path / "ds" / "meta" / "info.json").read_text())
    assert info["features"]["action"]["shape"] == [14] and info["features"]["observation.state"]["shape"] == [18]
    assert info["robot_type"] == "panda+panda"
    got = load_lerobot_demos(tmp_path / "ds", load_images=False)
    assert got.task_action_dims == [14, 12] and got.action_dim == 14 and got.proprio_dim == 18
    with DemoFile(src / "TwoArmPegInHole.hdf5") as f:
        peg = {f"TwoArmPegInHole/demo_{2 + i}": f.actions(n) for i, n in enumerate(f.demo_names)}
    for d in got.demos():
        if d.key in peg:
            np.testing.assert_array_equal(d.actions, peg[d.key])
    assert all(d.images is None for d in got.demos())


def test_a_libero_file_exports_upright_through_its_key_map(tmp_path):
    """LIBERO's own layout (key_map=libero): frames stored upside down, axis-angle orientation, no /mask."""
    import h5py

    src = tmp_path / "demos"
    src.mkdir()
    rng = np.random.default_rng(5)
    stored = []
    with h5py.File(src / "KITCHEN_SCENE1_put_the_bowl_on_the_plate_demo.hdf5", "w") as f:
        g = f.create_group("data")
        g.attrs["problem_info"] = json.dumps({"language_instruction": "put the bowl on the plate"})
        g.attrs["env_args"] = json.dumps({"type": 1, "env_name": "Libero_Tabletop_Manipulation"})
        for i, T in enumerate([5, 4, 6]):
            agent, wrist = frames(T, rng)
            e = g.create_group(f"demo_{i}")
            for k, v in (("actions", rng.normal(size=(T, 7))), ("states", rng.normal(size=(T, 9))),
                         ("rewards", np.zeros(T, np.uint8)), ("dones", np.zeros(T, np.uint8))):
                e.create_dataset(k, data=v)
            e.attrs["num_samples"] = T
            o = e.create_group("obs")
            for k, v in (("agentview_rgb", agent[:, ::-1, ::-1]), ("eye_in_hand_rgb", wrist[:, ::-1, ::-1]),
                         ("ee_states", rng.normal(size=(T, 6))), ("gripper_states", rng.normal(size=(T, 2)))):
                o.create_dataset(k, data=v)
            stored.append(agent)
    export_lerobot(src, tmp_path / "ds", "uvt/libero", key_map="libero", use_videos=False)
    info = json.loads((tmp_path / "ds" / "meta" / "info.json").read_text())
    assert {"observation.images.agentview", "observation.images.eye_in_hand"} <= set(info["features"])
    got = load_lerobot_demos(tmp_path / "ds", {"cameras": ["observation.images.agentview",
                                                           "observation.images.eye_in_hand"]},
                             train_fraction=0.6, split_seed=0)
    assert got.tasks == ["KITCHEN_SCENE1_put_the_bowl_on_the_plate"]
    assert got.instructions == ["put the bowl on the plate"] and got.proprio_dim == 9
    # no /mask in the source: the reader splits at read time, like the HDF5 reader would
    assert (len(got.splits["train"]), len(got.splits["valid"])) == (2, 1)
    for d in got.demos():
        ep = int(d.key.split("_")[-1])
        np.testing.assert_array_equal(d.images[:, 0].transpose(0, 2, 3, 1), stored[ep])   # upright again


# --- a LeRobot dataset that uvt did not write ---------------------------------------------------------

def _plain_dataset(root: Path, *, fps=10, state_dim=8):
    """A LIBERO-style LeRobot dataset written with LeRobot's API: its own feature names, 3 episodes of
    2 task strings, no meta/uvt.json."""
    feats = {"observation.images.image": {"dtype": "video", "shape": (H, W, 3),
                                          "names": ["height", "width", "channels"]},
             "observation.images.wrist_image": {"dtype": "video", "shape": (H, W, 3),
                                                "names": ["height", "width", "channels"]},
             "observation.state": {"dtype": "float32", "shape": (state_dim,), "names": None},
             "action": {"dtype": "float32", "shape": (7,), "names": None}}
    ds = lerobot_api().LeRobotDataset.create("someone/libero_like", fps=fps, features=feats, root=root)
    rng = np.random.default_rng(3)
    made = []
    for _ep, (T, task) in enumerate([(6, "Put the bowl on the plate."), (8, "open the drawer"),
                                     (5, "Put the bowl on the plate.")]):
        img, wrist = frames(T, rng)
        acts = rng.normal(size=(T, 7)).astype(np.float32)
        state = rng.normal(size=(T, state_dim)).astype(np.float32)
        for t in range(T):
            ds.add_frame({"observation.images.image": img[t], "observation.images.wrist_image": wrist[t],
                          "observation.state": state[t], "action": acts[t], "task": task})
        ds.save_episode(parallel_encoding=False)
        made.append((task, acts, state, img))
    ds.finalize()
    return made


LIBERO_MAP = {"cameras": ["observation.images.image", "observation.images.wrist_image"]}


def test_a_plain_lerobot_dataset_reads_through_a_feature_map(tmp_path):
    made = _plain_dataset(tmp_path / "ds")
    got = load_lerobot_demos(tmp_path / "ds", LIBERO_MAP, train_fraction=0.5, split_seed=0)
    # no recorded names: the slug of the task string; the instruction is the task string itself
    assert got.tasks == ["open_the_drawer", "put_the_bowl_on_the_plate"]
    assert got.instructions == ["open the drawer", "Put the bowl on the plate."]
    assert got.proprio_dim == 8 and got.action_dim == 7
    keys = sorted(d.key for d in got.demos())
    assert keys == ["open_the_drawer/demo_1", "put_the_bowl_on_the_plate/demo_0", "put_the_bowl_on_the_plate/demo_2"]
    # no recorded split: each task's episodes are split like a mask-less HDF5 file, one valid per 2 demos
    assert len(got.splits["valid"]) == 1 and len(got.splits["train"]) == 2
    for d in got.demos():
        ep = int(d.key.split("_")[-1])
        task, acts, state, img = made[ep]
        np.testing.assert_array_equal(d.actions, acts)
        np.testing.assert_array_equal(d.proprio, state)
        assert np.abs(d.images[:, 0].transpose(0, 2, 3, 1).astype(int) - img.astype(int)).mean() < MEAN_TOL
    assert lerobot_task_names(tmp_path / "ds") == got.tasks
    sub = load_lerobot_demos(tmp_path / "ds", LIBERO_MAP, tasks=["open_the_drawer"], load_images=False)
    assert [d.key for d in sub.demos()] == ["open_the_drawer/demo_1"] and sub.tasks == ["open_the_drawer"]


def test_state_features_are_concatenated_in_map_order(tmp_path):
    made = _plain_dataset(tmp_path / "ds")
    fm = {**LIBERO_MAP, "state": ["observation.state", "action"]}
    got = load_lerobot_demos(tmp_path / "ds", fm, load_images=False)
    assert got.proprio_dim == 15
    d = next(x for x in got.demos() if x.key.endswith("demo_1"))
    np.testing.assert_array_equal(d.proprio, np.concatenate([made[1][2], made[1][1]], axis=1))


# --- errors before any work --------------------------------------------------------------------------

def test_missing_info_json_is_refused_without_touching_the_directory(tmp_path):
    (tmp_path / "ds").mkdir()
    with pytest.raises(LeRobotDataError, match=r"not a LeRobot dataset: meta/info.json missing"):
        load_lerobot_demos(tmp_path / "ds")
    assert list((tmp_path / "ds").iterdir()) == []     # LeRobot would create meta/ and ask the hub
    with pytest.raises(LeRobotDataError, match="meta/info.json missing"):
        lerobot_demos_key(tmp_path / "ds")
    with pytest.raises(LeRobotDataError, match="no such LeRobot dataset"):
        load_lerobot_demos(tmp_path / "nothing")


def test_feature_map_errors_name_the_feature_and_list_what_the_dataset_has(exported):
    _, root, _ = exported
    with pytest.raises(LeRobotDataError, match=r"feature 'observation.images.image' \(feature_map.cameras\[0\]\) "
                                               r"is not in the dataset; it has: \['action', 'episode_index', "):
        load_lerobot_demos(root, LIBERO_MAP)
    with pytest.raises(LeRobotDataError, match=r"'observation.state' \(feature_map.cameras\[0\]\): expected a video or "
                                               r"image feature of shape \(H, W, 3\), got float32 \(9,\)"):
        load_lerobot_demos(root, {"cameras": ["observation.state"]})
    with pytest.raises(LeRobotDataError, match=r"'observation.images.agentview' \(feature_map.state\[0\]\): expected a "
                                               r"float vector of shape \(n,\), got video \(32, 32, 3\)"):
        load_lerobot_demos(root, {"state": "observation.images.agentview"})
    with pytest.raises(LeRobotDataError, match=r"tasks \['Push'\] not found; the dataset holds \['Lift', 'Stack'\]"):
        load_lerobot_demos(root, tasks=["Push"])
    with pytest.raises(ValueError, match=r"feature_map: unknown field\(s\) \['camera'\]; "
                                         r"valid: \['cameras', 'state', 'actions'\]"):
        make_feature_map({"camera": ["x"]})


def test_a_wrong_frame_size_in_the_video_is_refused(exported, tmp_path):
    import shutil

    _, root, _ = exported
    bad = tmp_path / "bad"
    shutil.copytree(root, bad)
    info = json.loads((bad / "meta/info.json").read_text())
    info["features"]["observation.images.agentview"]["shape"] = [16, 16, 3]
    info["features"]["observation.images.robot0_eye_in_hand"]["shape"] = [16, 16, 3]
    (bad / "meta/info.json").write_text(json.dumps(info))
    with pytest.raises(LeRobotDataError, match=r"file-000.mp4: frames are 32x32, meta/info.json says 16x16"):
        load_lerobot_demos(bad)


def test_datamodule_format_switch_checks_its_keys(exported, tmp_path):
    _, root, _ = exported
    with pytest.raises(ValueError, match=r"data.format='zarr'; valid: \['hdf5', 'lerobot'\]"):
        DemoDataModule(root, format="zarr")
    with pytest.raises(ValueError, match="data.key_map names HDF5 keys"):
        DemoDataModule(root, format="lerobot", key_map="libero")
    with pytest.raises(ValueError, match="data.feature_map names LeRobot features"):
        DemoDataModule(root, format="hdf5", feature_map=LIBERO_MAP)
    with pytest.raises(ValueError, match=r"names 1 features \['observation.images.agentview'\] but data.cameras has 2"):
        DemoDataModule(root, format="lerobot", cameras=["agentview", "robot0_eye_in_hand"],
                       feature_map={"cameras": ["observation.images.agentview"]})
    # from_config reads format and feature_map; the stats are not cached inside the dataset
    dm = DemoDataModule.from_config({"format": "lerobot", "feature_map": None, "cameras": ["agentview",
                                     "robot0_eye_in_hand"], "chunk": 2, "frame_gap": 1}, root, load_images=False)
    dm.setup()
    assert dm.norm_stats["num_steps"] == 43 and not list(root.rglob("uvt_stats_*.json"))


def test_sidecar_that_does_not_match_the_dataset_is_refused(exported, tmp_path):
    import shutil

    _, root, _ = exported
    bad = tmp_path / "bad"
    shutil.copytree(root, bad)
    side = json.loads((bad / SIDECAR).read_text())
    side["episodes"] = side["episodes"][:4]
    (bad / SIDECAR).write_text(json.dumps(side))
    with pytest.raises(LeRobotDataError, match=r"4 episodes recorded, the dataset has 5 \(delete meta/uvt.json"):
        load_lerobot_demos(bad)


# --- cache key ---------------------------------------------------------------------------------------

def test_demos_key_follows_the_files_and_the_feature_map(exported, tmp_path):
    import shutil

    _, root, _ = exported
    k = lerobot_demos_key(root)
    assert k == lerobot_demos_key(root) and len(k) == 16
    assert lerobot_demos_key(root, None, ["agentview", "robot0_eye_in_hand"]) != k
    assert (lerobot_demos_key(root, {"cameras": ["observation.images.agentview"]})
            != lerobot_demos_key(root, None, ["agentview", "robot0_eye_in_hand"]))
    copy = tmp_path / "copy"
    shutil.copytree(root, copy)      # copytree keeps mtimes: same content, same key
    assert lerobot_demos_key(copy) == k
    parquet = next((copy / "data").rglob("*.parquet"))
    os.utime(parquet, (parquet.stat().st_atime, parquet.stat().st_mtime + 5))
    assert lerobot_demos_key(copy) != k


# --- export: arguments and kill-safety ---------------------------------------------------------------

def test_export_refuses_bad_arguments_before_writing(exported, tmp_path):
    src, root, _ = exported
    with pytest.raises(FileExistsError, match="already exists; delete it or pass overwrite=true"):
        export_lerobot(src, root, "uvt/x")
    with pytest.raises(ValueError, match=r"vcodec='vp9'; valid: \['libsvtav1', 'h264', 'hevc'\]"):
        export_lerobot(src, tmp_path / "a", "uvt/x", vcodec="vp9")
    with pytest.raises(DemoFileError, match=r"tasks \['Push'\] not found"):
        export_lerobot(src, tmp_path / "a", "uvt/x", tasks=["Push"])
    with pytest.raises(ValueError, match=r"recorded at control_freq=20 but fps=10; pass fps=20"):
        export_lerobot(src, tmp_path / "a", "uvt/x", fps=10)
    with pytest.raises(ValueError, match=r"format='zarr'; valid: \['lerobot'\]"):
        export_main(["format=zarr", f"demos_dir={src}", f"out_dir={tmp_path / 'a'}", "repo_id=uvt/x"])
    with pytest.raises(ValueError, match="repo_id is required"):
        export_main(["format=lerobot", f"demos_dir={src}", f"out_dir={tmp_path / 'a'}"])
    assert not (tmp_path / "a").exists() and not (tmp_path / "a.part").exists()


def test_a_failed_export_leaves_nothing_and_overwrite_replaces_whole(exported, tmp_path, monkeypatch):
    src, _, _ = exported
    api = lerobot_api()
    real = api.LeRobotDataset.save_episode
    calls = []

    def fail_second(self, *a, **k):
        calls.append(1)
        if len(calls) == 2:
            raise RuntimeError("disk full")
        return real(self, *a, **k)

    monkeypatch.setattr(api.LeRobotDataset, "save_episode", fail_second)
    with pytest.raises(RuntimeError, match="disk full"):
        export_lerobot(src, tmp_path / "ds", "uvt/x", tasks=["Stack"])
    assert not (tmp_path / "ds").exists() and not (tmp_path / "ds.part").exists()
    monkeypatch.setattr(api.LeRobotDataset, "save_episode", real)
    export_lerobot(src, tmp_path / "ds", "uvt/x", tasks=["Stack"])
    export_lerobot(src, tmp_path / "ds", "uvt/x", tasks=["Lift"], overwrite=True)
    assert lerobot_task_names(tmp_path / "ds") == ["Lift"]
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith("ds")) == ["ds"]


def test_a_killed_export_leaves_only_a_part_dir_that_readers_refuse(exported, tmp_path):
    src, _, _ = exported
    out = tmp_path / "ds"
    script = textwrap.dedent(f"""
        import os, torch
        torch.set_num_threads(1)
        import datasets
        datasets.config.HF_DATASETS_CACHE = {str(tmp_path / "hf")!r}
        from uvt.data.lerobot import lerobot_api
        from uvt.data.export import export_lerobot
        api = lerobot_api()
        real = api.LeRobotDataset.save_episode
        def die_after_first(self, *a, **k):
            real(self, *a, **k)
            os._exit(9)               # a kill: no exception handler runs
        api.LeRobotDataset.save_episode = die_after_first
        export_lerobot({str(src)!r}, {str(out)!r}, "uvt/x")
    """)
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src") + os.pathsep + os.environ.get("PYTHONPATH", "")}
    res = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=300)
    assert res.returncode == 9, res.stderr[-2000:]
    part = out.with_name("ds.part")
    assert not out.exists() and (part / "meta" / "info.json").is_file()
    with pytest.raises(LeRobotDataError, match="an unfinished export"):
        load_lerobot_demos(part)
    export_lerobot(src, out, "uvt/x")             # starts over from the leftover
    assert not part.exists() and len(load_lerobot_demos(out, load_images=False).demos()) == 5
