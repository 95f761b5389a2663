"""Lightning callback: rollout evaluation of the policy being trained, at chosen steps and at the end.

Wiring (see docs/evaluation.md)::

    cb = RolloutEvalCallback.from_config(cfg.eval, output_dir=run_dir / "eval")   # None when disabled
    trainer = L.Trainer(..., callbacks=[checkpoint, *([cb] if cb else [])])

* fires on ``on_train_batch_end`` when ``trainer.global_step`` is one of ``every_steps`` (step 0 at
  train start), once per step: a set of done steps makes gradient accumulation (several batches at
  one global step) and resumed runs (the set is in the checkpoint) fire nothing twice;
* at the end of training when ``at_end`` and the final step was not evaluated yet;
* never in the sanity check; under ``fast_dev_run`` only once, at the end, with one short episode;
* rank 0 runs the rollouts, every rank waits at ``trainer.strategy.barrier``;
* the module is evaluated in eval mode under ``torch.inference_mode`` and every submodule's
  train/eval mode is restored afterwards;
* logs ``eval/<suite>/<task>/success``, ``eval/<suite>/success`` and their CI bounds to every
  logger at ``step=global_step`` (and into ``trainer.callback_metrics``), uploads the videos to a
  wandb logger, and writes ``results_<step>.md`` / ``.csv`` / ``_episodes.csv`` in ``output_dir``.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import lightning as L
import torch

from uvt.core.config import plain_mapping
from uvt.eval.metrics import EvalResults
from uvt.eval.video import log_videos

log = logging.getLogger(__name__)
FAST_DEV_MAX_STEPS = 5   # episode length of the fast_dev_run smoke evaluation


class RolloutEvalCallback(L.Callback):
    """See the module docstring. ``run_fn(policy, eval_cfg, video_dir=..., **overrides) -> EvalResults``
    defaults to ``uvt.eval.runner.run_config`` (tests inject a fake one)."""

    def __init__(self, eval_cfg: Mapping, every_steps: Iterable[int] | None = None, at_end: bool | None = None,
                 output_dir: str | Path = "eval", run_fn: Callable[..., EvalResults] | None = None):
        self.eval_cfg = plain_mapping(eval_cfg, "eval_cfg (a conf/eval/*.yaml node)")
        steps = self.eval_cfg.get("every_steps") if every_steps is None else every_steps
        self.every_steps = sorted({int(s) for s in (steps or [])})
        if any(s < 0 for s in self.every_steps):
            raise ValueError(f"every_steps must be >= 0, got {self.every_steps}")
        self.at_end = bool(self.eval_cfg.get("at_end", True)) if at_end is None else bool(at_end)
        self.output_dir = Path(output_dir)
        self.fast_dev_max_steps = int(self.eval_cfg.get("fast_dev_max_steps") or FAST_DEV_MAX_STEPS)
        if run_fn is None:
            from uvt.eval.runner import run_config

            run_fn = run_config
        self.run_fn = run_fn
        # state that survives resume
        self.done_steps: set[int] = set()
        self.last_eval_step: int | None = None
        self.best_success: float | None = None
        self.history: dict[int, float] = {}   # step -> mean suite success

    @classmethod
    def from_config(cls, eval_cfg: Mapping | None, output_dir: str | Path, **kwargs) -> RolloutEvalCallback | None:
        """The callback an eval config asks for, or None when it is absent or ``enabled: false``."""
        if eval_cfg is None:
            return None
        cfg = plain_mapping(eval_cfg, "eval_cfg (a conf/eval/*.yaml node)")
        if not cfg.get("enabled", True):
            return None
        return cls(cfg, output_dir=output_dir, **kwargs)

    # -- hooks ---------------------------------------------------------------------------------
    def on_train_start(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if 0 in self.every_steps and trainer.global_step == 0 and not self._skip(trainer):
            self._evaluate(trainer, pl_module)

    def on_train_batch_end(self, trainer: L.Trainer, pl_module: L.LightningModule, outputs, batch, batch_idx) -> None:
        step = trainer.global_step
        if step in self.done_steps or self._skip(trainer):
            return
        last = self.at_end and trainer.max_steps is not None and 0 < trainer.max_steps <= step
        if step in self.every_steps or last:
            # The final evaluation runs here, not in on_train_end: Lightning runs checkpoint callbacks
            # after the others, so the last step's checkpoint already records it. A run killed during it
            # resumes from the step before and evaluates again; restoring a checkpoint at max_steps
            # instead would make Lightning skip fit, with on_train_end, and the evaluation would be lost.
            self._evaluate(trainer, pl_module)

    def on_train_end(self, trainer: L.Trainer, pl_module: L.LightningModule) -> None:
        if trainer.sanity_checking:
            return
        if trainer.fast_dev_run:
            self._evaluate(trainer, pl_module, smoke=True)
        elif self.at_end and trainer.global_step not in self.done_steps:
            self._evaluate(trainer, pl_module)

    @staticmethod
    def _skip(trainer: L.Trainer) -> bool:
        return bool(trainer.sanity_checking or trainer.fast_dev_run)

    # -- evaluation ----------------------------------------------------------------------------
    def _evaluate(self, trainer: L.Trainer, pl_module: L.LightningModule, smoke: bool = False) -> None:
        step = int(trainer.global_step)
        self.done_steps.add(step)
        state = None
        if trainer.is_global_zero:
            res = self._rollouts(pl_module, step, smoke)
            self._report(trainer, res, step)
            state = (self.last_eval_step, self.best_success, self.history)
        trainer.strategy.barrier("uvt_rollout_eval")
        # every rank keeps the same state, so whichever rank's checkpoint is used resumes correctly
        self.last_eval_step, self.best_success, self.history = trainer.strategy.broadcast(state, src=0)

    def _rollouts(self, pl_module: L.LightningModule, step: int, smoke: bool) -> EvalResults:
        overrides: dict[str, Any] = {}
        if smoke:
            from uvt.eval.runner import config_tasks

            overrides = {"tasks": config_tasks(self.eval_cfg)[:1], "trials_per_task": 1,
                         "max_steps": self.fast_dev_max_steps, "workers": 1}
        modes = {m: m.training for m in pl_module.modules()}
        pl_module.eval()
        try:
            with torch.inference_mode():
                res = self.run_fn(pl_module, self.eval_cfg, video_dir=self.output_dir / "videos" / f"step_{step}",
                                  **overrides)
        finally:
            for m, training in modes.items():
                m.training = training
        if not isinstance(res, EvalResults):
            raise TypeError(f"run_fn returned {type(res).__name__}, not EvalResults")
        return res

    def _report(self, trainer: L.Trainer, res: EvalResults, step: int) -> None:
        metrics = res.summary()
        mean = res.mean_success()
        self.history[step] = mean
        self.last_eval_step = step
        self.best_success = mean if self.best_success is None else max(self.best_success, mean)
        metrics["eval/best_success"] = self.best_success
        for lg in trainer.loggers:
            lg.log_metrics(metrics, step=step)
        for k, v in metrics.items():
            trainer.callback_metrics[k] = torch.tensor(float(v))
        log_videos(trainer.loggers, res.videos, step)
        paths = res.write(self.output_dir, f"results_{step}")
        log.info("rollout eval at step %d: mean success %.3f (%s)", step, mean, paths["markdown"])

    # -- resume --------------------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        return {"done_steps": sorted(self.done_steps), "last_eval_step": self.last_eval_step,
                "best_success": self.best_success, "history": {int(k): float(v) for k, v in self.history.items()}}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self.done_steps = {int(s) for s in state_dict.get("done_steps", [])}
        self.last_eval_step = state_dict.get("last_eval_step")
        self.best_success = state_dict.get("best_success")
        self.history = {int(k): float(v) for k, v in state_dict.get("history", {}).items()}
