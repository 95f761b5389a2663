"""Rollout evaluation: ``run`` (the runner), the metrics, the Lightning callback. See docs/evaluation.md."""

from uvt.eval.metrics import EpisodeRecord, EvalResults, episode_score, wilson_interval

__all__ = ["EpisodeRecord", "EvalResults", "RolloutEvalCallback", "episode_score", "evaluate_checkpoint", "run",
           "run_config", "wilson_interval"]


def __getattr__(name):
    # the runner and the callback pull in the simulator and Lightning: import them on first use
    if name in ("run", "run_config", "evaluate_checkpoint"):
        from uvt.eval import runner

        return getattr(runner, name)
    if name == "RolloutEvalCallback":
        from uvt.eval.callback import RolloutEvalCallback

        return RolloutEvalCallback
    raise AttributeError(f"module 'uvt.eval' has no attribute {name!r}")
