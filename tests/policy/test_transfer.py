"""uvt.policy.transfer (policy.init_from, the pretrain stage) and uvt.policy.augment (policy.augment)."""

from __future__ import annotations

import pytest
import torch
from policy.test_policy import ACTION_STATS, INSTR, P, build, make_batch

from uvt.policy.augment import augment_images, check_augment
from uvt.policy.transfer import checkpoint_digest, init_from_checkpoint, read_policy_checkpoint

OTHER_INSTR = ["open the top drawer", "turn on the stove", "put the bowl on the stove"]
OTHER_STATS = {"q01": [-2.0] * 7, "q99": [3.0] * 7}


def save(module, path):
    """What Lightning's save_checkpoint keeps of a VLAModule (hyper_parameters + state_dict)."""
    torch.save({"hyper_parameters": dict(module.hparams), "state_dict": module.state_dict()}, path)
    return path


def test_matching_tensors_load_and_the_rest_is_reported(tmp_path):
    src = build(target="action", seed=1, instructions=OTHER_INSTR, action_stats=OTHER_STATS)
    path = save(src, tmp_path / "pre.ckpt")
    dst = build(target="two_head", seed=2)                   # another target, vocabulary and data statistics
    fresh = {k: v.clone() for k, v in dst.state_dict().items()}
    report = init_from_checkpoint(dst, path)
    s, d = src.state_dict(), dst.state_dict()

    # the backbone (but the text embedding) and the head's layers of the same shape come from the checkpoint
    emb = "backbone.model.language_model.embed_tokens.weight"
    for k in d:
        if k.startswith("backbone.") and k != emb:
            assert torch.equal(d[k], s[k]), k
    assert any(k.startswith("head.") and torch.equal(d[k], s[k]) for k in d)
    # the fine-tune's own normalisation is kept
    for k in ("action_norm.q01", "action_norm.q99", "proprio_norm.q01", "proprio_norm.q99"):
        assert torch.equal(d[k], fresh[k]) and "normalisation" in report["skipped"][k]
    assert torch.allclose(d["action_norm.q01"], torch.tensor(ACTION_STATS["q01"]))
    # two-head's code head is not in an action checkpoint: it keeps its own initial weights
    missing = [k for k, why in report["skipped"].items() if why.startswith("missing")]
    assert missing and all(torch.equal(d[k], fresh[k]) for k in missing)
    assert report["loaded_tensors"] + len(report["skipped"]) == report["policy_tensors"] == len(d)
    assert 0 < report["loaded_params"] < report["policy_params"]

    # the text embedding is matched by word: shared words get the checkpoint's row, new words keep theirs
    e = report["embedding"]
    assert e["name"] == emb and e["by"] == "word" and 0 < e["rows_matched"] < e["rows"]
    sv = src.tokenizer._tok.get_vocab()
    dv = dst.tokenizer._tok.get_vocab()
    for w in ("open", "drawer", "the"):
        assert torch.equal(d[emb][dv[w]], s[emb][sv[w]]), w
    for w in ("pick", "cube", "plate"):
        assert w not in sv and torch.equal(d[emb][dv[w]], fresh[emb][dv[w]]), w
        assert w in e["new_words"]


def test_shape_mismatches_are_skipped_with_both_shapes(tmp_path):
    src = build(target="action", head="flow_matching", seed=1)
    path = save(src, tmp_path / "pre.ckpt")
    dst = build(target="uvt", head="flow_matching", seed=2)   # u_t (32) instead of actions (7) in and out
    report = init_from_checkpoint(dst, path)
    shape = {k: why for k, why in report["skipped"].items() if why.startswith("shape")}
    assert "head.out.weight" in shape and "(7, " in shape["head.out.weight"] and "(32, " in shape["head.out.weight"]
    # the same vocabulary: the embedding is an ordinary tensor, loaded whole
    assert report["embedding"] is None
    emb = "backbone.model.language_model.embed_tokens.weight"
    assert torch.equal(dst.state_dict()[emb], src.state_dict()[emb])


