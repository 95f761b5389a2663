"""Quality metrics of a trained LAM, each with a control that a useless LAM would match.

* codebook usage (fraction of K that occurs) and perplexity (exp entropy; 1 = collapsed, K = uniform)
* future reconstruction with the true codes vs the same codes shuffled across samples
  (ΔPSNR for a pixel LAM, feature-MSE gap for a feature LAM; positive = the codes carry the change)
* a ridge probe from one-hot codes to the action chunk, R² of out-of-fold predictions (folds of whole
  demos), vs the same probe on shuffled codes
* NMI between codes and k-means-discretised action chunks, vs shuffled codes
"""

from __future__ import annotations

import logging

import numpy as np
import torch
import torch.nn.functional as F
from sklearn.cluster import KMeans
from sklearn.linear_model import Ridge
from sklearn.metrics import normalized_mutual_info_score, r2_score

from .batch import lam_inputs
from .protocol import LatentActionModel

log = logging.getLogger(__name__)


def codebook_stats(indices: np.ndarray, codebook_size: int) -> dict[str, float]:
    """Usage and perplexity over all tokens (one shared codebook) and averaged per token position."""
    indices = np.asarray(indices)

    def one(x):
        counts = np.bincount(x.reshape(-1), minlength=codebook_size).astype(np.float64)
        p = counts[counts > 0] / counts.sum()
        return float((counts > 0).mean()), float(np.exp(-(p * np.log(p)).sum()))

    usage, ppl = one(indices)
    per = [one(indices[:, n]) for n in range(indices.shape[1])]
    return {"codebook_usage": usage, "perplexity": ppl,
            "codebook_usage_per_token": float(np.mean([u for u, _ in per])),
            "perplexity_per_token": float(np.mean([p for _, p in per]))}


def one_hot_codes(indices: np.ndarray, codebook_size: int) -> np.ndarray:
    """(S, N) -> (S, N*K) float32, the MVAE code encoder's input layout."""
    s, n = indices.shape
    out = np.zeros((s, n * codebook_size), np.float32)
    out[np.arange(s)[:, None], np.arange(n)[None] * codebook_size + indices] = 1.0
    return out


def heldout_folds(groups: np.ndarray, num_folds: int, rng: np.random.Generator) -> np.ndarray:
    """Fold id per row, whole demos per fold (no leakage between neighbouring frames of a demo);
    rows are dealt out at random when there is a single demo."""
    uniq = np.unique(groups)
    if len(uniq) >= 2:
        fold_of = dict(zip(rng.permutation(uniq), np.arange(len(uniq)) % min(num_folds, len(uniq))))
        return np.array([fold_of[g] for g in groups])
    return rng.permutation(len(groups)) % num_folds


def probe_r2(x: np.ndarray, y: np.ndarray, folds: np.ndarray, alpha: float) -> float:
    """Ridge x -> y; R² of the pooled out-of-fold predictions (each fold predicted by a probe fit on the
    others), averaged over the standardised action dimensions that vary."""
    sd = y.std(0)
    keep = sd > 1e-6
    if not keep.any() or len(np.unique(folds)) < 2:
        return float("nan")
    yz = (y[:, keep] - y[:, keep].mean(0)) / sd[keep]
    pred = np.empty_like(yz)
    for f in np.unique(folds):
        test = folds == f
        pred[test] = Ridge(alpha=alpha).fit(x[~test], yz[~test]).predict(x[test])
    return float(r2_score(yz, pred, multioutput="uniform_average"))


def code_action_nmi(indices: np.ndarray, action_labels: np.ndarray) -> tuple[float, float]:
    """(mean over token positions of NMI(token, action cluster), NMI(joint code, action cluster))."""
    per = [normalized_mutual_info_score(action_labels, indices[:, n]) for n in range(indices.shape[1])]
    joint = np.unique(indices, axis=0, return_inverse=True)[1].reshape(-1)
    return float(np.mean(per)), float(normalized_mutual_info_score(action_labels, joint))


def _psnr(mse: float) -> float:
    """PSNR of the mean squared error over the whole set (frames in [0, 1]). Per-sample PSNR would be
    infinite for a copy of a static scene and dominate the mean."""
    return float(10.0 * np.log10(1.0 / max(mse, 1e-12)))


