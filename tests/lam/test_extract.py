"""Code extraction over a toy dataset: every sample once, the validity mask, the codes artifact."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

from uvt.data.artifacts import load_codes
from uvt.lam import build_lam, check_codes_match, extract_codes, write_codes_artifact
from uvt.lam.toy import MovingSquareDataset


@pytest.fixture(scope="module")
def lam_and_data():
    torch.manual_seed(0)
    ds = MovingSquareDataset(num_demos=5, episode_len=20, image_size=32, frame_gap=4, seed=0)
    lam = build_lam({"name": "toy", "frame_gap": 4,
                     "model": {"_target_": "uvt.lam.models.PixelLAM", "image_size": 32, "codebook_size": 16}})
    return lam.eval(), ds  # untrained FSQ LAM: codes are still a deterministic function of the frames


def test_extraction_covers_every_sample_and_honours_the_mask(lam_and_data, tmp_path):
    lam, ds = lam_and_data
    loader = DataLoader(ds, batch_size=16, shuffle=True, generator=torch.Generator().manual_seed(1))
    out = extract_codes(lam, loader, progress=False)
    assert len(out["t"]) == len(ds) == 100
    keys = {(d, int(t)) for d, t in zip(out["demo"], out["t"])}
    assert keys == {(f"Toy/demo_{i}", t) for i in range(5) for t in range(20)}
    assert list(zip(out["demo"], out["t"])) == sorted(zip(out["demo"], out["t"]))  # canonical order
    expected_valid = out["t"] + 4 <= 19
    np.testing.assert_array_equal(out["valid"], expected_valid)
    assert (out["codes"][~out["valid"]] == 0).all()
    assert out["codes"].dtype == np.int64 and out["codes"].shape == (100, 4)

    # the codes equal a direct encode of the same frames
    i = int(np.flatnonzero(out["valid"])[7])
    d, t = int(out["demo"][i].split("_")[-1]), int(out["t"][i])
    item = ds[d * 20 + t]
    idx, _ = lam.encode(item["images"][None, 0], item["future_images"][None, 0])
    np.testing.assert_array_equal(out["codes"][i], idx[0].numpy())

    # shuffled or sequential loaders give the same artifact
    seq = extract_codes(lam, DataLoader(ds, batch_size=7), progress=False)
    for key in ("demo", "t", "codes", "valid"):
        np.testing.assert_array_equal(seq[key], out[key])

    path = write_codes_artifact(tmp_path, out, lam=lam, metrics={"codebook_usage": 0.5})
    loaded = load_codes(path, expect_tokens=4, expect_codebook=16)
    check_codes_match(loaded, lam.num_tokens, lam.codebook_size, str(path))
    np.testing.assert_array_equal(loaded["codes"], out["codes"])
    meta = json.loads((tmp_path / "lam_metrics.json").read_text())
    assert meta["codes"]["num_valid"] == int(expected_valid.sum()) and meta["codes"]["frame_gap"] == 4
    assert meta["metrics"]["codebook_usage"] == 0.5


def test_repeated_samples_are_refused(lam_and_data):
    lam, ds = lam_and_data
    sub = torch.utils.data.ConcatDataset([torch.utils.data.Subset(ds, range(10))] * 2)
    with pytest.raises(ValueError, match=r"occurs more than once"):
        extract_codes(lam, DataLoader(sub, batch_size=8), progress=False)


def test_missing_keys_are_named(lam_and_data):
    lam, ds = lam_and_data
    loader = [{k: v for k, v in next(iter(DataLoader(ds, batch_size=4))).items() if k != "future_valid"}]
    with pytest.raises(KeyError, match="future_valid"):
        extract_codes(lam, loader, progress=False)
