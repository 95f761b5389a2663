"""The real-backbone path (from_pretrained from a local directory), on tiny models saved here."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from transformers import (
    PaliGemmaConfig,
    PaliGemmaForConditionalGeneration,
    PreTrainedTokenizerFast,
    Qwen2Config,
    Qwen2ForCausalLM,
    SiglipVisionConfig,
    SiglipVisionModel,
)

from uvt.policy import build_policy, load_policy
from uvt.policy.tokenizer import train_word_tokenizer

CONF = Path(__file__).resolve().parents[2] / "conf"
B, K, D, P, IMG = 2, 8, 7, 9, 32
INSTR = ["pick up the red cube", "open the top drawer"]
STATS = dict(action_stats={"q01": [-1.0] * D, "q99": [1.0] * D}, proprio_stats={"q01": [-1.0] * P, "q99": [1.0] * P})
VISION = dict(hidden_size=32, intermediate_size=64, num_hidden_layers=1, num_attention_heads=2, image_size=IMG,
              patch_size=16)


def conf(group, name):
    return yaml.safe_load((CONF / group / f"{name}.yaml").read_text())


def head():
    return {**conf("head", "regression"), "width": 32, "heads": 2, "num_queries": 4, "num_latents": 4}


def save_tokenizer(path: Path) -> None:
    from tokenizers import Tokenizer

    tok = PreTrainedTokenizerFast(tokenizer_object=Tokenizer.from_str(train_word_tokenizer(INSTR)),
                                  pad_token="[PAD]", unk_token="[UNK]", bos_token="[BOS]")
    tok.save_pretrained(path)


def obs():
    g = torch.Generator().manual_seed(0)
    return {"images": torch.randint(0, 256, (B, 2, 3, IMG, IMG), dtype=torch.uint8, generator=g).numpy(),
            "proprio": np.zeros((B, P), np.float32), "instruction": INSTR}


def reload_gives_same_actions(m, tmp_path: Path) -> None:
    """A Lightning-format checkpoint (hparams + state_dict) rebuilds without reading the weights again."""
    ckpt = tmp_path / "policy.ckpt"
    torch.save({"hyper_parameters": dict(m.hparams), "state_dict": m.state_dict()}, ckpt)
    loaded = load_policy(ckpt)
    np.testing.assert_array_equal(m.predict_action(obs()), loaded.predict_action(obs()))


def test_paligemma_from_local_directory_with_lora_and_frozen_vision(tmp_path):
    torch.manual_seed(0)
    cfg = PaliGemmaConfig(vision_config={"model_type": "siglip_vision_model", **VISION},
                          text_config={"model_type": "gemma", "hidden_size": 32, "intermediate_size": 64,
                                       "num_hidden_layers": 2, "num_attention_heads": 2, "num_key_value_heads": 1,
                                       "head_dim": 16, "vocab_size": 64}, projection_dim=32)
    ref = PaliGemmaForConditionalGeneration(cfg)
    ref.save_pretrained(tmp_path / "pg")
    save_tokenizer(tmp_path / "pg")

    bb = {**conf("backbone", "paligemma"), "pretrained_path": str(tmp_path / "pg"), "freeze_vision": True,
          "lora": {"r": 4, "alpha": 8, "dropout": 0.0, "target_modules": ["q_proj", "v_proj"]}}
    m = build_policy(bb, head(), conf("target", "action"), chunk=K, action_dim=D, proprio_dim=P, num_views=2,
                     image_size=IMG, instructions=INSTR, **STATS)
    model = m.backbone.model
    torch.testing.assert_close(model.vision_tower.state_dict(), ref.model.vision_tower.state_dict(), rtol=0, atol=0)
    q_ref = ref.model.language_model.layers[0].self_attn.q_proj.weight
    torch.testing.assert_close(model.language_model.layers[0].self_attn.q_proj.base_layer.weight, q_ref, rtol=0, atol=0)
    assert not any(p.requires_grad for p in model.vision_tower.parameters())
    lm_trainable = {n for n, p in model.language_model.named_parameters() if p.requires_grad}
    assert lm_trainable and all("lora_" in n for n in lm_trainable)
    assert all(p.requires_grad for p in m.head.parameters())
    assert m.tokenizer.state == {"kind": "pretrained", "max_length": 48, "path": str(tmp_path / "pg")}
    reload_gives_same_actions(m, tmp_path)


def test_qwen_lm_and_siglip_from_local_directories(tmp_path):
    torch.manual_seed(0)
    lm = Qwen2ForCausalLM(Qwen2Config(hidden_size=32, intermediate_size=64, num_hidden_layers=2, num_attention_heads=2,
                                      num_key_value_heads=1, vocab_size=64))
    lm.save_pretrained(tmp_path / "lm")
    save_tokenizer(tmp_path / "lm")
    vis = SiglipVisionModel(SiglipVisionConfig(**VISION))
    vis.save_pretrained(tmp_path / "vis")

    bb = {**conf("backbone", "qwen25_0p5b"), "lm_path": str(tmp_path / "lm"), "vision_path": str(tmp_path / "vis"),
          "lora": {"r": 4, "alpha": 4, "dropout": 0.0, "target_modules": "all-linear"}}
    m = build_policy(bb, head(), conf("target", "action"), chunk=K, action_dim=D, proprio_dim=P, num_views=2,
                     image_size=IMG, instructions=INSTR, **STATS)
    torch.testing.assert_close(m.backbone.vision_tower.state_dict(), vis.state_dict(), rtol=0, atol=0)
    torch.testing.assert_close(m.backbone.lm.embed_tokens.weight, lm.model.embed_tokens.weight, rtol=0, atol=0)
    assert all(p.requires_grad for p in m.backbone.vision_tower.parameters())   # freeze_vision: false
    lm_trainable = [n for n, p in m.backbone.lm.named_parameters() if p.requires_grad]
    assert lm_trainable and all("lora_" in n for n in lm_trainable)
    reload_gives_same_actions(m, tmp_path)


def test_a_model_directory_of_the_wrong_family_is_refused(tmp_path):
    Qwen2ForCausalLM(Qwen2Config(hidden_size=16, intermediate_size=32, num_hidden_layers=1, num_attention_heads=2,
                                 num_key_value_heads=1, vocab_size=32)).save_pretrained(tmp_path / "lm")
    save_tokenizer(tmp_path / "lm")
    bb = {**conf("backbone", "paligemma"), "pretrained_path": str(tmp_path / "lm")}
    with pytest.raises(ValueError, match="not 'paligemma'"):
        build_policy(bb, head(), conf("target", "action"), chunk=K, action_dim=D, proprio_dim=P, num_views=2,
                     image_size=IMG, instructions=INSTR, **STATS)
