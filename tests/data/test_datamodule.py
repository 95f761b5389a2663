"""Chunked sample dataset, artifact joins, normalisation stats cache, DataModule determinism."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
import torch

from helpers import write_task_file
from uvt.data import dataset as dataset_mod
from uvt.data.artifacts import ArtifactError, load_codes, load_targets, save_codes, save_targets
from uvt.data.datamodule import DemoDataModule, SeededSampler
from uvt.data.dataset import ChunkDataset, action_chunks, load_demos, norm_stats, stats_cache_path
from uvt.data.hdf5 import DemoFileError


@pytest.fixture
def data_dir(tmp_path):
    """Two task files: Lift (demos of 5, 9, 6, 7 steps) and Stack (4, 8, 6)."""
    d = tmp_path / "demos"
    d.mkdir()
    write_task_file(d, "Lift", [5, 9, 6, 7], seed=0)
    write_task_file(d, "Stack", [4, 8, 6], seed=1)
    return d


def _dm(data_dir, **kw) -> DemoDataModule:
    kw = {"chunk": 4, "frame_gap": 2, "batch_size": 3, **kw}
    dm = DemoDataModule(data_dir, **kw)
    dm.setup("fit")
    return dm


def _find(ds: ChunkDataset, demo: str, t: int) -> dict:
    view = ds.actions_view()
    (i,) = np.flatnonzero((view["demo"] == demo) & (view["t"] == t))
    return ds[int(i)]


# --- samples -----------------------------------------------------------------------------------------

def test_batch_keys_shapes_and_dtypes(data_dir):
    dm = _dm(data_dir)
    assert dm.tasks == ["Lift", "Stack"] and dm.instructions == ["do Lift", "do Stack"]
    assert (dm.action_dim, dm.proprio_dim) == (7, 9)
    b = next(iter(dm.train_dataloader()))
    B = 3
    assert isinstance(b["demo"], list) and len(b["demo"]) == B and all("/demo_" in d for d in b["demo"])
    assert isinstance(b["instruction"], list) and b["instruction"][0].startswith("do ")
    expect = {"t": (torch.int64, (B,)), "task_id": (torch.int64, (B,)),
              "images": (torch.uint8, (B, 2, 3, 8, 8)), "future_images": (torch.uint8, (B, 2, 3, 8, 8)),
              "future_valid": (torch.bool, (B,)), "proprio": (torch.float32, (B, 9)),
              "actions": (torch.float32, (B, 4, 7)), "action_mask": (torch.bool, (B, 4)),
              "action_dim_mask": (torch.bool, (B, 7))}
    for k, (dtype, shape) in expect.items():
        assert b[k].dtype == dtype and tuple(b[k].shape) == shape, k
    assert "codes" not in b and "uvt" not in b


def test_every_step_of_every_demo_is_a_sample(data_dir):
    dm = _dm(data_dir)
    n_train = sum(d.length for d in dm.demo_set.splits["train"])
    n_valid = sum(d.length for d in dm.demo_set.splits["valid"])
    assert len(dm.train_dataset) == n_train and len(dm.val_dataset) == n_valid
    assert n_train + n_valid == 5 + 9 + 6 + 7 + 4 + 8 + 6
    keys = {(d, int(t)) for d, t in zip(dm.train_dataset.actions_view()["demo"], dm.train_dataset.actions_view()["t"])}
    assert len(keys) == n_train


def test_chunk_padding_and_masks_at_episode_end(data_dir):
    dm = _dm(data_dir, chunk=4)
    demo = dm.demo_set.splits["train"][0]
    T, a = demo.length, demo.actions
    s = _find(dm.train_dataset, demo.key, T - 2)
    np.testing.assert_array_equal(s["actions"].numpy(), a[[T - 2, T - 1, T - 1, T - 1]])
    assert s["action_mask"].tolist() == [True, True, False, False]
    s = _find(dm.train_dataset, demo.key, 0)
    np.testing.assert_array_equal(s["actions"].numpy(), a[0:4])
    assert s["action_mask"].all()
    s = _find(dm.train_dataset, demo.key, T - 1)
    assert s["action_mask"].tolist() == [True, False, False, False]
    np.testing.assert_array_equal(s["proprio"].numpy(), demo.proprio[T - 1])


def test_future_frame_is_clamped(data_dir):
    dm = _dm(data_dir, frame_gap=2)
    demo = dm.demo_set.splits["train"][0]
    T, img = demo.length, demo.images
    s = _find(dm.train_dataset, demo.key, T - 3)
    assert s["future_valid"] and torch.equal(s["future_images"], torch.from_numpy(img[T - 1]))
    for t in (T - 2, T - 1):
        s = _find(dm.train_dataset, demo.key, t)
        assert not s["future_valid"] and torch.equal(s["future_images"], torch.from_numpy(img[T - 1]))
        assert torch.equal(s["images"], torch.from_numpy(img[t]))


def test_split_comes_from_the_file_masks(data_dir):
    from uvt.data.hdf5 import DemoFile

    dm = _dm(data_dir)
    with DemoFile(data_dir / "Lift.hdf5") as f:
        want_train = {f"Lift/{n}" for n in f.split("train")}
        want_valid = {f"Lift/{n}" for n in f.split("valid")}
    got = {s: {d.key for d in dm.demo_set.splits[s] if d.key.startswith("Lift/")} for s in ("train", "valid")}
    assert got == {"train": want_train, "valid": want_valid} and want_valid


def test_actions_view_without_images(data_dir):
    dm = _dm(data_dir, load_images=False)
    assert all(d.images is None for d in dm.demo_set.demos())
    v = dm.actions_view("train")
    S = len(dm.train_dataset)
    assert v["actions"].shape == (S, 4, 7) and v["actions"].dtype == np.float32
    assert v["action_mask"].shape == (S, 4) and v["demo"].shape == (S,) and v["t"].dtype == np.int64
    assert "images" not in dm.train_dataset[0]
    with pytest.raises(ValueError, match="unknown split 'test'"):
        dm.actions_view("test")


def test_mixed_action_dims_are_padded_with_a_mask(tmp_path):
    write_task_file(tmp_path, "TwoArmLift", [4, 5], arms=2, action_dim=14)
    write_task_file(tmp_path, "TwoArmPegInHole", [3, 6], arms=2, action_dim=12, gripper=False)
    dm = _dm(tmp_path, load_images=False)
    assert dm.action_dim == 14 and dm.task_action_dims == [14, 12] and dm.proprio_dim == 18
    v = action_chunks(dm.demo_set.demos(), 2)
    peg = v["task_id"] == 1
    assert v["action_dim_mask"][peg].sum(1).tolist() == [12] * int(peg.sum())
    assert (v["actions"][peg][..., 12:] == 0).all() and v["action_dim_mask"][~peg].all()
    assert len(dm.norm_stats["action"]["q01"]) == 14


def test_proprio_dim_mismatch_is_refused(tmp_path):
    write_task_file(tmp_path, "Lift", [4, 5])
    write_task_file(tmp_path, "TwoArmLift", [4, 5], arms=2, action_dim=14)
    with pytest.raises(DemoFileError, match="files disagree on proprio dim"):
        load_demos(tmp_path)


def test_task_filter_and_paraphrases(data_dir):
    dm = _dm(data_dir, tasks=["Stack"])
    assert dm.tasks == ["Stack"] and {d.key.split("/")[0] for d in dm.demo_set.demos()} == {"Stack"}
    with pytest.raises(DemoFileError, match=r"tasks \['Door'\] not found"):
        _dm(data_dir, tasks=["Door"])
    with pytest.raises(ValueError, match="paraphrases given for unknown task"):
        _dm(data_dir, paraphrases={"Door": ["open it"]})
    dm = _dm(data_dir, paraphrases={"Lift": ["raise the cube", "pick the cube up"]})
    lift = [i for i in range(len(dm.train_dataset)) if dm.train_dataset.actions_view()["task_id"][i] == 0]
    seen = {dm.train_dataset[(i, e)]["instruction"] for i in lift[:10] for e in range(3)}
    assert seen == {"do Lift", "raise the cube", "pick the cube up"}
    assert {dm.val_dataset[i]["instruction"] for i in range(len(dm.val_dataset))} <= {"do Lift", "do Stack"}


# --- determinism -------------------------------------------------------------------------------------

def _epoch(loader):
    return [(tuple(b["demo"]), b["t"].tolist(), tuple(b["instruction"])) for b in loader]


def test_same_seed_same_batches(data_dir):
    para = {"Lift": ["raise the cube", "pick the cube up"]}
    a, b = _dm(data_dir, seed=3, paraphrases=para), _dm(data_dir, seed=3, paraphrases=para)
    la, lb = a.train_dataloader(), b.train_dataloader()
    e0 = _epoch(la)
    assert e0 == _epoch(lb)
    e1 = _epoch(la)
    assert e1 != e0 and e1 == _epoch(lb)          # a new order each epoch, the same for both
    la.sampler.set_epoch(0)
    assert _epoch(la) == e0                        # Lightning's set_epoch replays an epoch
    assert _epoch(_dm(data_dir, seed=4).train_dataloader()) != e0
    v = _epoch(a.val_dataloader())
    assert v == _epoch(a.val_dataloader())
    assert [t for _, ts, _ in v for t in ts] == a.val_dataset.actions_view()["t"].tolist()  # unshuffled


def test_seeded_sampler():
    s = SeededSampler(10, seed=1, shuffle=True)
    first = list(s)
    assert sorted(i for i, _ in first) == list(range(10)) and {e for _, e in first} == {0}
    assert {e for _, e in s} == {1}
    assert [i for i, _ in SeededSampler(4, seed=1, shuffle=False)] == [0, 1, 2, 3]


@pytest.mark.slow
def test_worker_processes_give_the_same_batches(data_dir):
    assert _epoch(_dm(data_dir, num_workers=2).train_dataloader()) == _epoch(_dm(data_dir).train_dataloader())


# --- normalisation stats -----------------------------------------------------------------------------

def test_norm_stats_computed_once_and_cached(data_dir, monkeypatch):
    dm = _dm(data_dir, load_images=False)
    stats = dm.norm_stats
    acts = np.concatenate([d.actions for d in dm.demo_set.demos()])
    np.testing.assert_allclose(stats["action"]["q01"], np.quantile(acts, 0.01, axis=0), rtol=1e-5)
    np.testing.assert_allclose(stats["action"]["q99"], np.quantile(acts, 0.99, axis=0), rtol=1e-5)
    assert len(stats["proprio"]["q01"]) == 9 and stats["num_steps"] == acts.shape[0]
    cache = stats_cache_path(dm.demo_set.files, dm.key_map)
    assert cache.is_file() and json.loads(cache.read_text())["stats"] == stats

    def boom(_):
        raise AssertionError("recomputed")
    monkeypatch.setattr(dataset_mod, "compute_norm_stats", boom)
    assert _dm(data_dir, load_images=False).norm_stats == stats          # served from the cache
    st = (data_dir / "Lift.hdf5").stat()                                  # a changed file invalidates
    os.utime(data_dir / "Lift.hdf5", ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))
    with pytest.raises(AssertionError, match="recomputed"):
        _dm(data_dir, load_images=False)


def test_norm_stats_without_a_writable_cache(data_dir):
    ds = load_demos(data_dir, load_images=False)
    assert norm_stats(ds, cache=False) == dataset_mod.compute_norm_stats(ds.demos())
    assert not list(data_dir.glob("uvt_stats_*.json"))


# --- artifacts ---------------------------------------------------------------------------------------

def _all_keys(dm):
    demos = dm.demo_set.demos()
    return (np.concatenate([np.full(d.length, d.key) for d in demos]),
            np.concatenate([np.arange(d.length) for d in demos]))


def test_codes_and_targets_join_by_demo_and_t(data_dir, tmp_path):
    dm0 = _dm(data_dir, load_images=False)
    demo, t = _all_keys(dm0)
    S = demo.shape[0]
    rng = np.random.default_rng(0)
    codes = rng.integers(0, 16, (S, 4))
    u = rng.normal(size=(S, 32)).astype(np.float32)
    valid = np.ones(S, bool)
    valid[3] = False                                                  # a row marked invalid
    keep = np.arange(S) != 5                                          # a row missing from the artifact
    order = rng.permutation(int(keep.sum()))                          # rows in any order
    cf = save_codes(tmp_path / "codes.npz", demo[keep][order], t[keep][order], codes[keep][order],
                    valid[keep][order], num_tokens=4, codebook_size=16)
    tf = save_targets(tmp_path / "targets.npz", demo[keep][order], t[keep][order], u[keep][order], valid[keep][order])
    dm = _dm(data_dir, load_images=False, codes_file=cf, targets_file=tf, expect_tokens=4, expect_codebook=16)
    for ds in (dm.train_dataset, dm.val_dataset):
        for i in range(len(ds)):
            s = ds[i]
            (j,) = np.flatnonzero((demo == s["demo"]) & (t == int(s["t"])))
            ok = bool(valid[j] and keep[j])
            assert bool(s["code_valid"]) == ok and bool(s["uvt_valid"]) == ok
            if ok:
                assert s["codes"].tolist() == codes[j].tolist() and s["codes"].dtype == torch.int64
                np.testing.assert_array_equal(s["uvt"].numpy(), u[j])
            else:
                assert s["codes"].shape == (4,) and s["uvt"].shape == (32,)
    b = next(iter(dm.train_dataloader()))
    assert b["codes"].shape == (3, 4) and b["code_valid"].dtype == torch.bool and b["uvt"].dtype == torch.float32


def test_join_errors(data_dir, tmp_path):
    dm0 = _dm(data_dir, load_images=False)
    demo, t = _all_keys(dm0)
    S = demo.shape[0]
    ok = np.ones(S, bool)
    f = save_codes(tmp_path / "c.npz", demo, t, np.zeros((S, 4), int), ok, 4, 16)
    with pytest.raises(ArtifactError, match="'num_tokens': 4 != expected 8"):
        _dm(data_dir, load_images=False, codes_file=f, expect_tokens=8)
    with pytest.raises(ArtifactError, match="'codebook_size': 16 != expected 32"):
        _dm(data_dir, load_images=False, codes_file=f, expect_codebook=32)
    other = save_codes(tmp_path / "o.npz", np.char.add("Door/", demo), t, np.zeros((S, 4), int), ok, 4, 16)
    with pytest.raises(ValueError, match="no \\(demo, t\\) row matches"):
        _dm(data_dir, load_images=False, codes_file=other)
    past = save_targets(tmp_path / "p.npz", demo, t + 100, np.zeros((S, 2), np.float32), ok)
    with pytest.raises(ValueError, match="lies past the end of that demo"):
        _dm(data_dir, load_images=False, targets_file=past)


def test_artifacts_round_trip(tmp_path):
    demo = np.array(["Lift/demo_0", "Lift/demo_0", "Stack/demo_3"])
    t = np.array([0, 1, 0])
    valid = np.array([True, True, False])
    codes = np.array([[1, 2], [0, 15], [-1, -1]])               # an invalid row may hold anything
    p = save_codes(tmp_path / "codes.npz", list(demo), t, codes, valid, num_tokens=2, codebook_size=16)
    z = load_codes(p, expect_tokens=2, expect_codebook=16)
    assert z["demo"].tolist() == demo.tolist() and z["t"].dtype == np.int64 and z["codes"].dtype == np.int64
    assert (z["num_tokens"], z["codebook_size"]) == (2, 16) and z["valid"].tolist() == valid.tolist()
    u = np.arange(6, dtype=np.float64).reshape(3, 2)
    p = save_targets(tmp_path / "targets.npz", demo, t, u, valid)
    z = load_targets(p)
    assert z["u"].dtype == np.float32 and z["u"].tolist() == u.tolist()
    assert not list(tmp_path.glob("*.tmp"))


@pytest.mark.parametrize("kw, match", [
    ({"codes": np.array([[1, 2], [0, 16], [3, 3]])}, r"indices outside \[0, 16\)"),
    ({"codes": np.array([[1, 2], [0, -1], [3, 3]])}, r"indices outside \[0, 16\)"),
    ({"codes": np.zeros((3, 3), int)}, "3 tokens per row != num_tokens=2"),
    ({"codes": np.zeros((2, 2), int)}, r"key 'codes': expected int \(3, N\)"),
    ({"codes": np.zeros((3, 2))}, r"key 'codes': expected int"),
    ({"t": np.array([0, 1])}, r"key 't': expected int \(3,\)"),
    ({"t": np.array([0, 0, 0])}, r"duplicate row \(demo='Lift/demo_0', t=0\)"),
    ({"valid": np.array([1, 1, 1])}, r"key 'valid': expected bool"),
    ({"demo": np.array(["demo_0", "demo_1", "demo_2"])}, "expected '<Task>/demo_<i>'"),
    ({"num_tokens": 0}, "must be >= 1"),
])
def test_save_codes_rejects_bad_input(tmp_path, kw, match):
    args = dict(demo=np.array(["Lift/demo_0", "Lift/demo_0", "Lift/demo_1"]), t=np.array([0, 1, 0]),
                codes=np.array([[1, 2], [0, 15], [3, 3]]), valid=np.ones(3, bool), num_tokens=2, codebook_size=16)
    args.update(kw)
    with pytest.raises(ArtifactError, match=match):
        save_codes(tmp_path / "codes.npz", **args)
    assert not (tmp_path / "codes.npz").exists()


def test_load_rejects_bad_files(tmp_path):
    demo, t, valid = np.array(["A/demo_0", "A/demo_1"]), np.array([0, 0]), np.ones(2, bool)
    p = tmp_path / "c.npz"
    np.savez(p, demo=demo, t=t, codes=np.zeros((2, 4), np.int64), valid=valid, num_tokens=np.int64(4))
    with pytest.raises(ArtifactError, match=r"c.npz: missing array\(s\) \['codebook_size'\]"):
        load_codes(p)
    np.savez(p, demo=demo, t=t, codes=np.full((2, 4), 9), valid=valid, num_tokens=np.int64(4),
             codebook_size=np.int64(8))
    with pytest.raises(ArtifactError, match=r"c.npz: key 'codes': indices outside \[0, 8\)"):
        load_codes(p)
    np.savez(p, demo=demo, t=t, codes=np.zeros((2, 4), np.int64), valid=valid[:1], num_tokens=np.int64(4),
             codebook_size=np.int64(8))
    with pytest.raises(ArtifactError, match=r"key 'valid': expected bool \(2,\)"):
        load_codes(p)
    q = tmp_path / "u.npz"
    np.savez(q, demo=demo, t=t, u=np.array([[0.0], [np.nan]], np.float32), valid=valid)
    with pytest.raises(ArtifactError, match=r"u.npz: key 'u': NaN or inf in row 1"):
        load_targets(q)
    np.savez(q, demo=np.array(["A/demo_0", 3], dtype=object), t=t, u=np.zeros((2, 1), np.float32), valid=valid)
    with pytest.raises(ArtifactError, match="not a plain npz"):
        load_targets(q)
    with pytest.raises(ArtifactError, match=r"u.npz\): key 'u': expected float"):
        save_targets(q, demo, t, np.zeros((2, 1), int), valid)
    with pytest.raises(ArtifactError, match="no such artifact"):
        load_targets(tmp_path / "nothing.npz")
