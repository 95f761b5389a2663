"""Demo files: writer round trip, kill-safety, validation, LIBERO key map."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap
from pathlib import Path

import h5py
import numpy as np
import pytest

from helpers import H, W, demo_arrays, write_libero_file, write_task_file
from uvt.data.hdf5 import DemoFile, DemoFileError, DemoWriter, split_demos, validate_file
from uvt.data.keymap import LIBERO, axis_angle_to_quat, make_key_map


def _writer(path: Path, **kw) -> DemoWriter:
    return DemoWriter(path, task="Lift", suite="single_arm", instruction="lift the cube",
                      env_args={"env_name": "Lift"}, **kw)


# --- writer ------------------------------------------------------------------------------------------

def test_writer_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    d0, d2, d3 = (demo_arrays(T, rng) for T in (5, 7, 4))
    path = tmp_path / "Lift.hdf5"
    with _writer(path) as w:
        w.add_demo(2, **d2)          # out of order: numbering follows the attempt index
        w.add_failure(1, seed=11)
        w.add_demo(0, **d0)
        w.add_demo(3, **d3)
        assert w.done_attempts == {0, 1, 2, 3} and w.num_demos == 3
        assert not path.exists()     # nothing under the final name before finalize
        assert w.finalize(train_fraction=0.5, split_seed=0) == path
    assert not Path(str(path) + ".part").exists()

    s = validate_file(path)
    assert (s.num_demos, s.num_samples, s.action_dim, s.proprio_dim, s.image_shape) == (3, 16, 7, 9, (H, W))
    assert (s.task, s.suite, s.instruction, s.attempts, s.failures) == ("Lift", "single_arm", "lift the cube", 4, 1)
    with h5py.File(path) as f:
        assert json.loads(f["data"].attrs["env_args"]) == {"env_name": "Lift"}
        assert int(f["data"].attrs["total"]) == 16
        assert f["data/demo_0/actions"].dtype == np.float32 and f["data/demo_0/states"].dtype == np.float64
        assert f["data/demo_0/dones"].dtype == np.uint8 and f["data/demo_0/obs/robot0_eef_pos"].dtype == np.float32
        assert int(f["data/demo_1"].attrs["attempt"]) == 2
    with DemoFile(path) as f:
        assert f.demo_names == ["demo_0", "demo_1", "demo_2"]
        for name, d in zip(f.demo_names, (d0, d2, d3)):
            np.testing.assert_array_equal(f.actions(name), d["actions"].astype(np.float32))
            np.testing.assert_array_equal(f.states(name), d["states"])
            want = np.stack([d["obs"]["agentview_image"], d["obs"]["robot0_eye_in_hand_image"]], 1)
            np.testing.assert_array_equal(f.images(name), want.transpose(0, 1, 4, 2, 3))
            prop = np.concatenate([d["obs"][k] for k in ("robot0_eef_pos", "robot0_eef_quat",
                                                         "robot0_gripper_qpos")], 1)
            np.testing.assert_allclose(f.proprio(name), prop, rtol=1e-6)
            assert f.demo_attrs(name)["seed"] == d["seed"]
        train, valid = f.split("train"), f.split("valid")
        assert sorted(train + valid) == f.demo_names and not set(train) & set(valid) and valid
        assert (train, valid) == split_demos(f.demo_names, 0.5, 0)


def test_split_is_seeded_and_keeps_both_sides():
    names = [f"demo_{i}" for i in range(10)]
    assert split_demos(names, 0.9, 3) == split_demos(names, 0.9, 3)
    assert len(split_demos(names, 0.9, 3)[1]) == 1
    assert split_demos(names[:2], 0.9, 0)[1] and split_demos(names[:2], 0.9, 0)[0]
    assert split_demos(names, 1.0, 0) == (names, [])
    with pytest.raises(ValueError, match="train_fraction"):
        split_demos(names, 0.0, 0)


@pytest.mark.parametrize("change, match", [
    (lambda d: d.update(actions=np.full((5, 7), np.nan)), "actions: contains NaN"),
    (lambda d: d["obs"].update(agentview_image=d["obs"]["agentview_image"].astype(np.float32)),
     "obs/agentview_image: expected uint8"),
    (lambda d: d.update(rewards=d["rewards"][:3]), "rewards: length 3 != 5"),
    (lambda d: d.update(actions=np.zeros((0, 7))), "empty demo"),
    (lambda d: d.update(actions=d["actions"].astype(np.int64)), "actions: expected a float array"),
    (lambda d: d.update(dones=np.full(5, 2)), "dones"),
    (lambda d: d.update(model_file=""), "model_file"),
    (lambda d: [d["obs"].pop(k) for k in ("agentview_image", "robot0_eye_in_hand_image")], "no camera frames"),
    (lambda d: d["obs"].pop("robot0_eef_quat"), "arm 0: eef orientation missing"),
])
def test_add_demo_rejects_bad_arrays(tmp_path, change, match):
    d = demo_arrays(5, np.random.default_rng(0))
    change(d)
    with _writer(tmp_path / "Lift.hdf5") as w:
        with pytest.raises(DemoFileError, match=match):
            w.add_demo(0, **d)
        assert w.done_attempts == set()


def test_writer_records_any_cameras(tmp_path):
    d = demo_arrays(3, np.random.default_rng(0))
    d["obs"]["frontview_image"] = d["obs"].pop("agentview_image")
    with _writer(tmp_path / "Lift.hdf5") as w:
        w.add_demo(0, **d)
        path = w.finalize()
    s = validate_file(path, {"cameras": ["frontview_image"]})
    assert s.cameras == ("frontview_image",) and s.image_shape == (H, W)
    with pytest.raises(DemoFileError, match="key 'obs/agentview_image' missing"):
        validate_file(path)


def test_writer_refuses_duplicates_finalized_and_empty(tmp_path):
    path = tmp_path / "Lift.hdf5"
    w = _writer(path)
    with pytest.raises(DemoFileError, match="no successful demo"):
        w.finalize()
    w.add_demo(0, **demo_arrays(3, np.random.default_rng(0)))
    with pytest.raises(ValueError, match="already recorded"):
        w.add_failure(0, seed=1)
    w.finalize()
    with pytest.raises(RuntimeError, match="finalized"):
        w.add_failure(1, seed=1)
    with pytest.raises(FileExistsError, match="already finalized"):
        _writer(path)


# --- kill safety -------------------------------------------------------------------------------------

def test_part_is_never_read_as_a_finished_file(tmp_path):
    from uvt.data.dataset import find_demo_files

    with _writer(tmp_path / "Lift.hdf5") as w:
        w.add_demo(0, **demo_arrays(4, np.random.default_rng(0)))
    part = tmp_path / "Lift.hdf5.part"
    assert part.exists() and not (tmp_path / "Lift.hdf5").exists()
    with pytest.raises(DemoFileError, match="unfinished"):
        validate_file(part)
    with pytest.raises(DemoFileError, match="unfinished"):
        DemoFile(part)
    with pytest.raises(FileNotFoundError, match="unfinished recordings"):
        find_demo_files(tmp_path)


KILL_SCRIPT = textwrap.dedent("""
    import os, signal, sys
    import h5py, numpy as np
    sys.path.insert(0, {tests!r})
    from helpers import demo_arrays
    from pathlib import Path
    from uvt.data.hdf5 import DemoWriter
    rng = np.random.default_rng(0)
    w = DemoWriter(Path({path!r}), task="Lift", suite="single_arm", instruction="lift the cube",
                   env_args={{"env_name": "Lift"}})
    w.add_demo(0, **demo_arrays(4, rng))
    w.add_failure(1, seed=5)
    w.add_demo(2, **demo_arrays(6, rng))
    # Kill the process in the middle of the next demo: after its first dataset is written.
    original = h5py.Group.create_dataset
    def create_then_die(self, *a, **k):
        out = original(self, *a, **k)
        self.file.flush()
        os.kill(os.getpid(), signal.SIGKILL)
    h5py.Group.create_dataset = create_then_die
    w.add_demo(3, **demo_arrays(5, rng))
