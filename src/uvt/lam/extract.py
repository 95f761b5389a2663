"""Code extraction: z_t = LAM(v_t, v_{t+k}) for every (demo, t) of a dataloader, and the codes artifact.

Validity rule: a sample whose t+k lies past the episode end (``future_valid`` False; the DataModule
then clamps the future frame to the last one) gets ``valid=False`` and a code row of zeros, which
the contract calls meaningless. Consumers mask such samples; they are never encoded.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import torch
from tqdm.auto import tqdm

from .batch import lam_inputs
from .protocol import LatentActionModel, check_indices

CODES_FILE = "codes.npz"
METRICS_FILE = "lam_metrics.json"


def extract_codes(lam: LatentActionModel, dataloader, *, view_index: int | None = None,
                  device: str | torch.device | None = None, progress: bool = True) -> dict:
    """Encode every sample the loader yields. Returns {demo (S,) str, t (S,) int64, codes (S, N) int64,
    valid (S,) bool, num_tokens, codebook_size}, sorted by (demo, t); the loader may be shuffled.
    Raises if a (demo, t) occurs twice (a sampler that repeats samples)."""
    view = int(getattr(lam, "view_index", 0) if view_index is None else view_index)
    if getattr(dataloader, "drop_last", False):
        raise ValueError("extract_codes: the DataLoader has drop_last=True, so samples would be missing from the codes")
    if device is None:
        device = next(lam.parameters()).device if isinstance(lam, torch.nn.Module) else torch.device("cpu")
    n_tok, k = int(lam.num_tokens), int(lam.codebook_size)
    demos, ts, codes, valids = [], [], [], []
    with torch.inference_mode():
        for batch in tqdm(dataloader, desc="extract codes", disable=not progress, unit="batch"):
            for key in ("demo", "t"):
                if key not in batch:
                    raise KeyError(f"extract_codes: batch is missing {key!r} (have {sorted(batch)})")
            inp = lam_inputs(batch, view)
            b = inp.valid.shape[0]
            row = torch.zeros(b, n_tok, dtype=torch.int64)
            if bool(inp.valid.any()):
                keep = inp.valid.to(inp.v_t.device)
                idx, _ = lam.encode(inp.v_t[keep].to(device, non_blocking=True),
                                    inp.v_tk[keep].to(device, non_blocking=True))
                row[inp.valid.cpu()] = idx.cpu().long()
            demos += list(batch["demo"])
            ts.append(torch.as_tensor(batch["t"]).reshape(-1).cpu().long())
            codes.append(row)
            valids.append(inp.valid.cpu())
    if not demos:
        raise ValueError("extract_codes: the dataloader yielded no batch")
    demo = np.asarray(demos, dtype=str)
    t = torch.cat(ts).numpy()
    codes_arr, valid = torch.cat(codes).numpy(), torch.cat(valids).numpy().astype(bool)
    order = np.lexsort((t, demo))
    demo, t, codes_arr, valid = demo[order], t[order], codes_arr[order], valid[order]
    dup = (demo[1:] == demo[:-1]) & (t[1:] == t[:-1])
    if dup.any():
        i = int(np.flatnonzero(dup)[0])
        raise ValueError(f"extract_codes: sample ({demo[i]}, t={t[i]}) occurs more than once; "
                         "use a sequential, non-repeating sampler for extraction")
    check_indices(codes_arr[valid], n_tok, k, "extracted codes")
    return {"demo": demo, "t": t.astype(np.int64), "codes": codes_arr.astype(np.int64), "valid": valid,
            "num_tokens": n_tok, "codebook_size": k}


def write_codes_artifact(out_dir: str | os.PathLike, extracted: dict, *, lam=None,
                         metrics: dict | None = None) -> Path:
    """``<out_dir>/codes.npz`` (via uvt.data.artifacts.save_codes) and ``<out_dir>/lam_metrics.json``
    (the LAM's quality metrics and what made the codes). Returns the codes path."""
    from uvt.data.artifacts import save_codes

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    path = out / CODES_FILE
    save_codes(path, extracted["demo"], extracted["t"], extracted["codes"], extracted["valid"],
               int(extracted["num_tokens"]), int(extracted["codebook_size"]))
    info = {"num_samples": int(len(extracted["t"])), "num_valid": int(np.sum(extracted["valid"])),
            "num_tokens": int(extracted["num_tokens"]), "codebook_size": int(extracted["codebook_size"])}
    if lam is not None:
        info.update(lam_name=getattr(lam, "name", type(lam).__name__),
                    frame_gap=getattr(lam, "frame_gap", None), view_index=getattr(lam, "view_index", None))
    (out / METRICS_FILE).write_text(json.dumps({"codes": info, "metrics": metrics or {}}, indent=2, sort_keys=True))
    return path