def test_a_missing_or_foreign_file_is_a_clear_error(tmp_path):
    with pytest.raises(FileNotFoundError, match="policy.init_from=.*no such file"):
        read_policy_checkpoint(tmp_path / "none.ckpt")
    junk = tmp_path / "junk.ckpt"
    junk.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="not a readable uvt policy checkpoint"):
        read_policy_checkpoint(junk)
    lam_like = tmp_path / "lam.ckpt"
    torch.save({"hyper_parameters": {"lam": {}}, "state_dict": {}}, lam_like)
    with pytest.raises(ValueError, match="not a uvt policy checkpoint"):
        read_policy_checkpoint(lam_like)
    assert len(checkpoint_digest(junk)) == 16


# --- augmentation -----------------------------------------------------------------------------

def test_augment_is_off_by_default_and_checked():
    assert check_augment(None, (32, 32)) is None and check_augment({}, (32, 32)) is None
    assert check_augment({"shift": 0, "crop": 1.0}, (32, 32)) is None
    assert check_augment({"shift": 4}, (32, 32)) == {"shift": 4}
    x = make_batch()["images"]
    assert augment_images(x, None) is x
    for bad, match in [({"shfit": 4}, r"unknown key.*\['shfit'\].*valid: \['shift', 'crop'\]"),
                       ({"shift": 16}, r"policy.augment.shift=16"), ({"shift": -1}, "policy.augment.shift"),
                       ({"shift": 2.5}, "policy.augment.shift"), ({"crop": 0}, r"policy.augment.crop=0.*\(0, 1\]"),
                       ({"crop": 1.5}, "policy.augment.crop"), (4, "policy.augment must be null or a mapping")]:
        with pytest.raises(ValueError, match=match):
            check_augment(bad, (32, 32))
    with pytest.raises(ValueError, match="policy.augment.shift"):
        build(augment={"shift": 40})


@pytest.mark.parametrize("aug", [{"shift": 4}, {"crop": 0.8}, {"crop": 0.8, "shift": 2}])
def test_augment_keeps_shape_and_dtype_and_differs_per_image(aug):
    img = torch.randint(0, 256, (1, 1, 3, 32, 32), dtype=torch.uint8).expand(6, 2, 3, 32, 32).contiguous()
    torch.manual_seed(0)
    out = augment_images(img, check_augment(aug, (32, 32)))
    assert out.shape == img.shape and out.dtype == torch.uint8
    flat = out.flatten(0, 1)
    assert len({bytes(f.numpy().tobytes()) for f in flat}) > 1         # each image draws its own offsets
    torch.manual_seed(0)
    assert torch.equal(out, augment_images(img, check_augment(aug, (32, 32))))   # torch's RNG alone decides


def test_shift_translates_the_image_with_edge_padding():
    img = torch.arange(8 * 8, dtype=torch.uint8).reshape(1, 1, 1, 8, 8).expand(1, 1, 3, 8, 8).contiguous()
    torch.manual_seed(0)
    seen = set()
    for _ in range(50):
        out = augment_images(img, {"shift": 2})[0, 0, 0]
        # a translation: rows and columns of the original, in order, clamped at the border
        r0, c0 = int(out[0, 0]) // 8, int(out[0, 0]) % 8
        seen.add((r0, c0))
        assert all(int(v) // 8 >= r0 for v in out[:, 0]) and all(int(v) % 8 >= c0 for v in out[0])
    assert len(seen) > 3


def test_only_training_batches_are_augmented(monkeypatch):
    m = build(augment={"shift": 4})
    calls = []
    import uvt.policy.module as M

    real = M.augment_images
    monkeypatch.setattr(M, "augment_images", lambda x, a: calls.append(x.shape) or real(x, a))
    monkeypatch.setattr(m, "log", lambda *a, **k: None)
    batch = make_batch()
    before = batch["images"].clone()
    m.train()
    m.training_step(batch, 0)
    assert len(calls) == 1 and torch.equal(batch["images"], before)    # the loader's batch is not modified
    m.eval()
    m.on_validation_epoch_start()
    with torch.no_grad():
        m.validation_step(batch, 0)
        m.predict_action({"images": batch["images"], "proprio": batch["proprio"], "instruction": list(INSTR)})
    assert len(calls) == 1
    off = build()
    assert off.augment is None and off.hparams["augment"] is None and P == 9
