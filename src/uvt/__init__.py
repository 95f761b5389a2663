"""uvt: Unified Visuomotor Targets for training vision-language-action robot policies."""

__version__ = "0.1.0"
