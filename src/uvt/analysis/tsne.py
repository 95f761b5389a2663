"""Does u_t group by task / suite more than the action chunk a_t does? (paper §IV-F, Fig. t-SNE)

The picture is a t-SNE of both spaces over the same samples; the numbers are computed in the original
spaces (t-SNE distorts distances): the silhouette score of the label partition and the cross-validated
k-NN accuracy of predicting the label. Both spaces are z-scored per feature first, so neither wins by
its units (actions mix metres, radians and a ±1 gripper). k-NN folds hold out whole demos when the
demo of each sample is known: neighbouring steps of one trajectory are near-duplicates and would
otherwise make both spaces look perfect.

Command: ``python -m uvt.analysis.tsne run_dir=PATH [max_points=2000 seed=0 perplexity=30 chunk=k]``
writes ``<run_dir>/analysis/tsne.png`` and ``tsne.json``.
"""

from __future__ import annotations

import json
import sys
import warnings
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from sklearn.manifold import TSNE
from sklearn.metrics import silhouette_score
from sklearn.model_selection import StratifiedGroupKFold, StratifiedKFold, cross_val_score
from sklearn.neighbors import KNeighborsClassifier
from sklearn.preprocessing import StandardScaler
from threadpoolctl import threadpool_limits

SPACES = {"u": "unified target $u_t$", "a": "action chunk $a_t$"}


