"""Why a flow-matching head gains or not from u_t: offline measurements on a trained policy.

For a flow policy (target action or uvt) on validation batches:
* decoded-action L1 of the ODE sample, for several Euler step counts and initial-noise scales (0 = start
  from the mean of the noise), and of the true target through the policy's decoder (uvt: g_a(u); the
  MVAE's own decoder beside it when given): how far the samples land from the manifold the decoder knows;
* the sample's error in the head's units, per dimension, relative to the target's spread; its decoded
  error per action dimension (the gripper is one) and the median and 95th percentile of the per-sample L1,
  so that a mean that hides a few large errors shows them;
* by flow time t (bins): the flow loss and the decoded-action L1 of the one-step estimate
  x_t - t * v_hat, which is what the uvt decode term trains on.
All in normalised action units (q01/q99 -> [-1, 1]), as the policy's val/action_l1.

``python -m uvt.analysis.flow run_dir=outputs/uvt_pi05`` prints the table and writes
``<run dir>/analysis/flow_diagnostics.json`` (kept with the run's record, like the other analyses);
``ckpt=<run dir>/checkpoints/last.ckpt`` measures a run that is still training (its upstream artifacts are
found in the cache by their keys) and writes ``analysis/flow_diagnostics_<ckpt stem>.json``.
"""

from __future__ import annotations

import sys
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from uvt.analysis.io import (
    ANALYSIS_DIR,
    FLOW_DIAGNOSTICS,
    RunDirError,
    load_run_policy,
    parse_overrides,
    read_metrics,
    repo_root,
    resolve_run_dir,
    stage_path,
)
from uvt.core.fileio import write_json_atomic
from uvt.policy.targets.base import action_weights, masked_mean

T_EDGES = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)


def u_spread(u: np.ndarray) -> dict:
    """Scale of the targets the flow starts from N(0, I) to reach: overall and per dimension."""
    u = np.asarray(u, dtype=np.float64)
    mean, std = u.mean(0), u.std(0)
    return {"rows": int(u.shape[0]), "overall_std": float(u.std()), "dim_std_min": float(std.min()),
            "dim_std_max": float(std.max()), "dim_mean_min": float(mean.min()), "dim_mean_max": float(mean.max())}


def euler_sample(head, feats, shape: tuple[int, ...], *, steps: int, noise_scale: float,
                 generator: torch.Generator) -> Tensor:
    """The head's Euler integration from t = 1 to 0, with ``steps`` steps from ``noise_scale`` * N(0, I)."""
    x = noise_scale * torch.randn(shape, generator=generator, device=feats.mask.device)
    dt = 1.0 / steps
    for i in range(steps):
        t = torch.full((shape[0],), 1.0 - i * dt, device=x.device)
        x = x - dt * head.velocity(feats, x, t).float()
    return x


class _Means:
    """Running means weighted by the number of entries that count."""

    def __init__(self):
        self.sum, self.n = defaultdict(float), defaultdict(float)

    def add(self, key: str, value: Tensor, weight: float) -> None:
        self.sum[key] += float(value) * weight
        self.n[key] += weight

    def result(self) -> dict:
        return {k: self.sum[k] / self.n[k] for k in self.sum if self.n[k] > 0}


