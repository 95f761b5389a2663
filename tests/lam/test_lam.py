"""LAMs on the toy moving-square data: training, quality metrics, collapse detection, checkpoints,
configs and input checks. Extraction is in test_lam_extract.py."""

from __future__ import annotations

import csv
import logging
import math
from pathlib import Path

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf
from torch.utils.data import DataLoader

from uvt.core.config import to_plain
from uvt.lam import (
    build_lam,
    check_codes_match,
    check_frames,
    check_indices,
    lam_quality_metrics,
    load_lam,
    save_lam,
    train_lam,
)
from uvt.lam.toy import MovingSquareDataset

CONF = Path(__file__).resolve().parents[2] / "conf" / "lam"
SIZE, GAP = 32, 4
TARGETS = {"feature": ("uvt.lam.models.FeatureLAM", 16), "pixel": ("uvt.lam.models.PixelLAM", 32)}


@pytest.fixture(autouse=True, scope="module")
def _one_thread():
    old = torch.get_num_threads()
    torch.set_num_threads(1)  # oversubscribed OpenMP threads are many times slower on a shared CPU
    yield
    torch.set_num_threads(old)


def toy(num_demos=12, seed=0, **kw):
    return MovingSquareDataset(num_demos=num_demos, episode_len=32, image_size=SIZE, frame_gap=GAP, seed=seed, **kw)


def loaders(seed=0, num_demos=12, batch_size=16):
    train = DataLoader(toy(num_demos, seed), batch_size=batch_size, shuffle=True, drop_last=True,
                       generator=torch.Generator().manual_seed(seed))
    val = DataLoader(toy(6, seed + 100), batch_size=64)
    return train, val


def cfg(kind: str, **model_kw) -> dict:
    target, k = TARGETS[kind]
    return {"name": kind, "frame_gap": GAP, "view_index": 0,
            "model": {"_target_": target, "image_size": SIZE, "num_tokens": 4, "codebook_size": k, **model_kw},
            "optim": {"lr": 1e-3, "warmup_steps": 20}, "train": {"log_every_n_steps": 10},
            "metrics": {"max_samples": 512, "probe_folds": 3}}


def fit(kind, out_dir, steps=200, seed=0, **model_kw):
    train, val = loaders(seed)
    return train_lam(cfg(kind, **model_kw), train, val, max_steps=steps, out_dir=out_dir, seed=seed,
                     trainer_kwargs={"enable_progress_bar": False})


# Both LAMs and both quantisers: the feature LAM with FSQ (the shipped default), the pixel LAM with VQ.
@pytest.fixture(scope="module", params=[("feature", "fsq"), ("pixel", "vq")], ids=["feature-fsq", "pixel-vq"])
def trained(request, tmp_path_factory):
    kind, quantizer = request.param
    out = tmp_path_factory.mktemp(f"lam_{kind}")
    lam, metrics = fit(kind, out, quantizer={"kind": quantizer})
    return kind, lam, metrics, out


def collapse(lam) -> None:
    """Make the quantiser map every input to one code."""
    q = lam.quantizer
    if q.kind == "vq":
        cb = q.vq.codebook
        q.vq.codebook = cb[:1].expand_as(cb).clone()  # every code identical -> argmin = code 0
    else:
        torch.nn.init.zeros_(q.fsq.project_in.weight)  # every token -> the same scalars -> one code
        torch.nn.init.zeros_(q.fsq.project_in.bias)


def batch_frames(n=16, seed=3):
    ds = toy(4, seed)
    items = [ds[i] for i in range(n)]
    return torch.stack([b["images"][0] for b in items]), torch.stack([b["future_images"][0] for b in items])


