"""The paper's §IV-F analysis: t-SNE / cluster metrics of u_t vs a_t, and the smoothness of decoded
actions vs demonstrations. See docs/analysis.md; the notebooks in notebooks/ call these.

Attributes resolve lazily, so ``python -m uvt.analysis.tsne`` runs without a double import and
``import uvt.analysis`` stays light (scikit-learn, matplotlib, torch load on first use)."""

from importlib import import_module

_EXPORTS = {
    "embed_tsne": "tsne", "cluster_metrics": "tsne", "compare_spaces": "tsne", "plot_tsne": "tsne",
    "subsample": "tsne",
    "mean_squared_jerk": "smoothness", "high_freq_energy_fraction": "smoothness",
    "smoothness_table": "smoothness", "plot_trajectories": "smoothness", "format_table": "smoothness",
    "load_targets_with_actions": "io", "policy_vs_demo_series": "io", "demo_action_series": "io",
    "ensure_run_dir": "io", "stage_path": "io", "RunDirError": "io", "PolicyDemoSeries": "io",
    "SMOKE_COMMAND": "io",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name):
    if name in _EXPORTS:
        return getattr(import_module(f"uvt.analysis.{_EXPORTS[name]}"), name)
    raise AttributeError(f"module 'uvt.analysis' has no attribute {name!r}")
