"""Find the run directories and sweep roots below the given directories, and expand a sweep root's grid
(``multirun.yaml``, as Hydra's basic sweeper does) to list the points that have no job directory."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

from uvt.report.runs import Issue, ReportError, Run, is_run_dir


@dataclass
class GridPoint:
    identity: dict[str, str]    # key -> canonical value, for the keys that name the job directory
    dirname: str                # hydra.job.override_dirname of the job


def _canon(value: Any) -> str:
    return json.dumps(value, sort_keys=True, default=str)


def _shown(canon: str) -> str:
    v = json.loads(canon)
    return v if isinstance(v, str) else canon


def _identity(overrides, exclude: set[str]) -> dict[str, str]:
    return {o.key_or_group: _canon(o.value()) for o in overrides if o.key_or_group not in exclude}


def _exclude_keys(mr) -> set[str]:
    keys = OmegaConf.select(mr, "hydra.job.config.override_dirname.exclude_keys", default=None)
    return set(OmegaConf.to_container(keys)) if keys is not None else set()


def _grid(overrides) -> list[tuple[str, ...]]:
    """Every job of a basic grid sweep, as its override lines: the cartesian product of each override's
    values (a sweep's, or the one value), in order, as Hydra's basic sweeper expands it (public Override API)."""
    import itertools

    choices = [[f"{o.get_key_element()}={v}" for v in o.sweep_string_iterator()] if o.is_sweep_override()
               else [f"{o.get_key_element()}={o.get_value_element_as_str()}"] for o in overrides]
    return list(itertools.product(*choices))


def sweep_grid(root: Path) -> tuple[list[GridPoint], str | None]:
    """The grid points of ``<root>/multirun.yaml`` (sweeper params + command-line sweeps), or ([], why not)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    try:
        mr = OmegaConf.load(root / "multirun.yaml")
        sweeper = OmegaConf.select(mr, "hydra.sweeper._target_", default="")
        params_node = OmegaConf.select(mr, "hydra.sweeper.params", default=None)
        params = OmegaConf.to_container(params_node, resolve=False) if params_node is not None else {}
        task_node = OmegaConf.select(mr, "hydra.overrides.task", default=None)
        task = [str(x) for x in OmegaConf.to_container(task_node)] if task_node is not None else []
        od = OmegaConf.select(mr, "hydra.job.config.override_dirname", default=None)
        exclude = _exclude_keys(mr)
        kv_sep, item_sep = (str(od.kv_sep), str(od.item_sep)) if od is not None else ("=", ",")
    except Exception as e:
        return [], f"is unreadable ({type(e).__name__}: {e}): its grid is not expanded"
    if sweeper and not str(sweeper).endswith("BasicSweeper"):
        return [], f"uses the sweeper {sweeper}, not Hydra's basic grid sweeper: its grid is not expanded"
    try:
        parser = OverridesParser.create()
        lines = [f"{k}={v}" for k, v in params.items()] + task
        # One override per key, the last one: a command-line sweep replaces the sweeper's params for its key,
        # as Hydra's basic sweeper does (`-m +sweep=x seed=0,1` runs seeds 0 and 1 only).
        jobs = _grid(list({o.get_key_element(): o for o in parser.parse_overrides(lines)}.values()))
    except Exception as e:
        return [], f"has a sweep that cannot be expanded here ({type(e).__name__}: {e})"
    points = []
    for job in jobs:
        parsed = parser.parse_overrides(list(job))
        kept = sorted(o.input_line for o in parsed if o.key_or_group not in exclude)
        points.append(GridPoint(_identity(parsed, exclude), item_sep.join(kept).replace("=", kv_sep)))
    return points, None


def missing_grid_points(root: Path, runs: list[Run]) -> tuple[list[Issue], int | None]:
    """Issues for the grid points of ``root`` that no job below it was launched with, and the number of
    grid points (None when the grid could not be expanded: the issue says why)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    points, note = sweep_grid(root)
    if note:
        return [Issue(str(root / "multirun.yaml"), note, "grid")], None
    parser, exclude = OverridesParser.create(), _exclude_keys(OmegaConf.load(root / "multirun.yaml"))
    jobs = []
    for r in runs:
        if r.path != root and root in r.path.parents and r.overrides:
            try:
                jobs.append(_identity(parser.parse_overrides(r.overrides), exclude))
            except Exception:
                continue
    swept = [k for k in dict.fromkeys(k for p in points for k in p.identity)
             if len({p.identity.get(k) for p in points}) > 1]
    issues = []
    for p in points:
        if not any(all(j.get(k) == v for k, v in p.identity.items()) for j in jobs):
            shown = ", ".join(f"{k}={_shown(p.identity[k])}" for k in sorted(swept) if k in p.identity) \
                or "(the only point)"
            issues.append(Issue(str(root / p.dirname), f"grid point {shown} of {root / 'multirun.yaml'} has no job "
                                                       f"directory (never launched)", "grid"))
    return issues, len(points)


def discover(dirs: list[str | Path]) -> tuple[list[Path], list[Path]]:
    """(run directories, sweep roots) in and below ``dirs``. A directory with neither is an error."""
    runs: dict[Path, None] = {}
    sweeps: dict[Path, None] = {}
    for d in map(Path, dirs):
        if not d.exists():
            raise ReportError(f"{d}: no such directory")
        if not d.is_dir():
            raise ReportError(f"{d}: not a directory (give run directories or sweep roots)")
        found, grid_roots = 0, []
        for root, subdirs, files in os.walk(d):
            r = Path(root)
            if "multirun.yaml" in files:
                sweeps.setdefault(r, None)
                grid_roots.append(r)
            if is_run_dir(r):
                runs.setdefault(r, None)
                found += 1
                subdirs[:] = []      # a run's own folders hold no runs
                continue
            subdirs[:] = sorted(s for s in subdirs if not s.startswith("."))
        if not found:
            msg = (f"{d}: no runs found: looked in it and below it for run directories (a .hydra/config.yaml, "
                   f"metrics.json or status.json, as train.py writes them)")
            for g in grid_roots:
                points, note = sweep_grid(g)
                msg += f"; {g / 'multirun.yaml'} " + (note or f"lists {len(points)} grid point(s), none has a job "
                                                              f"directory yet")
            raise ReportError(msg)
    return sorted(runs), sorted(sweeps)