# -- training ---------------------------------------------------------------------------------------
def test_training_gives_finite_losses_and_codebook_usage(trained):
    kind, lam, metrics, out = trained
    rows = list(csv.DictReader(open(next(out.glob("logs/version_*/metrics.csv")))))
    losses = [float(r["train/loss"]) for r in rows if r.get("train/loss")]
    assert len(losses) >= 5 and all(math.isfinite(x) for x in losses)
    assert np.mean(losses[-3:]) < losses[0]  # it learns something
    assert metrics["train_steps"] == 200
    assert metrics["codebook_usage"] >= 0.5, metrics
    assert metrics["perplexity"] >= 3.0, metrics
    assert metrics["codebook_healthy"] is True
    for key in ("probe_r2", "probe_r2_shuffled", "nmi", "nmi_shuffled", "recon_gap"):
        assert math.isfinite(metrics[key]), key
    assert (out / "lam.pt").is_file() and (out / "lam_metrics.json").is_file()


def test_codes_protocol_shapes(trained):
    kind, lam, _, _ = trained
    v_t, v_tk = batch_frames()
    idx, q = lam.encode(v_t, v_tk)
    assert idx.dtype == torch.int64 and idx.shape == (16, lam.num_tokens)
    assert q.shape == (16, lam.num_tokens, lam.code_dim)
    assert int(idx.min()) >= 0 and int(idx.max()) < lam.codebook_size
    # float [0, 1] frames give the same codes as uint8
    assert torch.equal(lam.encode(v_t.float() / 255, v_tk.float() / 255)[0], idx)
    pred = lam.decode(v_t, idx)
    if kind == "pixel":
        assert pred.shape == v_t.shape and float(pred.min()) >= 0 and float(pred.max()) <= 1
    else:
        assert pred.shape[0] == 16 and pred.ndim == 4


def test_checkpoint_roundtrip_gives_identical_codes(trained, tmp_path):
    _, lam, _, out = trained
    raw = torch.load(out / "lam.pt", weights_only=True)  # plain values only
    assert set(raw) == {"format", "config", "state_dict"}
    loaded = load_lam(out / "lam.pt")
    v_t, v_tk = batch_frames()
    assert torch.equal(loaded.encode(v_t, v_tk)[0], lam.encode(v_t, v_tk)[0])
    again = load_lam(save_lam(loaded, tmp_path / "again.pt"))
    assert torch.equal(again.encode(v_t, v_tk)[0], lam.encode(v_t, v_tk)[0])
    assert (loaded.num_tokens, loaded.codebook_size, loaded.frame_gap) == (lam.num_tokens, lam.codebook_size, GAP)


def test_collapsed_quantiser_is_detected_by_usage(trained, caplog):
    kind, lam, _, out = trained
    collapsed = load_lam(out / "lam.pt")
    collapse(collapsed)
    _, val = loaders()
    with caplog.at_level(logging.WARNING, logger="uvt.lam.metrics"):
        m = lam_quality_metrics(collapsed, val, max_samples=256, probe_folds=3)
    assert m["codebook_usage"] == pytest.approx(1 / collapsed.codebook_size)
    assert m["perplexity"] == pytest.approx(1.0)
    assert m["codebook_healthy"] is False
    assert any("collapsed" in r.message for r in caplog.records)
    assert m["recon_gap"] == pytest.approx(0.0, abs=1e-6)  # identical codes: shuffling changes nothing


def test_same_seed_reproduces_the_same_lam(tmp_path):
    a, _ = fit("pixel", tmp_path / "a", steps=15, seed=5)
    b, _ = fit("pixel", tmp_path / "b", steps=15, seed=5)
    sa, sb = a.state_dict(), b.state_dict()
    assert all(torch.equal(sa[k], sb[k]) for k in sa)
    v_t, v_tk = batch_frames()
    assert torch.equal(a.encode(v_t, v_tk)[0], b.encode(v_t, v_tk)[0])


def test_fit_without_validation_gives_no_lightning_validation_warning(tmp_path, recwarn):
    # The default fit does not validate: its module has no validation_step (Lightning warned
    # "You defined a `validation_step` but have no `val_dataloader`").
    fit("pixel", tmp_path, steps=2)
    assert not [w for w in recwarn if "validation_step" in str(w.message)]


