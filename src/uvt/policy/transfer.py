"""Start a policy from another policy's weights: ``policy.init_from=<policy.ckpt>`` and the pretrain
stage (docs/pretrain.md).

``init_from_checkpoint(module, path)`` copies every tensor of the checkpoint whose name and shape match
the fresh module's: the backbone, and the head's layers whose shapes fit (a UVT or two-head target's
output layers differ from an action target's and stay freshly initialised). Two things are never
copied, by design:

* the normalisation buffers (``action_norm``, ``proprio_norm``): a fine-tune normalises with its own
  data's statistics, which the fresh module was built with;
* embedding rows of words the fine-tune's vocabulary does not share with the checkpoint's. The tiny
  backbones' word tokenizers are trained on each dataset's instructions, so the same word has another
  id in another dataset; the text embedding is therefore matched **by word** (the rows of the words
  both vocabularies hold are copied, new words keep their fresh rows), never by position.

The report says how many tensors and parameters were loaded and which were skipped, and why.
"""

from __future__ import annotations

import hashlib
import logging
from pathlib import Path
from typing import Any

import torch
from torch import nn

log = logging.getLogger(__name__)

NORM_PREFIXES = ("action_norm.", "proprio_norm.")
POLICY_HPARAMS = ("backbone", "head", "target", "tokenizer")


def read_policy_checkpoint(path: str | Path, what: str = "policy.init_from", mmap: bool = False) -> dict:
    """The checkpoint dict of a uvt policy (``policy.ckpt`` or ``checkpoints/last.ckpt`` of a run dir,
    or a pretrain stage's ``pretrain.ckpt``); a clear error naming ``what`` otherwise."""
    path = Path(path).expanduser()
    if not path.is_file():
        raise FileNotFoundError(f"{what}={path}: no such file; give a uvt policy checkpoint (a run directory's "
                                f"policy.ckpt or checkpoints/last.ckpt)")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True, mmap=mmap)
    except Exception as e:  # torch's own advice (weights_only=False) is wrong and unsafe here
        raise ValueError(f"{what}={path} ({path.stat().st_size} bytes) is not a readable uvt policy checkpoint: "
                         f"torch.load failed with {type(e).__name__}") from None
    hp = ckpt.get("hyper_parameters") if isinstance(ckpt, dict) else None
    if not isinstance(hp, dict) or "state_dict" not in ckpt or not set(POLICY_HPARAMS) <= set(hp):
        raise ValueError(f"{what}={path} is not a uvt policy checkpoint (a VLAModule's: hyper_parameters with "
                         f"{list(POLICY_HPARAMS)} and a state_dict); a LAM or MVAE checkpoint cannot start a policy")
    return ckpt


def checkpoint_digest(path: str | Path) -> str:
    """SHA-256 of the file (16 hex chars): what a user's checkpoint adds to the policy's stage key."""
    h = hashlib.sha256()
    with open(Path(path).expanduser(), "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()[:16]


def _text_embedding_name(module: nn.Module) -> str | None:
    """State-dict name of the backbone's input (word) embedding table."""
    backbone = getattr(module, "backbone", None)
    if backbone is None:
        return None
    emb = None
    for child in backbone.children():
        if hasattr(child, "get_input_embeddings"):
            emb = child.get_input_embeddings()
            break
    if emb is None:
        return None
    for name, p in module.named_parameters():
        if p is emb.weight:
            return name
    return None


def _word_vocab(state: dict) -> dict[str, int] | None:
    if state.get("kind") != "word":
        return None
    from tokenizers import Tokenizer

    return Tokenizer.from_str(state["json"]).get_vocab()


def init_from_checkpoint(module: nn.Module, path: str | Path, what: str = "policy.init_from") -> dict[str, Any]:
    """Copy the matching tensors of the policy checkpoint at ``path`` into ``module`` (a fresh VLAModule),
    in place. Returns the report: loaded tensors / parameters, the embedding rows matched by word, and
    every skipped tensor with its reason."""
    ckpt = read_policy_checkpoint(path, what)
    src: dict[str, torch.Tensor] = ckpt["state_dict"]
    dst = module.state_dict()
    emb_name = _text_embedding_name(module)
    src_vocab = _word_vocab(ckpt["hyper_parameters"]["tokenizer"])
    dst_vocab = _word_vocab(getattr(module.tokenizer, "state", {})) if hasattr(module, "tokenizer") else None
    new = dict(dst)
    loaded, params, skipped = [], 0, {}
    embedding = None
    for name, target in dst.items():
        if name.startswith(NORM_PREFIXES):
            skipped[name] = "normalisation: the fine-tune's own data statistics"
            continue
        if name not in src:
            skipped[name] = "missing from the checkpoint: keeps this policy's own initial value"
            continue
        value = src[name]
        if name == emb_name and src_vocab is not None and dst_vocab is not None and src_vocab != dst_vocab:
            rows = target.clone()
            common = [(i, src_vocab[w]) for w, i in dst_vocab.items() if w in src_vocab and src_vocab[w] < len(value)
                      and i < len(rows)]
            if common and value.shape[1:] == rows.shape[1:]:
                d, s = torch.tensor([c[0] for c in common]), torch.tensor([c[1] for c in common])
                rows[d] = value[s].to(rows.dtype)
                new[name] = rows
                loaded.append(name)
                params += len(common) * rows[0].numel()
            embedding = {"name": name, "by": "word", "rows_matched": len(common), "rows": int(len(rows)),
                         "new_words": sorted(w for w in dst_vocab if w not in src_vocab)}
            if not common or value.shape[1:] != rows.shape[1:]:
                skipped[name] = f"embedding: no shared word rows of width {tuple(rows.shape[1:])}"
            continue
        if tuple(value.shape) != tuple(target.shape):
            skipped[name] = f"shape: checkpoint {tuple(value.shape)} vs policy {tuple(target.shape)}"
            continue
        new[name] = value.to(target.dtype)
        loaded.append(name)
        params += target.numel()
    module.load_state_dict(new, strict=True)
    unused = sorted(set(src) - set(dst))
    report = {"source": str(path), "loaded_tensors": len(loaded), "loaded_params": int(params),
              "policy_tensors": len(dst), "policy_params": int(sum(v.numel() for v in dst.values())),
              "skipped": skipped, "unused": unused, "embedding": embedding}
    log.info("%s: loaded %d of %d tensors (%d of %d parameters) from %s; skipped %d, %d unused in the checkpoint",
             what, report["loaded_tensors"], report["policy_tensors"], report["loaded_params"],
             report["policy_params"], path, len(skipped), len(unused))
    if embedding is not None:
        log.info("%s: text embedding matched by word: %d of %d rows (new words keep fresh rows: %s)", what,
                 embedding["rows_matched"], embedding["rows"], embedding["new_words"][:20])
    for name, why in skipped.items():
        log.info("%s: skipped %s (%s)", what, name, why)
    return report
