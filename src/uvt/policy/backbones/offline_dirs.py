"""Local ``save_pretrained`` directories of the published backbones with random weights and an
offline tokenizer, for running the real-size path where no model hub can be reached.

The weights are random (seeded); the shapes are the published ones (``published.py``). The
tokenizer is a byte-level BPE trained with ``tokenizers`` on the given instructions: it has far
fewer tokens than the real one, but every id it emits is an id of the real vocabulary, and the
embedding table keeps the real size (257 216 for PaliGemma, 151 936 for Qwen2.5). Each directory
gets a ``uvt_random_init.json`` saying what it holds, so it is never mistaken for released weights.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch

from uvt.policy.backbones.published import MODELS, published_config

PAD, EOS, BOS, UNK = "<pad>", "<eos>", "<bos>", "<unk>"
MARKER = "uvt_random_init.json"
DTYPES = {"bfloat16": torch.bfloat16, "float32": torch.float32}


def train_bpe_tokenizer(instructions: list[str], vocab_size: int, *, add_bos: bool):
    """A byte-level BPE over ``instructions`` as a transformers fast tokenizer (pad, eos, bos, unk)."""
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, processors, trainers
    from transformers import PreTrainedTokenizerFast

    texts = sorted({s.strip() for s in instructions if isinstance(s, str) and s.strip()})
    if not texts:
        raise ValueError("the BPE tokenizer needs instruction strings to train on; got none")
    tok = Tokenizer(models.BPE(unk_token=UNK))
    tok.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    tok.decoder = decoders.ByteLevel()
    # Sorted, deduplicated input: the vocabulary does not depend on the order the suites list their tasks.
    tok.train_from_iterator(texts, trainers.BpeTrainer(vocab_size=vocab_size, special_tokens=[PAD, EOS, BOS, UNK],
                                                       initial_alphabet=pre_tokenizers.ByteLevel.alphabet()))
    if add_bos:  # Gemma prompts start with <bos>
        tok.post_processor = processors.TemplateProcessing(single=f"{BOS} $A",
                                                           special_tokens=[(BOS, tok.token_to_id(BOS))])
    return PreTrainedTokenizerFast(tokenizer_object=tok, pad_token=PAD, eos_token=EOS, bos_token=BOS, unk_token=UNK)


def _build(name: str, layers: int | None):
    from transformers import PaliGemmaForConditionalGeneration, Qwen2ForCausalLM, SiglipVisionModel

    cfg = published_config(name, layers)
    cls = {"paligemma-3b-pt-224": PaliGemmaForConditionalGeneration, "qwen2.5-0.5b": Qwen2ForCausalLM,
           "siglip-base-patch16-224": SiglipVisionModel}[name]
    return cls(cfg)


def count_parameters(name: str, layers: int | None = None) -> int:
    """Parameters of the model, counted on the meta device (nothing is allocated)."""
    with torch.device("meta"):
        return sum(p.numel() for p in _build(name, layers).parameters())


def write_model_dir(name: str, out_dir: str | Path, *, instructions: list[str] | None = None,
                    layers: int | None = None, dtype: str = "bfloat16", seed: int = 0,
                    tokenizer_vocab: int = 2048) -> dict:
    """Write ``out_dir`` (config.json, safetensors weights, tokenizer files for the language models,
    the marker file); returns the marker's content. ``layers``: the reduced depth (None: published)."""
    if name not in MODELS:
        raise ValueError(f"unknown model {name!r}; known: {', '.join(MODELS)}")
    if dtype not in DTYPES:
        raise ValueError(f"dtype must be one of {sorted(DTYPES)}, got {dtype!r}")
    out = Path(out_dir)
    tokenizer = None
    if name != "siglip-base-patch16-224":   # the vision tower alone reads no text
        tokenizer = train_bpe_tokenizer(list(instructions or []), tokenizer_vocab, add_bos=name.startswith("paligemma"))
    previous = torch.get_default_dtype()
    try:
        # Built directly in the saved dtype: a 3B model in bf16 needs 6 GB here instead of 12.
        torch.set_default_dtype(DTYPES[dtype])
        with torch.random.fork_rng(devices=[]):
            torch.manual_seed(seed)
            model = _build(name, layers)
    finally:
        torch.set_default_dtype(previous)
    out.mkdir(parents=True, exist_ok=True)
    model.save_pretrained(out)
    params = sum(p.numel() for p in model.parameters())
    del model
    info = {"model": name, "weights": "random (seeded), not released weights", "seed": seed, "dtype": dtype,
            "layers": layers if layers is not None else "published", "parameters": params}
    if tokenizer is not None:
        tokenizer.save_pretrained(out)
        info["tokenizer"] = (f"byte-level BPE, {len(tokenizer)} tokens, trained offline on "
                             f"{len(set(instructions or []))} instruction strings")
    (out / MARKER).write_text(json.dumps(info, indent=2) + "\n")
    return info
