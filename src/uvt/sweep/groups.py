"""Sweeps as a Hydra config group: ``sweeps/<name>.yaml`` -> ``+sweep=<name>``.

``register_sweeps`` puts them in Hydra's ConfigStore as the group ``sweep`` (a search-path entry cannot
map a folder called ``sweeps`` to a group called ``sweep``), which works from any working directory and
reaches joblib / submitit workers with the rest of Hydra's state.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

from omegaconf import OmegaConf


def register_sweeps(sweeps_dir: str | os.PathLike) -> list[str]:
    """Store every ``<sweeps_dir>/<name>.yaml`` as ``sweep/<name>`` (package ``_global_``) in
    Hydra's ConfigStore, so ``+sweep=<name>`` selects it. Returns the names."""
    from hydra.core.config_store import ConfigStore

    sweeps_dir = Path(sweeps_dir)
    if not sweeps_dir.is_dir():
        raise FileNotFoundError(f"no sweeps directory at {sweeps_dir}")
    cs = ConfigStore.instance()
    names = []
    for path in sorted(sweeps_dir.glob("*.yaml")):
        try:
            node = OmegaConf.load(path)
        except Exception as e:  # a YAML error: say which file
            raise ValueError(f"{path}: not a valid sweep config: {e}") from e
        cs.store(group="sweep", name=path.stem, node=node, package="_global_", provider="uvt-sweeps")
        names.append(path.stem)
    return names


SWEEPER_PLUGINS = {"optuna": ("hydra_plugins.hydra_optuna_sweeper", 'pip install -e ".[optuna]"')}


def check_sweep_plugins(argv: list[str], sweeps_dir: str | os.PathLike) -> None:
    """Fail early, naming the fix, when a selected sweep needs a sweeper plugin that is not installed
    (Hydra would only say that ``hydra/sweeper/optuna`` does not exist), or when it is asked for a dry
    run, which an optimising sweeper cannot list."""
    import importlib.util

    chosen = [a.split("=", 1)[1] for a in argv if a.startswith(("+sweep=", "sweep="))]
    for name in chosen:
        path = Path(sweeps_dir) / f"{name}.yaml"
        if not path.is_file():
            continue  # Hydra reports the unknown option with the list of valid ones
        defaults = OmegaConf.load(path).get("defaults") or []
        for d in defaults:
            if not isinstance(d, Mapping):
                continue
            for k, v in d.items():
                if str(k).strip().endswith("hydra/sweeper") and str(v) in SWEEPER_PLUGINS:
                    module, fix = SWEEPER_PLUGINS[str(v)]
                    if importlib.util.find_spec(module) is None:
                        raise SystemExit(f"sweep {name!r} ({path}) uses the {v} sweeper, which is not installed "
                                         f"({module} is missing): {fix}")
                    if any(a.lower() in ("dry_run=true", "dry_run=1") for a in argv):
                        raise SystemExit(f"dry_run=true lists the points of a grid sweep; sweep {name!r} uses the "
                                         f"{v} sweeper, which picks its points as results come in: there is no list")