""")


def test_killed_write_drops_the_half_demo_on_resume(tmp_path):
    path = tmp_path / "Lift.hdf5"
    script = KILL_SCRIPT.format(tests=str(Path(__file__).parents[1]), path=str(path))
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120)
    assert proc.returncode == -9, proc.stderr
    part = Path(str(path) + ".part")
    assert any(p.name.endswith(".tmp") for p in part.iterdir())  # the half-written demo is there
    assert not path.exists()

    w = _writer(path)                                            # resume
    assert w.done_attempts == {0, 1, 2} and w.num_demos == 2 and w.num_failures == 1
    assert not any(p.name.endswith(".tmp") for p in part.iterdir())
    w.add_demo(3, **demo_arrays(5, np.random.default_rng(1)))
    w.finalize()
    s = validate_file(path)
    assert (s.num_demos, s.attempts, s.failures) == (3, 4, 1)
    assert list(s.demo_lengths.values()) == [4, 6, 5]


def test_resume_checks_identity_and_can_start_over(tmp_path):
    path = tmp_path / "Lift.hdf5"
    with _writer(path) as w:
        w.add_demo(0, **demo_arrays(3, np.random.default_rng(0)))
    with pytest.raises(ValueError, match="different instruction"):
        DemoWriter(path, task="Lift", suite="single_arm", instruction="other", env_args={"env_name": "Lift"})
    assert _writer(path).done_attempts == {0}
    assert _writer(path, resume=False).done_attempts == set()


# --- validation --------------------------------------------------------------------------------------

def _mutate_del(key):
    return lambda f: f["data/demo_1"].__delitem__(key)


def _replace(key, fn):
    def mutate(f):
        x = f[f"data/demo_1/{key}"][()]
        del f[f"data/demo_1/{key}"]
        f[f"data/demo_1/{key}"] = fn(x)
    return mutate


def _empty_demo(f):
    g = f["data/demo_1"]
    for key in list(g["obs"].keys()):
        x = g["obs"][key]
        shape, dtype = (0, *x.shape[1:]), x.dtype
        del g["obs"][key]
        g["obs"].create_dataset(key, shape=shape, dtype=dtype)
    for key in ("actions", "states", "rewards", "dones"):
        shape, dtype = (0, *g[key].shape[1:]), g[key].dtype
        del g[key]
        g.create_dataset(key, shape=shape, dtype=dtype)
    g.attrs["num_samples"] = 0


@pytest.mark.parametrize("mutate, match", [
    (_mutate_del("obs/robot0_eef_pos"), r"demo_1: proprio: arm 0: eef position missing"),
    (_mutate_del("obs/agentview_image"), r"demo_1: key 'obs/agentview_image' missing"),
    (_mutate_del("states"), r"demo_1: key 'states' missing"),
    (_replace("obs/agentview_image", lambda x: x.astype(np.float32)),
     r"demo_1: key 'obs/agentview_image': expected uint8 \(6, H, W, 3\), got float32"),
    (_replace("actions", lambda x: x.astype(np.int32)), r"demo_1: key 'actions': expected float \(T, d\), got int32"),
    (_replace("obs/robot0_eef_pos", lambda x: x[:, :2]),
     r"demo_1: key 'obs/robot0_eef_pos': expected float \(6, 3\), got float32 \(6, 2\)"),
    (_replace("obs/robot0_eef_quat", lambda x: x[..., None]),
     r"demo_1: key 'obs/robot0_eef_quat': expected float \(6, 4\)"),
    (_replace("actions", lambda x: np.where(np.arange(6)[:, None] == 4, np.nan, x)),
     r"demo_1: key 'actions': NaN or inf at step 4"),
    (_replace("actions", lambda x: x[:, :6]), r"demo_1: key 'actions': action dim 6 != 7"),
    (_empty_demo, r"demo_1: empty demo"),
    (_replace("rewards", lambda x: x[:5]), r"demo_1: key 'rewards': expected numeric \(6,\)"),
    (_replace("obs/robot0_gripper_qpos", lambda x: x[:5]),
     r"demo_1: key 'obs/robot0_gripper_qpos': length \(5,\) != 6"),
    (lambda f: f["data"].attrs.__delitem__("env_args"), r"'env_args' \(JSON\) missing"),
    (lambda f: f["data"].attrs.__setitem__("env_args", "not json"), r"'env_args': expected a JSON object"),
    (lambda f: f["data"].attrs.__delitem__("instruction"), r"'instruction' \(instruction\) missing"),
    (lambda f: f["data/demo_1"].attrs.__setitem__("num_samples", 99), r"demo_1: attribute num_samples=99 != 6"),
    (lambda f: f.__delitem__("mask/valid"), r"key 'mask/valid' missing"),
    (lambda f: [f.__delitem__(f"data/demo_{i}") for i in range(3)], r"holds no 'demo_<i>' groups"),
])
def test_validator_rejects_malformed_files(tmp_path, mutate, match):
    path, _ = write_task_file(tmp_path, "Lift", [4, 6, 5])
    validate_file(path)
    with h5py.File(path, "a") as f:
        mutate(f)
    with pytest.raises(DemoFileError, match=match) as e:
        validate_file(path)
    assert str(path) in str(e.value)


def test_validator_rejects_non_hdf5(tmp_path):
    bad = tmp_path / "Bad.hdf5"
    bad.write_bytes(b"not an hdf5 file")
    with pytest.raises(DemoFileError, match="cannot open as HDF5"):
        validate_file(bad)
    with pytest.raises(DemoFileError, match="no such demo file"):
        validate_file(tmp_path / "missing.hdf5")


def test_bimanual_proprio_per_arm_and_gripperless(tmp_path):
    path, demos = write_task_file(tmp_path, "TwoArmLift", [3, 4], arms=2, action_dim=14)
    with DemoFile(path) as f:
        assert f.summary.proprio_dim == 18 and f.summary.action_dim == 14
        o = demos[0]["obs"]
        want = np.concatenate([o[f"robot{a}_{k}"] for a in (0, 1) for k in ("eef_pos", "eef_quat", "gripper_qpos")], 1)
        np.testing.assert_allclose(f.proprio("demo_0"), want, rtol=1e-6)
    path, demos = write_task_file(tmp_path, "TwoArmPegInHole", [3], arms=2, action_dim=12, gripper=False)
    with DemoFile(path) as f:  # no gripper keys: zeros keep the per-arm layout
        p = f.proprio("demo_0")
        assert p.shape == (3, 18) and (p[:, 7:9] == 0).all() and (p[:, 16:18] == 0).all()
    with pytest.raises(DemoFileError, match="gripper state missing, expected 'robot0_gripper_qpos'"):
        validate_file(path, {"gripper_fill": None})


# --- key maps / LIBERO -------------------------------------------------------------------------------

@pytest.mark.parametrize("combined, separate", [(True, True), (True, False), (False, True)])
def test_libero_key_map_reads_a_libero_file(tmp_path, combined, separate):
    from scipy.spatial.transform import Rotation

    path = tmp_path / "KITCHEN_SCENE1_put_the_bowl_on_the_plate_demo.hdf5"
    demos = write_libero_file(path, [5, 3], rng=np.random.default_rng(0), combined=combined, separate=separate)
    with pytest.raises(DemoFileError):  # robomimic names do not fit
        validate_file(path)
    with DemoFile(path, "libero") as f:
        assert f.task == "KITCHEN_SCENE1_put_the_bowl_on_the_plate"
        assert f.instruction == "put the bowl on the plate"
        assert f.split("train") is None and f.summary.proprio_dim == 9
        d = demos[0]
        img = f.images("demo_0")
        assert img.shape == (5, 2, 3, H, W) and img.dtype == np.uint8
        np.testing.assert_array_equal(img[:, 0], d["agentview_rgb"][:, ::-1, ::-1].transpose(0, 3, 1, 2))
        np.testing.assert_array_equal(img[:, 1], d["eye_in_hand_rgb"][:, ::-1, ::-1].transpose(0, 3, 1, 2))
        p = f.proprio("demo_0")
        np.testing.assert_allclose(p[:, :3], d["pos"], rtol=1e-6)
        quat = Rotation.from_rotvec(d["aa"]).as_quat()           # xyzw
        np.testing.assert_allclose(np.abs((p[:, 3:7] * quat).sum(1)), 1.0, atol=1e-5)  # same rotation
        np.testing.assert_allclose(p[:, 7:9], d["gripper_states"], rtol=1e-6)
        assert f.actions("demo_0").dtype == np.float32


def test_libero_instruction_errors(tmp_path):
    path = tmp_path / "t_demo.hdf5"
    write_libero_file(path, [3], rng=np.random.default_rng(0))
    with h5py.File(path, "a") as f:
        f["data"].attrs["problem_info"] = json.dumps({"problem_name": "x"})
    with pytest.raises(DemoFileError, match="'problem_info': expected JSON with field 'language_instruction'"):
        validate_file(path, "libero")


def test_make_key_map():
    assert make_key_map(None).cameras == ("agentview_image", "robot0_eye_in_hand_image")
    assert make_key_map(None, cameras=["frontview"]).cameras == ("frontview_image",)
    assert make_key_map("libero") == LIBERO
    assert make_key_map("libero", cameras=["frontview"]) == LIBERO  # LIBERO names its own image keys
    km = make_key_map({"preset": "libero", "flip_images": False, "cameras": ["agentview_rgb"]})
    assert km.cameras == ("agentview_rgb",) and not km.flip_images and km.eef_states == "ee_states"
    with pytest.raises(ValueError, match=r"unknown preset 'rlds'; valid: \['libero', 'robomimic'\]"):
        make_key_map("rlds")
    with pytest.raises(ValueError, match=r"unknown field\(s\) \['camera'\]"):
        make_key_map({"camera": ["a"]})


def test_axis_angle_to_quat():
    from scipy.spatial.transform import Rotation

    aa = np.array([[0.0, 0.0, 0.0], [1e-10, 0, 0], [0.0, 0.0, np.pi / 2], [0.3, -1.2, 2.0]])
    q = axis_angle_to_quat(aa)
    np.testing.assert_allclose(q[0], [0, 0, 0, 1])
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(q, Rotation.from_rotvec(aa).as_quat(), atol=1e-12)


def test_demo_stage_validates_the_cameras_it_recorded(tmp_path, monkeypatch):
    """data.cameras other than the default pair (bimanual: frontview) pass the demos stage's check."""
    from omegaconf import OmegaConf

    import uvt.sim.collect
    from uvt.pipeline.stages import build_demos

    def collect(suite, out, **kw):         # records frontview and the wrist camera
        d = demo_arrays(4, np.random.default_rng(0))
        d["obs"]["frontview_image"] = d["obs"].pop("agentview_image")
        with _writer(out / "Lift.hdf5") as w:
            w.add_demo(0, **d)
            return [w.finalize()]

    monkeypatch.setattr(uvt.sim.collect, "collect_suite", collect)
    data = {"suite": "single_arm", "tasks": None, "demos_per_task": 1, "image_size": H, "seed": 0,
            "cameras": ["frontview", "robot0_eye_in_hand"], "workers": 1, "train_fraction": 1.0}
    assert build_demos(OmegaConf.create({"data": data}), tmp_path)["tasks"]["Lift"]["demos"] == 1
    data["cameras"] = ["agentview", "robot0_eye_in_hand"]     # a camera the file lacks is still refused
    with pytest.raises(DemoFileError, match="key 'obs/agentview_image' missing"):
        build_demos(OmegaConf.create({"data": data}), tmp_path / "again")