@torch.no_grad()
def collect_eval_set(loader, view_index: int, max_samples: int) -> dict:
    """Up to max_samples samples with a valid future: frames of one camera, actions, demo names."""
    v_t, v_tk, actions, demos, n = [], [], [], [], 0
    for batch in loader:
        inp = lam_inputs(batch, view_index)
        keep = inp.valid
        if "actions" not in batch:
            raise KeyError("LAM metrics need batch['actions'] (B, k, d) for the probe and NMI")
        v_t.append(inp.v_t[keep].cpu())
        v_tk.append(inp.v_tk[keep].cpu())
        actions.append(batch["actions"][keep].float().flatten(1).cpu())
        demos += [d for d, k in zip(batch.get("demo", ["?"] * len(keep)), keep.tolist()) if k]
        n += int(keep.sum())
        if n >= max_samples:
            break
    if n == 0:
        raise ValueError("LAM metrics: the loader yielded no sample with future_valid=True")
    return {"v_t": torch.cat(v_t)[:max_samples], "v_tk": torch.cat(v_tk)[:max_samples],
            "actions": torch.cat(actions)[:max_samples].numpy(), "demo": np.asarray(demos[:max_samples])}


@torch.no_grad()
def lam_quality_metrics(lam: LatentActionModel, loader, *, view_index: int | None = None,
                        max_samples: int = 2048, batch_size: int = 256, probe_folds: int = 5,
                        ridge_alpha: float = 1.0, action_clusters: int = 16, min_usage: float = 0.5,
                        seed: int = 0) -> dict:
    """All metrics above as a plain dict (JSON-ready)."""
    view = int(getattr(lam, "view_index", 0) if view_index is None else view_index)
    data = collect_eval_set(loader, view, max_samples)
    s = len(data["demo"])
    rng = np.random.default_rng(seed)
    perm = torch.from_numpy(rng.permutation(s))
    device = next(lam.parameters()).device if isinstance(lam, torch.nn.Module) else torch.device("cpu")

    idx = torch.cat([lam.encode(data["v_t"][i:i + batch_size].to(device),
                                data["v_tk"][i:i + batch_size].to(device))[0].cpu()
                     for i in range(0, s, batch_size)])
    out = {"num_samples": s, **codebook_stats(idx.numpy(), lam.codebook_size)}

    # Reconstruction with true vs shuffled codes (per-sample errors, then averaged).
    space = getattr(lam, "prediction_space", None)
    if hasattr(lam, "predict_future") and space in ("pixels", "features"):
        err_true, err_shuf, err_copy = [], [], []
        shuffled = idx[perm]
        for i in range(0, s, batch_size):
            vt, vtk = data["v_t"][i:i + batch_size].to(device), data["v_tk"][i:i + batch_size].to(device)
            pred, target = lam.predict_future(vt, vtk, idx[i:i + batch_size].to(device))
            pred_s, _ = lam.predict_future(vt, vtk, shuffled[i:i + batch_size].to(device))
            # "copy" baseline: v_t itself (or its target features) as the prediction: no change.
            if space == "pixels":
                copy = vt.float() / 255.0 if vt.dtype == torch.uint8 else vt.float()
            else:
                copy = lam.predict_future(vt, vt, idx[i:i + batch_size].to(device))[1]
            for acc, p in ((err_true, pred), (err_shuf, pred_s), (err_copy, copy)):
                acc.append(F.mse_loss(p, target, reduction="none").flatten(1).mean(1))
        t, sh, cp = (float(torch.cat(e).mean()) for e in (err_true, err_shuf, err_copy))
        if space == "pixels":
            t, sh, cp = _psnr(t), _psnr(sh), _psnr(cp)
            out.update(psnr_true=t, psnr_shuffled=sh, psnr_copy=cp, delta_psnr=t - sh, recon_gap=t - sh)
        else:
            out.update(feature_mse_true=t, feature_mse_shuffled=sh, feature_mse_copy=cp,
                       feature_mse_gap=sh - t, recon_gap=sh - t)

    # Probe and NMI: codes vs the action chunk a_{t:t+k}.
    codes = idx.numpy()
    x = one_hot_codes(codes, lam.codebook_size)
    y = data["actions"]
    folds = heldout_folds(data["demo"], probe_folds, rng)
    out["probe_r2"] = probe_r2(x, y, folds, ridge_alpha)
    out["probe_r2_shuffled"] = probe_r2(x[perm.numpy()], y, folds, ridge_alpha)
    ys = (y - y.mean(0)) / np.maximum(y.std(0), 1e-6)
    labels = KMeans(n_clusters=min(action_clusters, s), n_init=4, random_state=seed).fit_predict(ys)
    out["nmi"], out["nmi_joint"] = code_action_nmi(codes, labels)
    out["nmi_shuffled"], out["nmi_joint_shuffled"] = code_action_nmi(codes[perm.numpy()], labels)
    out["codebook_healthy"] = bool(out["codebook_usage"] >= min_usage)
    if not out["codebook_healthy"]:
        log.warning("LAM codebook usage %.3f < %.2f of K=%d (perplexity %.2f): the quantiser has (partly) collapsed",
                    out["codebook_usage"], min_usage, lam.codebook_size, out["perplexity"])
    return out