@torch.no_grad()
def flow_diagnostics(policy, batches: Sequence[dict], *, steps: Sequence[int] = (10, 20),
                     noise_scales: Sequence[float] = (1.0, 0.0), t_edges: Sequence[float] = T_EDGES,
                     mvae_decoder: torch.nn.Module | None = None, seed: int = 0) -> dict:
    """The measurements of this module's docstring on ``batches`` (the policy DataModule's)."""
    head, target = policy.head, policy.target
    if getattr(head, "kind", None) != "flow":
        raise ValueError(f"flow diagnostics need a flow-matching head, got {type(head).__name__}")
    is_uvt = target.name == "uvt"
    policy.eval()
    gen = torch.Generator(device=policy.device).manual_seed(seed)
    m = _Means()
    rel_err, sample_err = [], []
    dim_err = [0.0, 0.0]      # decoded sample's |error| summed per action dimension, and the entries counted
    for batch in batches:
        batch = {k: v.to(policy.device) if isinstance(v, Tensor) else v for k, v in batch.items()}
        feats = policy.encode(batch["images"], batch["proprio"], batch["instruction"])
        a = policy._actions(batch)
        w = action_weights(batch)
        if is_uvt:
            w = w & batch["uvt_valid"].view(-1, 1, 1)
            x = target.head_units(batch["uvt"].float())
            decode = target.decode
            x_valid = batch["uvt_valid"]
        else:
            x, decode, x_valid = a, (lambda y: y), torch.ones(a.shape[0], dtype=torch.bool, device=a.device)
        n = float(w.expand_as(a).sum())
        if n == 0:
            continue

        def l1(pred: Tensor, a: Tensor = a, w: Tensor = w) -> Tensor:
            return masked_mean((pred.float() - a).abs(), w)

        if is_uvt:
            m.add("true_target_decoded_l1", l1(decode(x)), n)
            if mvae_decoder is not None:
                raw = batch["uvt"].float()
                m.add("true_target_mvae_decoder_l1", l1(mvae_decoder(raw).view_as(a)), n)
        for k in steps:
            for s in noise_scales:
                xs = euler_sample(head, feats, tuple(x.shape), steps=k, noise_scale=s, generator=gen)
                m.add(f"sample_l1/steps={k}/noise={s:g}", l1(decode(xs)), n)
                if is_uvt and mvae_decoder is not None and k == steps[0] and s == noise_scales[0]:
                    u_s = xs.flatten(1) * target.u_scale + target.u_shift
                    m.add("sample_mvae_decoder_l1", l1(mvae_decoder(u_s).view_as(a)), n)
                if k == steps[0] and s == noise_scales[0] and x_valid.any():
                    rel_err.append((xs - x)[x_valid].flatten(1).abs().cpu())
                    # where the decoded error lands: per action dimension (the gripper is one) and per sample
                    we = w.expand_as(a).float()
                    err = (decode(xs).float() - a).abs() * we
                    dim_err[0] += err.sum((0, 1)).cpu()
                    dim_err[1] += we.sum((0, 1)).cpu()
                    counted = we.sum((1, 2)) > 0
                    sample_err.append((err.sum((1, 2))[counted] / we.sum((1, 2))[counted]).cpu())
        for lo, hi in zip(t_edges[:-1], t_edges[1:]):
            t = torch.full((a.shape[0],), (lo + hi) / 2, device=a.device)
            eps = torch.randn(x.shape, generator=gen, device=a.device)
            tt = t.view(-1, *([1] * (x.ndim - 1)))
            x_t = tt * eps + (1 - tt) * x
            v_hat = head.velocity(feats, x_t, t).float()
            flow = (v_hat - (eps - x)).pow(2)
            m.add(f"flow_loss/t={lo:.1f}-{hi:.1f}", masked_mean(flow, x_valid.view(-1, *([1] * (x.ndim - 1)))),
                  float(x_valid.sum()))
            m.add(f"one_step_l1/t={lo:.1f}-{hi:.1f}", l1(decode(x_t - tt * v_hat)), n)
    out: dict[str, Any] = {"target": target.name, "head_steps": int(head.num_steps), **m.result()}
    if rel_err:
        err = torch.cat(rel_err).mean(0).numpy()           # per head-unit dim: mean |x_sample - x|
        out["sample_abs_err_per_dim"] = [float(e) for e in err]
    if sample_err:
        per_sample = torch.cat(sample_err).numpy()
        out["sample_l1_p50"], out["sample_l1_p95"] = (float(np.percentile(per_sample, q)) for q in (50, 95))
        out["sample_abs_err_per_action_dim"] = [float(e) for e in (dim_err[0] / dim_err[1].clamp_min(1.0))]
    return out


