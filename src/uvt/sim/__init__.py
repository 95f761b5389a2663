"""Simulation: the task registry, envs, scripted experts, episodes, collection, perturbations and the
parallel env workers. Importing this package quiets robosuite's import-time notices about optional
packages we never use (robosuite_models, the mink whole-body IK) and its private-macro-file advice;
every other robosuite warning still shows."""

import logging

_NOISE = ("Could not import robosuite_models", "Could not load the mink-based whole-body IK",
          "No private macro file found", "It is recommended to use a private macro file",
          "To setup, run: python")


class _DropImportNoise(logging.Filter):
    def filter(self, record: logging.LogRecord) -> bool:
        return not record.getMessage().startswith(_NOISE)


# robosuite logs to "robosuite_logs" (robosuite.utils.log_utils); a filter set before its import stays.
_logger = logging.getLogger("robosuite_logs")
if not any(isinstance(f, _DropImportNoise) for f in _logger.filters):
    _logger.addFilter(_DropImportNoise())
