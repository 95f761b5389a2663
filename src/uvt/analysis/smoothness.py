"""Are actions decoded from the policy's û_t smoother than the demonstrations? (paper §IV-F, Fig. 6)

Two scale-free measures per action dimension of a trajectory x (T, d), averaged over trajectories:

* **normalised mean squared jerk**: mean over t of (Δ³x_t / dt³)², divided by the variance of x over
  the trajectory. Dividing by the signal's own variance makes it independent of units and amplitude,
  so a policy does not look smoother merely by moving less.
* **high-band energy fraction**: share of the spectral energy (|rfft|² of the mean-removed signal,
  DC excluded) at frequencies above ``cutoff`` × Nyquist (default 0.25).

A dimension that is constant over a trajectory has neither (NaN) and is left out of the averages.

Trajectories (``uvt.analysis.io``): a demo's recorded actions; for the policy, open loop on the same
demo's observations, the first ``execute_steps`` steps of the chunk predicted at t = 0, n, 2n, ...
so the policy series has one action per step, as it would execute them (chunk seams included).

Command: ``python -m uvt.analysis.smoothness run_dir=PATH [demos=5 execute_steps=k split=valid
cutoff=0.25]`` writes ``<run_dir>/analysis/smoothness.png`` and ``smoothness.json``.
"""

from __future__ import annotations

import json
import sys
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

EPS = 1e-12


def _trajectories(x) -> list[np.ndarray]:
    """(T, d), (B, T, d) or a list of (T_i, d) -> list of float64 (T_i, d)."""
    if isinstance(x, (list, tuple)):
        out = [np.asarray(v, dtype=np.float64) for v in x]
    else:
        a = np.asarray(x, dtype=np.float64)
        out = [a] if a.ndim == 2 else list(a) if a.ndim == 3 else None
        if out is None:
            raise ValueError(f"expected a (T, d) or (B, T, d) array, got shape {a.shape}")
    for v in out:
        if v.ndim != 2:
            raise ValueError(f"expected (T, d) trajectories, got shape {v.shape}")
    if not out:
        raise ValueError("no trajectory given")
    return out


def _mean_over_traj(rows: list[np.ndarray], per_dim: bool):
    with warnings.catch_warnings():  # all-NaN columns (a dim constant everywhere) stay NaN quietly
        warnings.simplefilter("ignore", RuntimeWarning)
        m = np.nanmean(np.stack(rows), axis=0)
        return m if per_dim else float(np.nanmean(m))


def mean_squared_jerk(x, dt: float = 1.0, per_dim: bool = True, normalize: bool = True):
    """Mean squared third finite difference over time, divided by dt⁶ and (``normalize``) by the
    trajectory's variance per dimension. x: (T, d), (B, T, d) or a list of (T_i, d) (T >= 4).
    Returns (d,) averaged over trajectories, or (``per_dim=False``) the mean over dimensions."""
    rows = []
    for v in _trajectories(x):
        if v.shape[0] < 4:
            raise ValueError(f"mean_squared_jerk: need T >= 4 steps for a third difference, got {v.shape[0]}")
        msj = np.mean((np.diff(v, n=3, axis=0) / dt ** 3) ** 2, axis=0)
        if normalize:
            var = v.var(axis=0)
            msj = np.where(var > EPS, msj / np.maximum(var, EPS), np.nan)
        rows.append(msj)
    return _mean_over_traj(rows, per_dim)


def high_freq_energy_fraction(x, cutoff: float = 0.25, per_dim: bool = True):
    """Fraction of spectral energy above ``cutoff`` × Nyquist, of the mean-removed signal, DC excluded.
    x: (T, d), (B, T, d) or a list of (T_i, d). Returns (d,) averaged over trajectories, or the mean
    over dimensions."""
    if not 0.0 < cutoff < 1.0:
        raise ValueError(f"cutoff is a fraction of Nyquist in (0, 1), got {cutoff}")
    rows = []
    for v in _trajectories(x):
        T = v.shape[0]
        if T < 4:
            raise ValueError(f"high_freq_energy_fraction: need T >= 4 steps, got {T}")
        power = np.abs(np.fft.rfft(v - v.mean(axis=0), axis=0)) ** 2
        freq = np.fft.rfftfreq(T)                       # cycles / step; Nyquist = 0.5
        total = power[1:].sum(axis=0)
        high = power[freq > cutoff * 0.5].sum(axis=0)
        rows.append(np.where(total > EPS, high / np.maximum(total, EPS), np.nan))
    return _mean_over_traj(rows, per_dim)


def smoothness_table(series: Mapping[str, object], dt: float = 1.0, cutoff: float = 0.25) -> dict[str, dict]:
    """name -> {msj, hf_fraction (means over dims), msj_per_dim, hf_fraction_per_dim, trajectories,
    steps} for each series (an array or a list of trajectories, see ``mean_squared_jerk``)."""
    out = {}
    for name, x in series.items():
        trajs = _trajectories(x)
        msj = mean_squared_jerk(trajs, dt)
        hf = high_freq_energy_fraction(trajs, cutoff)
        out[name] = {"msj": _mean_dims(msj), "hf_fraction": _mean_dims(hf),
                     "msj_per_dim": _json_list(msj), "hf_fraction_per_dim": _json_list(hf),
                     "trajectories": len(trajs), "steps": int(sum(len(v) for v in trajs)),
                     "cutoff": float(cutoff), "dt": float(dt)}
    return out


