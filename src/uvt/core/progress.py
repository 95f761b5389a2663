"""The training progress display: a rich bar on a terminal, log lines with it/s and ETA otherwise.

Used by every stage that trains (LAM, MVAE, policy); ``logger.progress`` picks the mode.
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Mapping

from lightning.pytorch.callbacks.progress import ProgressBar, RichProgressBar, TQDMProgressBar

log = logging.getLogger(__name__)

PROGRESS_MODES = ("auto", "rich", "tqdm", "log")


def stdout_is_terminal() -> bool:
    """Whether rich would animate on stdout (a real, non-dumb terminal; rich's ``TTY_COMPATIBLE`` /
    ``TTY_INTERACTIVE`` variables override the detection)."""
    from rich.console import Console

    c = Console(file=sys.stdout)
    return bool(c.is_terminal and not c.is_dumb_terminal)


class StepRichProgressBar(RichProgressBar):
    """Lightning's rich bar for a step-budgeted run: shows ``step n/max_steps`` and no ``Epoch e/-2``."""

    def _get_train_description(self, current_epoch: int) -> str:
        d = f"Epoch {current_epoch}"
        if self.trainer.max_epochs is not None and self.trainer.max_epochs > 0:
            d += f"/{self.trainer.max_epochs - 1}"
        if len(self.validation_description) > len(d):
            d = f"{d:{len(self.validation_description)}}"
        return d

    def get_metrics(self, trainer, pl_module) -> dict:
        items = super().get_metrics(trainer, pl_module)
        items.pop("v_num", None)
        if trainer.max_steps and trainer.max_steps > 0:
            items = {"step": f"{trainer.global_step}/{trainer.max_steps}", **items}
        return items


class LogLineProgress(ProgressBar):
    """Progress as log lines (through ``logging``, so also into Hydra's ``<run dir>/train.log``):
    one line every ``every_n_steps`` optimiser steps, one per validation, one at the end. For
    output that is not a terminal (CI, ``nohup``, a pipe), where rich's live bar prints nothing
    until training ends and tqdm appends a carriage-return update per step."""

    def __init__(self, every_n_steps: int):
        super().__init__()
        if every_n_steps < 1:
            raise ValueError(f"every_n_steps must be >= 1, got {every_n_steps}")
        self.every_n_steps = int(every_n_steps)
        self._enabled = True
        self._t0 = 0.0
        self._step0 = 0
        self._last = -1

    def disable(self) -> None:
        self._enabled = False

    def enable(self) -> None:
        self._enabled = True

    @property
    def is_enabled(self) -> bool:
        return self._enabled

    def _line(self, trainer, pl_module, prefix: str) -> str:
        step, total = trainer.global_step, trainer.max_steps
        done = step - self._step0
        dt = max(time.time() - self._t0, 1e-9)
        rate = done / dt
        parts = [f"{prefix} step {step}" + (f"/{total}" if total and total > 0 else ""),
                 f"epoch {trainer.current_epoch}"]
        if done > 0:
            parts.append(f"{rate:.2f} it/s")
            if total and total > 0 and step < total:
                eta = (total - step) / rate
                parts.append(f"eta {int(eta // 3600)}:{int(eta % 3600 // 60):02d}:{int(eta % 60):02d}")
        metrics = {k: v for k, v in self.get_metrics(trainer, pl_module).items() if k != "v_num"}
        if metrics:
            parts.append(" ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                                  for k, v in sorted(metrics.items())))
        return " | ".join(parts)

    def on_train_start(self, trainer, pl_module) -> None:
        self._t0, self._step0, self._last = time.time(), trainer.global_step, trainer.global_step
        if self._enabled:
            log.info("training: step %d of %s", trainer.global_step, trainer.max_steps)

    def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx) -> None:
        step = trainer.global_step
        if self._enabled and step != self._last and step % self.every_n_steps == 0:
            self._last = step
            log.info(self._line(trainer, pl_module, "train"))

    def on_validation_end(self, trainer, pl_module) -> None:
        if self._enabled and not trainer.sanity_checking:
            val = {k: float(v) for k, v in trainer.callback_metrics.items() if k.startswith("val/")}
            log.info("validation at step %d: %s", trainer.global_step,
                     " ".join(f"{k}={v:.4g}" for k, v in sorted(val.items())))

    def on_train_end(self, trainer, pl_module) -> None:
        if self._enabled:
            log.info(self._line(trainer, pl_module, "done:"))


def progress_bar(lcfg: Mapping, max_steps: int, terminal: bool | None = None) -> ProgressBar:
    """The policy's progress display for ``logger.progress``: ``rich`` (Lightning's rich bar),
    ``tqdm``, ``log`` (log lines), or ``auto``: rich on a terminal, log lines otherwise."""
    mode = lcfg.get("progress", "auto")
    if mode not in PROGRESS_MODES:
        raise ValueError(f"logger.progress={mode!r}; valid: {' | '.join(PROGRESS_MODES)}")
    if mode == "auto":
        mode = "rich" if (stdout_is_terminal() if terminal is None else terminal) else "log"
    if mode == "rich":
        return StepRichProgressBar()
    if mode == "tqdm":
        return TQDMProgressBar()
    every = lcfg.get("progress_every_n_steps") or max(1, int(max_steps) // 20)
    return LogLineProgress(int(every))