def test_fit_with_validation_logs_val_metrics(tmp_path):
    train, val = loaders()
    train_lam(cfg("pixel"), train, val, max_steps=4, out_dir=tmp_path, seed=0,
              trainer_kwargs={"enable_progress_bar": False, "limit_val_batches": 1, "val_check_interval": 2})
    rows = list(csv.DictReader(open(next(tmp_path.glob("logs/*/metrics.csv")))))
    assert any(r.get("val/loss") for r in rows)


@pytest.mark.parametrize("quantizer", ["vq", "fsq"])
def test_language_stage(quantizer, tmp_path):
    train, val = loaders()
    c = cfg("feature", language_stage=True, quantizer={"kind": quantizer})
    c["train"] = {"language_stage_fraction": 0.5}
    lam, m = train_lam(c, train, val, max_steps=20, out_dir=tmp_path, seed=0,
                       trainer_kwargs={"enable_progress_bar": False, "logger": False})
    assert int(lam.stage) == 2  # switched to the exported codes after half the steps
    assert not any(p.requires_grad for p in lam.lang_idm_head.parameters())  # first stage frozen
    v_t, v_tk = batch_frames()
    idx, _ = lam.encode(v_t, v_tk)
    check_indices(idx, 4, 16)
    assert torch.equal(load_lam(tmp_path / "lam.pt").encode(v_t, v_tk)[0], idx)


@pytest.mark.parametrize("kind", ["feature", "pixel"])
def test_128px_trains_one_step(kind):
    lam = build_lam({"model": {"_target_": TARGETS[kind][0], "image_size": 128}})
    x = torch.randint(0, 256, (4, 3, 128, 128), dtype=torch.uint8)
    y = torch.randint(0, 256, (4, 3, 128, 128), dtype=torch.uint8)
    out = lam.losses(x, y)
    out["loss"].backward()
    assert math.isfinite(out["loss"].item())
    assert lam.encode(x, y)[0].shape == (4, 4)


# -- configs ------------------------------------------------------------------------------------------
@pytest.mark.parametrize("name,cls,n,k", [("univla_like", "FeatureLAM", 4, 16), ("villax_like", "PixelLAM", 4, 32)])
def test_configs_build_the_specified_lams(name, cls, n, k):
    c = to_plain(OmegaConf.load(CONF / f"{name}.yaml"))
    assert c["name"] == name and c["frame_gap"] == 8 and c["model"]["image_size"] == 64
    lam = build_lam(c)
    assert type(lam).__name__ == cls and (lam.num_tokens, lam.codebook_size) == (n, k)
    # the data group's values win when composed with it
    both = OmegaConf.merge({"data": {"frame_gap": 5, "image_size": 128}},
                           {"lam": OmegaConf.load(CONF / f"{name}.yaml")})
    assert both.lam.frame_gap == 5 and both.lam.model.image_size == 128


# -- bad input ------------------------------------------------------------------------------------------
def test_bad_frames_fail_with_clear_errors():
    lam = build_lam(cfg("pixel", quantizer={"kind": "vq"}))
    good = torch.zeros(2, 3, SIZE, SIZE, dtype=torch.uint8)
    with pytest.raises(ValueError, match=r"expected shape \(B, 3, 32, 32\)"):
        check_frames(torch.zeros(2, SIZE, SIZE, 3, dtype=torch.uint8), SIZE)
    with pytest.raises(ValueError, match="dtype must be uint8"):
        check_frames(torch.zeros(2, 3, SIZE, SIZE, dtype=torch.int32), SIZE)
    with pytest.raises(ValueError, match=r"float frames must lie in \[0, 1\]"):
        check_frames(torch.full((2, 3, SIZE, SIZE), 255.0), SIZE)
    with pytest.raises(ValueError, match="v_tk"):
        lam.losses(good, torch.zeros(2, 3, 64, 64, dtype=torch.uint8))
    with pytest.raises(RuntimeError, match="not initialised"):
        lam.encode(good, good)  # an untrained VQ has no codebook yet


