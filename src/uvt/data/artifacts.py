"""The per-sample artifacts of docs/architecture.md: ``codes.npz`` (LAM codes z_t) and ``targets.npz``
(unified targets u_t), keyed by (demo, t).

Plain ``.npz`` (no pickled objects), written atomically (``uvt.core.fileio.atomic_path``) so a killed run
leaves either the old file or the new one, and validated on save and on load with errors that name
the file and the array.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from uvt.core.fileio import atomic_path

CODES_KEYS = ("demo", "t", "codes", "valid", "num_tokens", "codebook_size")
TARGETS_KEYS = ("demo", "t", "u", "valid")


class ArtifactError(ValueError):
    """A codes/targets artifact is malformed or does not match what the caller expects."""


def _keys(where: str, demo, t, valid) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    demo = np.asarray(demo)
    if demo.ndim != 1 or demo.dtype.kind not in "U":
        if demo.ndim == 1 and demo.dtype == object and all(isinstance(x, str) for x in demo):
            demo = demo.astype(str)
        else:
            raise ArtifactError(f"{where}: key 'demo': expected a 1-d array of str, got {demo.dtype} {demo.shape}")
    S = demo.shape[0]
    t = np.asarray(t)
    if t.dtype.kind not in "iu" or t.shape != (S,):
        raise ArtifactError(f"{where}: key 't': expected int ({S},), got {t.dtype} {t.shape}")
    if S and t.min() < 0:
        raise ArtifactError(f"{where}: key 't': negative step index {int(t.min())}")
    valid = np.asarray(valid)
    if valid.dtype != np.bool_ or valid.shape != (S,):
        raise ArtifactError(f"{where}: key 'valid': expected bool ({S},), got {valid.dtype} {valid.shape}")
    bad = [s for s in demo[:1000] if "/" not in s]
    if bad:
        raise ArtifactError(f"{where}: key 'demo': expected '<Task>/demo_<i>', got {bad[0]!r}")
    if S:  # (demo, t) must be unique: the join would be ambiguous otherwise
        order = np.lexsort((t, demo))
        dup = (demo[order][1:] == demo[order][:-1]) & (t[order][1:] == t[order][:-1])
        if dup.any():
            i = order[1:][dup][0]
            raise ArtifactError(f"{where}: duplicate row (demo={demo[i]!r}, t={int(t[i])})")
    return demo, t.astype(np.int64), valid


def _check_codes(where: str, codes, valid: np.ndarray, num_tokens: int, codebook_size: int) -> np.ndarray:
    codes = np.asarray(codes)
    S = valid.shape[0]
    if codes.dtype.kind not in "iu" or codes.ndim != 2 or codes.shape[0] != S:
        raise ArtifactError(f"{where}: key 'codes': expected int ({S}, N), got {codes.dtype} {codes.shape}")
    if num_tokens < 1 or codebook_size < 1:
        raise ArtifactError(f"{where}: num_tokens={num_tokens}, codebook_size={codebook_size}: both must be >= 1")
    if codes.shape[1] != num_tokens:
        raise ArtifactError(f"{where}: key 'codes': {codes.shape[1]} tokens per row != num_tokens={num_tokens}")
    v = codes[valid]  # rows marked invalid carry no value; only valid rows must be real indices
    if v.size and (v.min() < 0 or v.max() >= codebook_size):
        raise ArtifactError(f"{where}: key 'codes': indices outside [0, {codebook_size}) "
                            f"(min {int(v.min())}, max {int(v.max())})")
    return codes.astype(np.int64)


def _check_u(where: str, u, valid: np.ndarray) -> np.ndarray:
    u = np.asarray(u)
    S = valid.shape[0]
    if u.dtype.kind != "f" or u.ndim != 2 or u.shape[0] != S:
        raise ArtifactError(f"{where}: key 'u': expected float ({S}, D), got {u.dtype} {u.shape}")
    # Everywhere, not only in valid rows: NaN * mask 0 is still NaN in a loss. Write zeros in invalid rows.
    if not np.isfinite(u).all():
        row = int(np.argwhere(~np.isfinite(u))[0, 0])
        raise ArtifactError(f"{where}: key 'u': NaN or inf in row {row} (write zeros in invalid rows)")
    return u.astype(np.float32)


def _save_npz(path: str | os.PathLike, arrays: dict[str, np.ndarray]) -> Path:
    path = Path(path)
    if path.suffix != ".npz":
        raise ArtifactError(f"{path}: artifact files end in .npz")
    # a file object: np.savez would otherwise append '.npz' to the temp name
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        np.savez(fh, **arrays)
    return path


def _load_npz(path: str | os.PathLike, required: Sequence[str]) -> dict[str, np.ndarray]:
    path = Path(path)
    if not path.is_file():
        raise ArtifactError(f"{path}: no such artifact file")
    try:
        with np.load(path, allow_pickle=False) as z:
            out = {k: z[k] for k in z.files}
    except ValueError as e:  # object arrays need pickle: refused
        raise ArtifactError(f"{path}: not a plain npz artifact ({e})") from None
    except (OSError, EOFError) as e:
        raise ArtifactError(f"{path}: cannot read as npz ({e})") from None
    missing = [k for k in required if k not in out]
    if missing:
        raise ArtifactError(f"{path}: missing array(s) {missing}; expected {list(required)}")
    return out


def _scalar(path, z, key) -> int:
    a = z[key]
    if a.shape != () or a.dtype.kind not in "iu":
        raise ArtifactError(f"{path}: key {key!r}: expected an int scalar, got {a.dtype} {a.shape}")
    return int(a)


def save_codes(path, demo, t, codes, valid, num_tokens: int, codebook_size: int) -> Path:
    """Write codes.npz: demo (S,) str, t (S,) int64, codes (S, N) int64 in [0, K) where valid,
    valid (S,) bool, num_tokens N, codebook_size K."""
    where = f"save_codes({path})"
    demo, t, valid = _keys(where, demo, t, valid)
    codes = _check_codes(where, codes, valid, int(num_tokens), int(codebook_size))
    return _save_npz(path, {"demo": demo, "t": t, "codes": codes, "valid": valid,
                            "num_tokens": np.int64(num_tokens), "codebook_size": np.int64(codebook_size)})


def load_codes(path, expect_tokens: int | None = None, expect_codebook: int | None = None) -> dict:
    """Read and validate codes.npz -> {demo, t, codes, valid, num_tokens: int, codebook_size: int}."""
    z = _load_npz(path, CODES_KEYS)
    N, K = _scalar(path, z, "num_tokens"), _scalar(path, z, "codebook_size")
    if expect_tokens is not None and N != expect_tokens:
        raise ArtifactError(f"{path}: key 'num_tokens': {N} != expected {expect_tokens}")
    if expect_codebook is not None and K != expect_codebook:
        raise ArtifactError(f"{path}: key 'codebook_size': {K} != expected {expect_codebook}")
    demo, t, valid = _keys(str(path), z["demo"], z["t"], z["valid"])
    codes = _check_codes(str(path), z["codes"], valid, N, K)
    return {"demo": demo, "t": t, "codes": codes, "valid": valid, "num_tokens": N, "codebook_size": K}


def save_targets(path, demo, t, u, valid) -> Path:
    """Write targets.npz: demo (S,) str, t (S,) int64, u (S, D) float32 (finite), valid (S,) bool."""
    where = f"save_targets({path})"
    demo, t, valid = _keys(where, demo, t, valid)
    u = _check_u(where, u, valid)
    return _save_npz(path, {"demo": demo, "t": t, "u": u, "valid": valid})


def load_targets(path) -> dict:
    """Read and validate targets.npz -> {demo, t, u, valid}."""
    z = _load_npz(path, TARGETS_KEYS)
    demo, t, valid = _keys(str(path), z["demo"], z["t"], z["valid"])
    return {"demo": demo, "t": t, "u": _check_u(str(path), z["u"], valid), "valid": valid}
