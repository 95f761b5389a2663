"""The real-size path at reduced depth: the published PaliGemma-3B-pt-224, Qwen2.5-0.5B and SigLIP-B/16
configs with every width and the real vocabularies but 1 layer, written as save_pretrained directories
(uvt.policy.backbones.offline_dirs, what scripts/make_real_size_dirs.py runs), loaded by uvt's own
loading code, with the real-size heads (conf/head/*_real.yaml, depth cut to 2) and the uvt target at
224 px: one training step and one predict_action each. The full-depth run is benchmarks/bench_real_size.py."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from transformers import AutoTokenizer

from helpers import ROOT, train_env
from uvt.mvae.artifact import MVAEArtifact
from uvt.mvae.model import MVAE
from uvt.policy import build_policy, load_policy
from uvt.policy.backbones.offline_dirs import MARKER, count_parameters, train_bpe_tokenizer
from uvt.policy.backbones.published import MODELS, published_config
from uvt.policy.optim import build_optimizer

CONF = ROOT / "conf"
B, K, D, P, N_TOK, CB, IMG = 1, 8, 7, 9, 4, 16, 224
INSTR = ["pick up the black bowl between the plate and the ramekin and place it on the plate",
         "open the top drawer of the cabinet", "put the cream cheese in the bowl"]
STATS = dict(action_stats={"q01": [-1.0] * D, "q99": [1.0] * D}, proprio_stats={"q01": [-1.0] * P, "q99": [1.0] * P})


def conf(group: str, name: str) -> dict:
    return yaml.safe_load((CONF / group / f"{name}.yaml").read_text())


@pytest.fixture(scope="module")
def dirs(tmp_path_factory) -> dict[str, Path]:
    """The script itself, in its own process (its memory is not this test's): 1 layer, every width."""
    root = tmp_path_factory.mktemp("real_size")
    res = subprocess.run([sys.executable, str(ROOT / "scripts" / "make_real_size_dirs.py"), "--out", str(root),
                          "--layers", "1"], capture_output=True, text=True, timeout=600, env=train_env())
    assert res.returncode == 0, res.stdout[-2000:] + res.stderr[-4000:]
    assert "tokenizer corpus:" in res.stdout
    return {name: root / name for name in MODELS}


def test_published_configs_have_the_published_sizes():
    # Model cards: PaliGemma 3B (2.92 B), Qwen2.5-0.5B (0.49 B), SigLIP-B/16 vision tower (~93 M).
    n = {name: count_parameters(name) for name in MODELS}
    assert 2.90e9 < n["paligemma-3b-pt-224"] < 2.95e9
    assert 0.49e9 < n["qwen2.5-0.5b"] < 0.50e9
    assert 0.090e9 < n["siglip-base-patch16-224"] < 0.095e9
    pg = published_config("paligemma-3b-pt-224")
    assert (pg.vision_config.image_size // pg.vision_config.patch_size) ** 2 == 256   # 256 image tokens
    assert (pg.text_config.num_hidden_layers, pg.text_config.hidden_size, pg.vision_config.num_hidden_layers) == \
        (18, 2048, 27)
    with pytest.raises(ValueError, match="layers must be >= 1"):
        published_config("qwen2.5-0.5b", layers=0)
    with pytest.raises(ValueError, match="unknown model"):
        published_config("qwen2.5-7b")


def test_reduced_depth_directories_keep_every_width_and_the_real_vocabulary(dirs):
    for name, d in dirs.items():
        saved = json.loads((d / "config.json").read_text())
        full = published_config(name).to_dict()
        if name == "paligemma-3b-pt-224":
            for tower in ("text_config", "vision_config"):
                assert saved[tower]["num_hidden_layers"] == 1
                for key in ("hidden_size", "intermediate_size", "num_attention_heads"):
                    assert saved[tower][key] == full[tower][key], (tower, key)
            assert saved["text_config"]["vocab_size"] == 257216
        else:
            assert saved["num_hidden_layers"] == 1
            for key in ("hidden_size", "intermediate_size", "num_attention_heads"):
                assert saved[key] == full[key], (name, key)
        assert json.loads((d / MARKER).read_text())["weights"].startswith("random")
    tok = AutoTokenizer.from_pretrained(dirs["qwen2.5-0.5b"], local_files_only=True)
    ids = tok(INSTR[0])["input_ids"]
    assert 0 < len(tok) < 151936 and max(ids) < len(tok)
    assert tok.decode(ids) == INSTR[0]                         # byte-level BPE: lossless
    pg_tok = AutoTokenizer.from_pretrained(dirs["paligemma-3b-pt-224"], local_files_only=True)
    assert pg_tok(INSTR[1])["input_ids"][0] == pg_tok.bos_token_id   # Gemma prompts start with <bos>
    assert not (dirs["siglip-base-patch16-224"] / "tokenizer.json").exists()


def test_bpe_tokenizer_needs_instructions_and_ignores_their_order():
    with pytest.raises(ValueError, match="instruction strings"):
        train_bpe_tokenizer(["", "  "], 256, add_bos=False)
    a = train_bpe_tokenizer(INSTR, 512, add_bos=False)
    assert a.get_vocab() == train_bpe_tokenizer(INSTR[::-1] + INSTR, 512, add_bos=False).get_vocab()


def artifact() -> MVAEArtifact:
    torch.manual_seed(0)
    hp = {**conf("mvae", "release")["model"], "chunk": K, "action_dim": D, "num_tokens": N_TOK, "codebook_size": CB}
    return MVAEArtifact(MVAE(**hp), STATS["action_stats"], K, D, hp["latent_dim"], N_TOK, CB, {"model": hp})


def family(name: str, dirs: dict[str, Path]) -> tuple[dict, dict]:
    """The uvt_pi05 / uvt_vla_adapter backbone and real-size head, with the LoRA of the papers' recipes."""
    if name == "pi05":
        bb = {**conf("backbone", "paligemma"), "pretrained_path": str(dirs["paligemma-3b-pt-224"]),
              "freeze_vision": True, "lora": {"r": 16, "alpha": 16, "dropout": 0.0, "target_modules": "all-linear"}}
        head = {**conf("head", "flow_matching_real"), "depth": 2}
    else:
        bb = {**conf("backbone", "qwen25_0p5b"), "lm_path": str(dirs["qwen2.5-0.5b"]),
              "vision_path": str(dirs["siglip-base-patch16-224"])}
        head = conf("head", "regression_real")       # depth null: one block per (here: the one) LM layer
    return bb, head


def batch(seed: int = 0) -> dict:
    g = torch.Generator().manual_seed(seed)
    return {"images": torch.randint(0, 256, (B, 2, 3, IMG, IMG), dtype=torch.uint8, generator=g),
            "proprio": torch.rand(B, P, generator=g) * 2 - 1, "instruction": INSTR[:B],
            "actions": torch.rand(B, K, D, generator=g) * 2 - 1, "action_mask": torch.ones(B, K, dtype=torch.bool),
            "uvt": torch.randn(B, 32, generator=g), "uvt_valid": torch.ones(B, dtype=torch.bool)}


@pytest.mark.parametrize("name", ["pi05", "vla_adapter"])
def test_real_widths_train_one_step_and_act(dirs, name, tmp_path):
    bb, head = family(name, dirs)
    m = build_policy(bb, head, conf("target", "uvt"), chunk=K, action_dim=D, proprio_dim=P, num_views=2,
                     image_size=IMG, instructions=INSTR, mvae_artifact=artifact(), **STATS)
    assert m.backbone.image_size == 224 and m.backbone.vocab_size == (257216 if name == "pi05" else 151936)
    assert m.head.config["width"] == head["width"]
    lm = m.backbone.model.language_model if name == "pi05" else m.backbone.lm
    lm_trainable = [n for n, p in lm.named_parameters() if p.requires_grad]
    assert lm_trainable and all("lora_" in n for n in lm_trainable)
    if name == "pi05":
        assert not any(p.requires_grad for p in m.backbone.model.vision_tower.parameters())
    opt = build_optimizer(m.backbone, [m.head, m.target], {**head["optim"], "warmup_steps": 0}, total_steps=1)
    frozen = lm.embed_tokens.weight[:64].clone()
    out_before = m.head.out.weight.clone()
    m.train()
    torch.manual_seed(0)
    loss = m._step(batch())[2]["loss"]
    assert torch.isfinite(loss)
    loss.backward()
    # Every adapter is on the loss's graph (the flow head's adaLN-Zero gates make the first step's
    # backbone gradient exactly zero, so "has a gradient" is the check, not "moved").
    assert all(p.grad is not None for n, p in lm.named_parameters() if "lora_" in n)
    opt["optimizer"].step()
    assert not torch.equal(m.head.out.weight, out_before)
    torch.testing.assert_close(lm.embed_tokens.weight[:64], frozen, rtol=0, atol=0)

    obs = {k: (v.numpy() if torch.is_tensor(v) else v) for k, v in batch(1).items()
           if k in ("images", "proprio", "instruction")}
    m.reset()
    a = m.predict_action(obs)
    assert a.shape == (B, K, D) and a.dtype == np.float32 and np.isfinite(a).all()
    if name == "vla_adapter":   # the 0.5B one is small enough to hold twice: the checkpoint rebuilds it
        ckpt = tmp_path / "policy.ckpt"
        torch.save({"hyper_parameters": dict(m.hparams), "state_dict": m.state_dict()}, ckpt)
        loaded = load_policy(ckpt)
        loaded.reset()
        m.reset()
        np.testing.assert_array_equal(m.predict_action(obs), loaded.predict_action(obs))