def embed_tsne(x: np.ndarray, seed: int, perplexity: float = 30.0, threads: int | None = 1) -> np.ndarray:
    """2-D t-SNE of (S, F) -> (S, 2). Perplexity is capped below S/3 so small sets still embed.
    ``threads``: OpenMP threads of the Barnes-Hut step (None: the library default). One by default:
    on a shared machine the default spins threads against busy cores (30-60x slower here)."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2 or x.shape[0] < 4:
        raise ValueError(f"embed_tsne: need (S >= 4, F) points, got shape {x.shape}")
    p = float(min(perplexity, (x.shape[0] - 1) / 3.0))
    tsne = TSNE(n_components=2, perplexity=p, init="pca", learning_rate="auto", random_state=seed)
    with threadpool_limits(limits=threads, user_api="openmp"):
        return tsne.fit_transform(x).astype(np.float32)


def cluster_metrics(x: np.ndarray, labels: np.ndarray, *, groups: np.ndarray | None = None, k: int = 5,
                    folds: int = 5, seed: int = 0, threads: int | None = 1) -> dict:
    """How well ``labels`` partition the points ``x`` (S, F).

    ``silhouette`` (euclidean, in [-1, 1]); ``knn_accuracy``: mean accuracy of a k-NN classifier
    over stratified folds (grouped by ``groups`` when given, so no trajectory is on both sides);
    ``knn_chance``: the majority-class rate, the accuracy of guessing. NaN where undefined
    (fewer than 2 classes, or too few samples / groups to split). ``threads``: as in ``embed_tsne``
    (scikit-learn's distance kernels use OpenMP too)."""
    with threadpool_limits(limits=threads, user_api="openmp"):
        return _cluster_metrics(x, labels, groups, k, folds, seed)


def _cluster_metrics(x, labels, groups, k, folds, seed) -> dict:
    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(labels).astype(str)
    if x.ndim != 2 or y.shape != (x.shape[0],):
        raise ValueError(f"cluster_metrics: x {x.shape} and labels {y.shape} must be (S, F) and (S,)")
    classes, counts = np.unique(y, return_counts=True)
    out = {"classes": int(len(classes)), "n": int(len(y)), "knn_chance": float(counts.max() / len(y)),
           "silhouette": float("nan"), "knn_accuracy": float("nan"), "knn_folds": 0, "knn_grouped": groups is not None}
    if len(classes) < 2 or len(classes) >= len(y):
        return out
    out["silhouette"] = float(silhouette_score(x, y))
    g = None if groups is None else np.asarray(groups).astype(str)
    n_splits = min(folds, int(counts.min()) if g is None else len(np.unique(g)))
    if n_splits < 2:
        return out
    cv = (StratifiedKFold if g is None else StratifiedGroupKFold)(n_splits=n_splits, shuffle=True, random_state=seed)
    with warnings.catch_warnings():  # a class with fewer groups than folds is expected with few demos
        warnings.simplefilter("ignore", UserWarning)
        splits = list(cv.split(x, y, g))
    knn = KNeighborsClassifier(n_neighbors=max(1, min(k, min(len(tr) for tr, _ in splits))))
    out["knn_accuracy"] = float(np.mean(cross_val_score(knn, x, y, cv=splits)))
    out["knn_folds"] = int(n_splits)
    return out


def subsample(labels: Mapping[str, np.ndarray], max_points: int, seed: int) -> np.ndarray:
    """Sorted indices of at most ``max_points`` samples, drawn with a seeded RNG, stratified by the
    joint label (each stratum keeps its share, at least one sample)."""
    keys = list(labels)
    n = len(labels[keys[0]]) if keys else 0
    if n <= max_points:
        return np.arange(n)
    strata = np.array(["\x1f".join(map(str, row)) for row in zip(*(labels[k] for k in keys))])
    perm = np.random.default_rng(seed).permutation(n)
    take = []
    for s in np.unique(strata):
        members = perm[strata[perm] == s]             # this stratum, in random order
        take.append(members[:max(1, int(len(members) * max_points / n))])
    idx = np.concatenate(take)
    if len(idx) < max_points:                         # rounding down left room: fill at random
        rest = perm[~np.isin(perm, idx)]
        idx = np.concatenate([idx, rest[:max_points - len(idx)]])
    elif len(idx) > max_points:                       # the one-per-stratum floor overshot: trim at random
        idx = np.random.default_rng(seed + 1).choice(idx, max_points, replace=False)
    return np.sort(idx)


def compare_spaces(u: np.ndarray, a_flat: np.ndarray, labels: Mapping[str, np.ndarray], seed: int = 0,
                   max_points: int = 2000, *, group_key: str | None = "demo", standardize: bool = True,
                   embed: bool = True, perplexity: float = 30.0, k: int = 5, folds: int = 5) -> dict:
    """Metrics (and t-SNE embeddings) of u (S, D) and a_flat (S, k*d) over the same samples.

    ``labels``: name -> (S,) array. ``labels[group_key]`` (default 'demo', if present) is not scored:
    it names each sample's trajectory and groups the k-NN folds. Returns ``{"metrics": JSON-able
    {"n_points", "seed", "standardize", "spaces": {"u"|"a": {"dim", "original": {label: ...},
    "tsne": {label: ...}}}}, "index": picked rows, "labels": {label: picked}, "embedding": {"u", "a"}}``
    (``embedding`` and ``tsne`` only with ``embed``)."""
    u, a = np.asarray(u, dtype=np.float64), np.asarray(a_flat, dtype=np.float64)
    if u.ndim != 2 or a.ndim != 2 or u.shape[0] != a.shape[0]:
        raise ValueError(f"compare_spaces: u {u.shape} and a_flat {a.shape} must be (S, D) and (S, F) with one S")
    for name, v in labels.items():
        if np.shape(v) != (u.shape[0],):
            raise ValueError(f"compare_spaces: labels[{name!r}] has shape {np.shape(v)}, expected ({u.shape[0]},)")
    groups_all = np.asarray(labels[group_key]) if group_key and group_key in labels else None
    scored = {name: np.asarray(v) for name, v in labels.items() if name != group_key}
    if not scored:
        raise ValueError(f"compare_spaces: no label to score (got {list(labels)}; {group_key!r} is the group key)")
    # a label with one class (the suite of a one-suite run) says nothing: left out while another remains
    several = {name: v for name, v in scored.items() if len(np.unique(v)) > 1}
    scored = several or scored
    idx = subsample(scored, max_points, seed)
    groups = groups_all[idx] if groups_all is not None else None
    picked = {name: v[idx] for name, v in scored.items()}
    result = {"index": idx, "labels": picked, "embedding": {},
              "metrics": {"n_points": int(len(idx)), "n_total": int(u.shape[0]), "seed": int(seed),
                          "standardize": bool(standardize), "knn_k": int(k), "spaces": {}}}
    for space, x in (("u", u[idx]), ("a", a[idx])):
        if standardize:
            x = StandardScaler().fit_transform(x)
        m = {"dim": int(x.shape[1]),
             "original": {n: cluster_metrics(x, y, groups=groups, k=k, folds=folds, seed=seed)
                          for n, y in picked.items()}}
        if embed:
            e = embed_tsne(x, seed, perplexity)
            result["embedding"][space] = e
            m["tsne"] = {n: cluster_metrics(e, y, groups=groups, k=k, folds=folds, seed=seed)
                         for n, y in picked.items()}
        result["metrics"]["spaces"][space] = m
    return result


def plot_tsne(result: dict, label_keys: Sequence[str] | None = None, point_size: float = 4.0):
    """Rows = labels (default: task, suite), columns = u_t | a_t; each panel titled with the
    original-space silhouette and k-NN accuracy. Takes ``compare_spaces(..., embed=True)``."""
    from matplotlib import colormaps
    from matplotlib.figure import Figure  # no pyplot: no global figure state, any backend

    if not result.get("embedding"):
        raise ValueError("plot_tsne: the result has no embedding; call compare_spaces(..., embed=True)")
    keys = list(label_keys or result["labels"])
    fig = Figure(figsize=(10, 4.8 * len(keys)))
    axes = fig.subplots(len(keys), 2, squeeze=False)
    for r, key in enumerate(keys):
        y = np.asarray(result["labels"][key]).astype(str)
        classes = np.unique(y)
        cmap = colormaps["tab10" if len(classes) <= 10 else "tab20"]
        for c, space in enumerate(("u", "a")):
            ax, e = axes[r, c], result["embedding"][space]
            for i, cl in enumerate(classes):
                m = y == cl
                ax.scatter(e[m, 0], e[m, 1], s=point_size, color=cmap(i % cmap.N), label=cl, alpha=0.8, linewidths=0)
            met = result["metrics"]["spaces"][space]["original"][key]
            ax.set_title(f"{SPACES[space]} by {key}\nsilhouette {met['silhouette']:.2f}\n"
                         f"k-NN acc {met['knn_accuracy']:.2f} (chance {met['knn_chance']:.2f})", fontsize=10)
            ax.set_xticks([])
            ax.set_yticks([])
        if len(classes) <= 20:
            axes[r, 1].legend(loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=7, markerscale=2, frameon=False)
    fig.tight_layout()
    return fig


def run(run_dir: str | Path, max_points: int = 2000, seed: int = 0, perplexity: float = 30.0,
        chunk: int | None = None, key_map=None) -> dict:
    """Load a run's u_t and a_t, compare them, write analysis/tsne.png and tsne.json; return the metrics."""
    from uvt.analysis.io import ANALYSIS_DIR, load_targets_with_actions

    u, a_flat, labels = load_targets_with_actions(run_dir, chunk=chunk, key_map=key_map)
    res = compare_spaces(u, a_flat, labels, seed=seed, max_points=max_points, perplexity=perplexity)
    out = Path(run_dir) / ANALYSIS_DIR
    out.mkdir(parents=True, exist_ok=True)
    fig = plot_tsne(res)
    fig.savefig(out / "tsne.png", dpi=120, bbox_inches="tight")
    metrics = {**res["metrics"], "run_dir": str(run_dir), "perplexity": float(perplexity)}
    (out / "tsne.json").write_text(json.dumps(metrics, indent=2))
    return metrics


def main(argv: Sequence[str] | None = None) -> dict:
    from uvt.analysis.io import RunDirError, parse_overrides

    kw = parse_overrides(sys.argv[1:] if argv is None else argv,
                         {"run_dir": str, "max_points": int, "seed": int, "perplexity": float, "chunk": int})
    if "run_dir" not in kw:
        raise SystemExit("usage: python -m uvt.analysis.tsne run_dir=PATH "
                         "[max_points=2000 seed=0 perplexity=30 chunk=k]")
    try:
        metrics = run(**kw)
    except RunDirError as e:   # a missing stage/file: the message says what produces it
        raise SystemExit(f"error: {e}") from None
    for space, m in metrics["spaces"].items():
        for label, v in m["original"].items():
            print(f"{space:>2} {label:<6} silhouette {v['silhouette']:+.3f}  k-NN {v['knn_accuracy']:.3f} "
                  f"(chance {v['knn_chance']:.3f})")
    print(f"wrote {Path(kw['run_dir']) / 'analysis' / 'tsne.png'} and tsne.json")
    return metrics


if __name__ == "__main__":
    main()