def run_config(run_dir: Path):
    """The run's composed config (.hydra/config.yaml), with the paths Hydra filled in at run time set."""
    from omegaconf import OmegaConf

    f = run_dir / ".hydra" / "config.yaml"
    if not f.is_file():
        raise RunDirError(f"{f}: no such file; the run directory of a train.py run has it")
    cfg = OmegaConf.load(f)
    hydra = run_dir / ".hydra" / "hydra.yaml"
    cwd = OmegaConf.select(OmegaConf.load(hydra), "hydra.runtime.cwd") if hydra.is_file() else None
    cfg.paths.root_dir = str(cwd or repo_root(run_dir))   # where it ran: the cache default is relative to it
    cfg.paths.run_dir = str(run_dir)
    return cfg


def upstream_paths(run_dir: Path, cfg) -> dict[str, Path]:
    """Where the run's upstream artifacts are: from its metrics.json once it finished, else located by
    their keys (a run still training)."""
    if (run_dir / "metrics.json").is_file():
        return {name: stage_path(run_dir, name) for name in read_metrics(run_dir)["stages"] if name != "policy"}
    from uvt.pipeline.graph import stage_artifacts

    found = stage_artifacts(cfg)
    missing = [n for n, r in found.items() if not r.hit]
    if missing:
        raise RunDirError(f"{run_dir}: stages {missing} of its config are not in the cache {cfg.paths.cache_dir}")
    return {n: r.path for n, r in found.items()}


def run_batches(run_dir: Path, n: int, ckpt: str | None = None) -> tuple[Any, list[dict], dict, dict]:
    """The run's policy (or the checkpoint ``ckpt``), ``n`` of its validation batches, the targets' spread
    (uvt) and the upstream artifact paths."""
    from uvt.data.artifacts import load_targets
    from uvt.pipeline.stages import datamodule
    from uvt.policy import load_policy

    cfg = run_config(run_dir)
    policy = load_policy(ckpt) if ckpt else load_run_policy(run_dir)
    paths = upstream_paths(run_dir, cfg)
    kw, spread = {}, {}
    if policy.target.name == "uvt":
        kw["targets_file"] = paths["targets"] / "targets.npz"
        t = load_targets(kw["targets_file"])
        spread = u_spread(t["u"][t["valid"]])
    dm = datamodule(cfg, paths["demos"], **kw)
    batches = []
    for i, batch in enumerate(dm.val_dataloader()):
        if i >= n:
            break
        batches.append(batch)
    return policy, batches, spread, paths


def main(argv: Sequence[str]) -> dict:
    kw = parse_overrides(argv, {"run_dir": str, "batches": int, "seed": int, "ckpt": str})
    run_dir = resolve_run_dir(kw.get("run_dir") or "outputs/uvt_pi05")
    policy, batches, spread, paths = run_batches(run_dir, kw.get("batches", 10), kw.get("ckpt"))
    mvae_decoder = None
    if policy.target.name == "uvt":
        from uvt.mvae import load_artifact

        mvae_decoder = load_artifact(paths["mvae"]).model.action_decoder
    out = {"run_dir": str(run_dir), "ckpt": kw.get("ckpt") or "policy.ckpt", "u_spread": spread,
           **flow_diagnostics(policy, batches, mvae_decoder=mvae_decoder, seed=kw.get("seed", 0))}
    for k, v in out.items():
        if not isinstance(v, list):
            print(f"{k:40s} {v if not isinstance(v, float) else f'{v:.4f}'}")
    name = FLOW_DIAGNOSTICS if not kw.get("ckpt") else f"{Path(FLOW_DIAGNOSTICS).stem}_{Path(kw['ckpt']).stem}.json"
    write_json_atomic(run_dir / ANALYSIS_DIR / name, out)
    print(f"wrote {run_dir / ANALYSIS_DIR / name}")
    return out


if __name__ == "__main__":
    main(sys.argv[1:])
