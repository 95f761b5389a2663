"""uvt: Unified Visuomotor Targets for training vision-language-action robot policies."""

import os

from omegaconf import OmegaConf

__version__ = "0.1.0"

# `${uvt.cwd:}`: the directory the command started in. Unlike `${hydra:runtime.cwd}` it resolves
# before Hydra has a job too, which the sweep directory of a multirun needs (conf/paths/default.yaml).
if not OmegaConf.has_resolver("uvt.cwd"):
    OmegaConf.register_new_resolver("uvt.cwd", os.getcwd)