def test_bad_indices_and_codes_files_fail(tmp_path, trained):
    from uvt.data.artifacts import ArtifactError, load_codes, save_codes

    _, lam, _, _ = trained
    v_t, _ = batch_frames(2)
    with pytest.raises(ValueError, match=rf"\[0, {lam.codebook_size}\)"):
        lam.decode(v_t, torch.full((2, 4), lam.codebook_size, dtype=torch.int64))
    with pytest.raises(ValueError, match=r"expected shape \(B, 4\)"):
        lam.decode(v_t, torch.zeros(2, 3, dtype=torch.int64))
    path = save_codes(tmp_path / "codes.npz", np.array(["Toy/demo_0", "Toy/demo_0"]), np.array([0, 1]),
                      np.zeros((2, 3), np.int64), np.array([True, False]), 3, 8)
    with pytest.raises(ValueError, match=rf"N=3 tokens x K=8 .* expects N=4, K={lam.codebook_size}"):
        check_codes_match(load_codes(path), lam.num_tokens, lam.codebook_size, str(path))
    with pytest.raises(ArtifactError, match="num_tokens"):
        load_codes(path, expect_tokens=lam.num_tokens)
    bad = {"codes": np.array([[0, 1, 2, 99]]), "valid": np.array([True]), "num_tokens": 4,
           "codebook_size": lam.codebook_size}
    with pytest.raises(ValueError, match=rf"must lie in \[0, {lam.codebook_size}\)"):
        check_codes_match(bad, 4, lam.codebook_size)


def test_bad_config_and_batches_fail_before_training(tmp_path):
    train, val = loaders()
    with pytest.raises(ValueError, match="valid choices are"):
        build_lam(cfg("pixel", quantizer={"kind": "lfq"}))
    with pytest.raises(ValueError, match="do not apply to kind='fsq'"):
        build_lam(cfg("pixel", quantizer={"kind": "fsq", "kmeans_init": True}))
    with pytest.raises(ValueError, match="give 12 codes"):
        build_lam(cfg("pixel", quantizer={"kind": "fsq", "levels": [4, 3]}))
    with pytest.raises(ValueError, match="not a LAM class"):
        build_lam({"model": {"_target_": "torch.nn.Linear"}})
    with pytest.raises(ValueError, match="32 \\* 2\\^m"):
        build_lam(cfg("pixel", image_size=48))
    with pytest.raises(ValueError, match="unknown keys"):
        train_lam({**cfg("pixel"), "metrics": {"nope": 1}}, train, val, max_steps=1, out_dir=tmp_path, seed=0)
    with pytest.raises(ValueError, match=r"\(B, 3, 64, 64\)"):  # data at 32 px, LAM configured for 64
        train_lam(cfg("pixel", image_size=64), train, val, max_steps=1, out_dir=tmp_path, seed=0)
    with pytest.raises(ValueError, match="view_index=2"):
        train_lam({**cfg("pixel"), "view_index": 2}, train, val, max_steps=1, out_dir=tmp_path, seed=0)
    assert not (tmp_path / "lam.pt").exists()


# -- slow: quality on the toy data ------------------------------------------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("name", ["univla_like", "villax_like"])
def test_shipped_configs_codes_predict_actions_better_than_shuffled(name, tmp_path):
    """The shipped configs (at the toy's 32 px and k=4) on the toy data: codes carry the motion."""
    composed = OmegaConf.merge({"data": {"image_size": SIZE, "frame_gap": GAP}},
                               {"lam": OmegaConf.load(CONF / f"{name}.yaml")})
    c = to_plain(composed.lam)
    c["metrics"].update(max_samples=2048)
    train, _ = loaders(num_demos=32, batch_size=32)
    _, m = train_lam(c, train, DataLoader(toy(12, 100), batch_size=64), max_steps=1500, out_dir=tmp_path,
                     seed=0, trainer_kwargs={"enable_progress_bar": False, "logger": False})
    assert m["probe_r2"] > m["probe_r2_shuffled"] + 0.15, m
    assert m["nmi"] > m["nmi_shuffled"] + 0.1, m
    assert m["recon_gap"] > 0, m
    assert m["codebook_usage"] >= 0.5, m
