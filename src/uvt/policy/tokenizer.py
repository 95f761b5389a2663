"""Instruction tokenizers, described by a plain ``state`` dict that travels in the policy checkpoint.

* ``word``: a word-level vocabulary trained (``tokenizers``) on the dataset's instruction strings, for
  the random-init tiny backbones. Its whole JSON lives in the state, so a checkpoint needs no files.
* ``pretrained``: the real model's tokenizer, ``AutoTokenizer.from_pretrained(path)`` from the local
  model directory (the state stores that path).
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import Tensor

PAD, UNK, BOS = "[PAD]", "[UNK]", "[BOS]"


def train_word_tokenizer(instructions: list[str], lowercase: bool = True) -> str:
    """Word-level vocabulary over ``instructions``; returns the tokenizer's JSON string."""
    from tokenizers import Tokenizer, normalizers, pre_tokenizers, processors
    from tokenizers.models import WordLevel
    from tokenizers.trainers import WordLevelTrainer

    texts = [s for s in instructions if isinstance(s, str) and s.strip()]
    if not texts:
        raise ValueError("a word tokenizer needs the dataset's instruction strings (build_policy(instructions=...)); "
                         "got none")
    tok = Tokenizer(WordLevel(unk_token=UNK))
    norm = [normalizers.NFKC()] + ([normalizers.Lowercase()] if lowercase else [])
    tok.normalizer = normalizers.Sequence(norm)
    tok.pre_tokenizer = pre_tokenizers.Whitespace()
    # Sorted input: the vocabulary (hence every id) does not depend on the dataset's sample order.
    tok.train_from_iterator(sorted(set(texts)), WordLevelTrainer(special_tokens=[PAD, UNK, BOS], min_frequency=1))
    tok.post_processor = processors.TemplateProcessing(single=f"{BOS} $A", special_tokens=[(BOS, tok.token_to_id(BOS))])
    return tok.to_str()


def tokenizer_state(cfg: dict, instructions: list[str] | None, pretrained_dir: str | None) -> dict:
    """The plain state for a backbone's ``tokenizer`` config: {kind: word|pretrained, max_length, ...}."""
    kind = cfg.get("kind", "word")
    max_length = int(cfg.get("max_length", 48))
    if kind == "word":
        return {"kind": "word", "max_length": max_length,
                "json": train_word_tokenizer(list(instructions or []), bool(cfg.get("lowercase", True)))}
    if kind == "pretrained":
        path = cfg.get("path") or pretrained_dir
        if not path:
            raise ValueError("tokenizer kind 'pretrained' needs backbone.tokenizer.path or the backbone's model "
                             "directory (pretrained_path / lm_path)")
        return {"kind": "pretrained", "max_length": max_length, "path": str(path)}
    raise ValueError(f"backbone.tokenizer.kind must be 'word' or 'pretrained', got {kind!r}")


class InstructionTokenizer:
    """Batches of instruction strings -> (ids int64 (B, L), mask bool (B, L)), padded to the longest."""

    def __init__(self, state: dict):
        self.state = dict(state)
        self.max_length = int(state["max_length"])
        if state["kind"] == "word":
            from tokenizers import Tokenizer

            self._tok = Tokenizer.from_str(state["json"])
            self.pad_id = self._tok.token_to_id(PAD)
            self._tok.enable_padding(pad_id=self.pad_id, pad_token=PAD)
            self._tok.enable_truncation(self.max_length)
            self.vocab_size = self._tok.get_vocab_size()
            self._hf = None
        elif state["kind"] == "pretrained":
            from transformers import AutoTokenizer

            path = Path(state["path"]).expanduser()
            try:
                self._hf = AutoTokenizer.from_pretrained(path, local_files_only=True)
            except (OSError, ValueError) as e:
                raise FileNotFoundError(f"no tokenizer files in {path}: save the model's tokenizer there "
                                        f"(tokenizer.save_pretrained) or set backbone.tokenizer.path") from e
            pad = self._hf.pad_token_id
            self.pad_id = int(pad if pad is not None else (self._hf.eos_token_id or 0))
            self.vocab_size = len(self._hf)
        else:
            raise ValueError(f"unknown tokenizer kind {state['kind']!r}")

    def __call__(self, texts: list[str], device: torch.device | str = "cpu") -> tuple[Tensor, Tensor]:
        if isinstance(texts, str) or not all(isinstance(t, str) for t in texts):
            raise ValueError("instruction must be a list of strings, one per sample")
        if self._hf is None:
            enc = self._tok.encode_batch(list(texts))
            ids = torch.tensor([e.ids for e in enc], dtype=torch.long)
            mask = torch.tensor([e.attention_mask for e in enc], dtype=torch.bool)
        else:
            enc = self._hf(list(texts), padding="longest", truncation=True, max_length=self.max_length,
                           return_tensors="pt")
            ids, mask = enc["input_ids"].long(), enc["attention_mask"].bool()
            ids = ids.masked_fill(~mask, self.pad_id)
        return ids.to(device, non_blocking=True), mask.to(device, non_blocking=True)