def _mean_dims(v: np.ndarray) -> float:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return float(np.nanmean(v))


def _json_list(v: np.ndarray) -> list:
    return [None if not np.isfinite(x) else float(x) for x in np.asarray(v).ravel()]


def format_table(table: Mapping[str, dict]) -> str:
    """A markdown table of ``smoothness_table``'s means (for notebooks and the command)."""
    lines = ["| series | trajectories | steps | norm. mean sq. jerk | high-band energy |",
             "| --- | --- | --- | --- | --- |"]
    for name, r in table.items():
        lines.append(f"| {name} | {r['trajectories']} | {r['steps']} | {r['msj']:.4g} | {r['hf_fraction']:.4g} |")
    return "\n".join(lines)


def plot_trajectories(series: Mapping[str, object], dims: Sequence[int] | None = None, episode: int = 0,
                      dim_names: Sequence[str] | None = None, title: str | None = None):
    """One panel per action dimension (default: all), each series' trajectory ``episode`` over time."""
    from matplotlib.figure import Figure  # no pyplot: no global figure state, any backend

    trajs = {name: _trajectories(x) for name, x in series.items()}
    d = next(iter(trajs.values()))[0].shape[1]
    dims = list(range(d)) if dims is None else [int(i) for i in dims]
    bad = [i for i in dims if not 0 <= i < d]
    if bad:
        raise ValueError(f"plot_trajectories: dims {bad} outside [0, {d})")
    ncol = min(4, len(dims))
    nrow = int(np.ceil(len(dims) / ncol))
    fig = Figure(figsize=(3.6 * ncol, 2.6 * nrow))
    axes = fig.subplots(nrow, ncol, squeeze=False, sharex=True)
    for j, dim in enumerate(dims):
        ax = axes[j // ncol, j % ncol]
        for name, ts in trajs.items():
            if episode >= len(ts):
                raise ValueError(f"plot_trajectories: series {name!r} has {len(ts)} trajectories, no episode {episode}")
            ax.plot(ts[episode][:, dim], label=name, lw=1.2)
        ax.set_title(dim_names[dim] if dim_names else f"action dim {dim}", fontsize=9)
        ax.set_xlabel("step")
    for j in range(len(dims), nrow * ncol):
        axes[j // ncol, j % ncol].set_visible(False)
    axes[0, 0].legend(fontsize=8, frameon=False)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig


ACTION_NAMES_7 = ("dx", "dy", "dz", "droll", "dpitch", "dyaw", "gripper")  # OSC_POSE delta + gripper


def run(run_dir: str | Path, demos: int = 5, execute_steps: int | None = None, split: str | None = "valid",
        cutoff: float = 0.25, episode: int = 0, key_map=None, policy=None) -> dict:
    """Policy vs demonstration on a run: write analysis/smoothness.png and smoothness.json; return the
    JSON. ``policy``: default the run's policy stage."""
    from uvt.analysis.io import ANALYSIS_DIR, policy_vs_demo_series

    res = policy_vs_demo_series(run_dir, demos, execute_steps, policy=policy, split=split, key_map=key_map)
    series = res.series()
    table = smoothness_table(series, cutoff=cutoff)
    out = Path(run_dir) / ANALYSIS_DIR
    out.mkdir(parents=True, exist_ok=True)
    d = res.demo[0].shape[1]
    fig = plot_trajectories(series, episode=episode, dim_names=ACTION_NAMES_7 if d == 7 else None,
                            title=f"{res.demos[episode]}: executing {res.execute_steps} of {res.chunk} steps per chunk")
    fig.savefig(out / "smoothness.png", dpi=120, bbox_inches="tight")
    summary = {"run_dir": str(run_dir), "demos": res.demos, "execute_steps": res.execute_steps, "chunk": res.chunk,
               "target": res.target, "split": split, "table": table}
    (out / "smoothness.json").write_text(json.dumps(summary, indent=2))
    return summary


def main(argv: Sequence[str] | None = None) -> dict:
    from uvt.analysis.io import RunDirError, parse_overrides

    kw = parse_overrides(sys.argv[1:] if argv is None else argv,
                         {"run_dir": str, "demos": int, "execute_steps": int, "split": str, "cutoff": float,
                          "episode": int})
    if "run_dir" not in kw:
        raise SystemExit("usage: python -m uvt.analysis.smoothness run_dir=PATH [demos=5 execute_steps=k "
                         "split=valid cutoff=0.25]")
    try:
        summary = run(**kw)
    except RunDirError as e:   # a missing stage/file: the message says what produces it
        raise SystemExit(f"error: {e}") from None
    print(format_table(summary["table"]))
    print(f"wrote {Path(kw['run_dir']) / 'analysis' / 'smoothness.png'} and smoothness.json")
    return summary


if __name__ == "__main__":
    main()
