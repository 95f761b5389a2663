"""Find the runs under the given directories and read what each one left behind.

A run directory is one holding ``.hydra/config.yaml``, ``metrics.json`` or ``status.json`` (what
``train.py`` writes: Hydra's composed config, ``uvt.pipeline.run``'s final metrics, and the optional
state file of a sweep driver). Its evaluations are ``eval/results_<step>.csv``, the table that
``uvt.eval.metrics.EvalResults.write`` leaves for every evaluated training step (written by
``RolloutEvalCallback``). A sweep root is a directory holding Hydra's ``multirun.yaml``; its grid
(sweeper params and command-line sweeps) is expanded to find the grid points that have no job
directory at all.

Nothing here guesses a number: every value comes from one of those files.
"""

from __future__ import annotations

import csv
import json
import os
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from omegaconf import DictConfig, ListConfig, OmegaConf

from uvt.core.config import RESULT_NEUTRAL_KEYS

RESULTS_RE = re.compile(r"^results_(\d+)\.csv$")
RESULTS_COLUMNS = ("perturbation", "suite", "task", "trials", "full", "half")   # read from results_<step>.csv
TARGET_ORDER = ("action", "two_head", "uvt")   # the paper's row order (Table III)
NO_LAM = "-"
# Config keys that never make two runs different methods: how a job runs (RESULT_NEUTRAL_KEYS), seeds
# (aggregated over), and how it was measured (the evaluation is reported in its own columns).
DEFAULT_IGNORE = (*RESULT_NEUTRAL_KEYS, "seed", "run_name", "hydra", "run_until", "objective", "eval",
                  "data.num_workers")


class ReportError(Exception):
    """A problem with the report's input that stops it (the message names the directory and why)."""


@dataclass
class Issue:
    """One entry of the report's "Missing / unfinished" section."""

    where: str      # a run directory, or the directory a missing grid point would have
    why: str
    kind: str       # state | budget | config | duplicate | grid | skipped


@dataclass
class Run:
    """One run directory and what it holds."""

    path: Path
    config: dict | None = None        # the composed config, resolved (paths and hydra nodes dropped)
    raw: dict | None = None           # the same, unresolved (to tell interpolated keys from chosen ones)
    overrides: list[str] = field(default_factory=list)   # .hydra/overrides.yaml
    metrics: dict | None = None       # metrics.json
    status: dict | None = None        # status.json (optional)
    evals: dict[int, list[dict]] = field(default_factory=dict)   # step -> rows of results_<step>.csv
    issues: list[Issue] = field(default_factory=list)
    label: dict[str, str] = field(default_factory=dict)          # filled by uvt.report.stats.assign_methods
    method: str = ""

    # -- what the files say ----------------------------------------------------------------------
    @property
    def state(self) -> str:
        s = (self.status or {}).get("state")
        if s:
            return str(s)
        if self.metrics is not None:
            return "done"
        # Hydra's config alone (e.g. left by `dry_run=true`): the job never trained.
        started = bool(self.evals) or (self.path / "checkpoints").exists()
        return "unfinished" if started else "not started"

    @property
    def restored(self) -> bool:
        """A record made from a generated report (``uvt.report.records.from_report``): done, with its
        evaluation tables, but no metrics.json and no wall time."""
        return bool((self.status or {}).get("restored_from"))

    @property
    def seed(self) -> int | None:
        if self.config is not None and self.config.get("seed") is not None:
            return int(self.config["seed"])
        if self.metrics is not None and self.metrics.get("seed") is not None:
            return int(self.metrics["seed"])
        return None

    def _get(self, dotted: str, default: Any = None) -> Any:
        node: Any = self.config
        for part in dotted.split("."):
            if not isinstance(node, dict) or part not in node:
                return default
            node = node[part]
        return node

    @property
    def target(self) -> str:
        return str(self._get("target.name", "?"))

    @property
    def head(self) -> str:
        return str(self._get("head.name", "?"))

    @property
    def uses_lam(self) -> bool:
        return self.target in ("two_head", "uvt") and not self._get("mvae.codes_file")

    @property
    def lam(self) -> str:
        if self.target in ("two_head", "uvt") and self._get("mvae.codes_file"):
            return f"codes_file:{Path(str(self._get('mvae.codes_file'))).name}"
        return str(self._get("lam.name", "?")) if self.uses_lam else NO_LAM

    def not_policy_reason(self) -> str | None:
        """Why this run has no policy evaluation to report, or None when it should have one."""
        if self.config is None:
            return None
        if self._get("mvae.source") == "synthetic":
            return "not a policy run (mvae.source=synthetic)"
        if self._get("run_until", "policy") != "policy":
            return f"not a policy run (run_until={self._get('run_until')})"
        ev = self._get("eval")
        if not isinstance(ev, dict) or not ev.get("enabled", True):
            return f"evaluation disabled (eval={ev.get('name') if isinstance(ev, dict) else ev}): no success rates"
        return None

    @property
    def final_step(self) -> int | None:
        m = (self.metrics or {}).get("metrics", {})
        if "policy/steps" in m:
            return int(m["policy/steps"])
        ms = self._get("policy.max_steps")
        return int(ms) if ms is not None else None

    def expected_steps(self) -> list[int]:
        """The training steps the run's eval config evaluates at (``every_steps``, and the last step
        when ``at_end``)."""
        ev = self._get("eval") or {}
        final = self.final_step
        steps = {int(s) for s in (ev.get("every_steps") or []) if final is None or int(s) <= final}
        if ev.get("at_end", True) and final is not None:
            steps.add(final)
        return sorted(steps)

    def eval_tasks(self) -> list[str] | None:
        tasks = self._get("eval.tasks")
        return [str(t) for t in tasks] if isinstance(tasks, list) else None

    def eval_perturbations(self) -> list[str]:
        perts = self._get("eval.perturbations")
        return [str(p) for p in perts] if isinstance(perts, dict) else []


# -- discovery -----------------------------------------------------------------------------------
def is_run_dir(d: Path) -> bool:
    return (d / ".hydra" / "config.yaml").is_file() or (d / "metrics.json").is_file() or (d / "status.json").is_file()


def discover(dirs: list[str | Path]) -> tuple[list[Path], list[Path]]:
    """(run directories, sweep roots) in and below ``dirs``. A directory with neither is an error."""
    runs: dict[Path, None] = {}
    sweeps: dict[Path, None] = {}
    for d in map(Path, dirs):
        if not d.exists():
            raise ReportError(f"{d}: no such directory")
        if not d.is_dir():
            raise ReportError(f"{d}: not a directory (give run directories or sweep roots)")
        found = 0
        grid_roots = []
        for root, subdirs, files in os.walk(d):
            r = Path(root)
            if "multirun.yaml" in files:
                sweeps.setdefault(r, None)
                grid_roots.append(r)
            if is_run_dir(r):
                runs.setdefault(r, None)
                found += 1
                subdirs[:] = []      # a run's own folders (eval/, checkpoints/, ...) hold no runs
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


# -- reading one run -----------------------------------------------------------------------------
def _leaves_resolved(node: Any) -> Any:
    """Resolve what resolves; keep the raw interpolation string where resolution fails (e.g. a
    ``${hydra:...}`` outside Hydra)."""
    if isinstance(node, DictConfig):
        out = {}
        for k in node.keys():
            try:
                v = node[k]
            except Exception:
                out[k] = node._get_node(k)._value()
                continue
            out[k] = _leaves_resolved(v)
        return out
    if isinstance(node, ListConfig):
        out_l = []
        for i in range(len(node)):
            try:
                out_l.append(_leaves_resolved(node[i]))
            except Exception:
                out_l.append(node._get_node(i)._value())
        return out_l
    return node


def plain_config(cfg: DictConfig) -> tuple[dict, dict]:
    """(resolved, raw) plain dicts of a saved composed config, without ``paths`` and ``hydra`` (their
    ``${hydra:...}`` interpolations only resolve inside a Hydra job, and they never define a method)."""
    cfg = OmegaConf.create(OmegaConf.to_container(cfg, resolve=False))   # a fresh copy: not struct, not read-only
    for k in ("paths", "hydra"):
        if k in cfg:
            del cfg[k]
    raw = OmegaConf.to_container(cfg, resolve=False)
    try:
        resolved = OmegaConf.to_container(cfg, resolve=True)
    except Exception:
        resolved = _leaves_resolved(cfg)
    return resolved, raw


def read_results_csv(path: Path) -> list[dict]:
    """The rows of one ``results_<step>.csv`` (``EvalResults.to_csv``), typed; success is recomputed
    from the counts as the paper's (#full + 0.5 #half) / #trials."""
    with path.open(newline="") as f:
        reader = csv.DictReader(f)
        cols = reader.fieldnames or []
        missing = [c for c in RESULTS_COLUMNS if c not in cols]
        if missing:
            raise ValueError(f"columns {missing} missing (it has {cols}; expected those of "
                             f"uvt.eval.metrics.TABLE_COLUMNS)")
        rows = []
        for i, r in enumerate(reader, start=2):
            try:
                trials, full, half = int(r["trials"]), int(r["full"]), int(r["half"])
            except (TypeError, ValueError) as e:
                raise ValueError(f"line {i}: trials/full/half are not integers ({e})") from None
            if trials <= 0 or full < 0 or half < 0 or full + half > trials:
                raise ValueError(f"line {i}: impossible counts trials={trials} full={full} half={half}")
            rows.append({"perturbation": r["perturbation"], "suite": r["suite"], "task": r["task"],
                         "trials": trials, "full": full, "half": half})
    if not rows:
        raise ValueError("no rows (empty table: written while being read, or an interrupted write)")
    return rows


def _load_json(path: Path, run: Run, what: str) -> dict | None:
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        run.issues.append(Issue(str(run.path), f"{what} is unreadable ({e})", "state"))
        return None
    if not isinstance(data, dict):
        run.issues.append(Issue(str(run.path), f"{what} is not a JSON object", "state"))
        return None
    return data


def load_run(path: Path) -> Run:
    run = Run(Path(path))
    where = str(run.path)
    cfg_file = run.path / ".hydra" / "config.yaml"
    if cfg_file.is_file():
        try:
            run.config, run.raw = plain_config(OmegaConf.load(cfg_file))
        except Exception as e:
            run.issues.append(Issue(where, f".hydra/config.yaml is unreadable ({type(e).__name__}: {e})", "config"))
    else:
        run.issues.append(Issue(where, "no .hydra/config.yaml: its method and seed are unknown", "config"))
    ov = run.path / ".hydra" / "overrides.yaml"
    if ov.is_file():
        try:
            run.overrides = [str(x) for x in OmegaConf.to_container(OmegaConf.load(ov))]
        except Exception as e:
            run.issues.append(Issue(where, f".hydra/overrides.yaml is unreadable ({e})", "config"))
    run.metrics = _load_json(run.path / "metrics.json", run, "metrics.json")
    run.status = _load_json(run.path / "status.json", run, "status.json")
    eval_dir = run.path / "eval"
    if eval_dir.is_dir():
        for f in sorted(eval_dir.iterdir()):
            m = RESULTS_RE.match(f.name)
            if not m:
                continue
            try:
                run.evals[int(m.group(1))] = read_results_csv(f)
            except (OSError, ValueError) as e:
                run.issues.append(Issue(where, f"eval/{f.name} is unusable: {e}", "budget"))
    _check(run)
    return run


def _status_detail(status: dict) -> str:
    for k in ("error", "message", "reason", "exception"):
        if status.get(k):
            text = str(status[k]).strip().splitlines()
            return f": {text[-1][:200]}" if text else ""
    return ""


def _check(run: Run) -> None:
    """Record why a run is missing, unfinished or incomplete."""
    where = str(run.path)
    state = run.state
    if run.status is not None:
        if state == "failed":
            run.issues.append(Issue(where, f"status.json: failed{_status_detail(run.status)}", "state"))
        elif state == "running":
            run.issues.append(Issue(where, "status.json: running (the evaluations written so far are used)", "state"))
        elif state == "done" and run.metrics is None and not run.restored:
            run.issues.append(Issue(where, "status.json says done but there is no metrics.json", "state"))
        elif state != "done":
            run.issues.append(Issue(where, f"status.json: state {state!r}{_status_detail(run.status)}", "state"))
    elif run.metrics is None and state == "not started":
        run.issues.append(Issue(where, "never started (only Hydra's config, e.g. left by a dry run)", "state"))
    elif run.metrics is None:
        run.issues.append(Issue(where, "no metrics.json (not finished: killed, crashed or still running; "
                                       "no status.json to tell which)", "state"))
    if run.config is None:
        return
    skip = run.not_policy_reason()
    if skip:
        run.issues.append(Issue(where, skip, "skipped"))
        return
    final = run.final_step
    ev = run._get("eval") or {}
    for s in sorted({int(s) for s in (ev.get("every_steps") or [])}):
        if final is not None and s > final:
            run.issues.append(Issue(where, f"budget {s} is past the run's last step {final} "
                                           f"(eval.every_steps vs policy.max_steps): never evaluated", "budget"))
    finished = state == "done" and (run.metrics is not None or run.restored)
    lost = [s for s in run.expected_steps() if s not in run.evals]
    if state == "failed" and lost:
        got = " ".join(map(str, sorted(run.evals))) or "none"
        run.issues.append(Issue(where, f"failed before evaluating step(s) {' '.join(map(str, lost))} "
                                       f"(evaluated: {got})", "budget"))
        lost = []
    for s in lost:
        why = (f"no evaluation at step {s} (eval/results_{s}.csv missing)" if finished
               else f"not evaluated at step {s} yet (eval/results_{s}.csv missing)")
        run.issues.append(Issue(where, why, "budget"))
    history = ((run.metrics or {}).get("metrics") or {}).get("policy/eval_history") or {}
    for s in sorted(int(k) for k in history):
        if s not in run.evals and s not in run.expected_steps():
            run.issues.append(Issue(where, f"metrics.json has an evaluation at step {s} but "
                                           f"eval/results_{s}.csv is missing", "budget"))
    tasks = run.eval_tasks()
    perts = run.eval_perturbations()
    for step, rows in sorted(run.evals.items()):
        got_tasks = {r["task"] for r in rows}
        got_perts = {r["perturbation"] for r in rows}
        lost = [t for t in (tasks or []) if t not in got_tasks]
        lost_p = [p for p in perts if p not in got_perts]
        if lost:
            run.issues.append(Issue(where, f"eval/results_{step}.csv lacks task(s) {lost} of eval.tasks", "budget"))
        if lost_p:
            run.issues.append(Issue(where, f"eval/results_{step}.csv lacks perturbation(s) {lost_p} of "
                                           f"eval.perturbations", "budget"))


# -- sweep grids ---------------------------------------------------------------------------------
@dataclass
class GridPoint:
    lines: list[str]            # the job's overrides, as the basic sweeper hands them to the job
    identity: dict[str, str]    # key -> canonical value, for the keys that name the job directory
    dirname: str                # hydra.job.override_dirname of the job


def _canon(value: Any) -> str:
    return json.dumps(value, sort_keys=True, default=str)


def _shown(canon: str) -> str:
    v = json.loads(canon)
    return v if isinstance(v, str) else canon


def _identity(overrides, exclude: set[str]) -> dict[str, str]:
    return {o.key_or_group: _canon(o.value()) for o in overrides if o.key_or_group not in exclude}


def sweep_grid(root: Path) -> tuple[list[GridPoint], str | None]:
    """The grid points of ``<root>/multirun.yaml`` (sweeper params + command-line sweeps, expanded as
    Hydra's BasicSweeper does), or ([], why not)."""
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra.core.override_parser.overrides_parser import OverridesParser

    try:
        mr = OmegaConf.load(root / "multirun.yaml")
        sweeper = OmegaConf.select(mr, "hydra.sweeper._target_", default="")
        params_node = OmegaConf.select(mr, "hydra.sweeper.params", default=None)
        params = OmegaConf.to_container(params_node, resolve=False) if params_node is not None else {}
        task_node = OmegaConf.select(mr, "hydra.overrides.task", default=None)
        task = [str(x) for x in OmegaConf.to_container(task_node)] if task_node is not None else []
        od = OmegaConf.select(mr, "hydra.job.config.override_dirname", default=None)
        exclude = set(OmegaConf.to_container(od.exclude_keys)) if od is not None and od.exclude_keys else set()
        kv_sep = str(od.kv_sep) if od is not None else "="
        item_sep = str(od.item_sep) if od is not None else ","
    except Exception as e:
        return [], f"is unreadable ({type(e).__name__}: {e}): its grid is not expanded"
    if sweeper and not str(sweeper).endswith("BasicSweeper"):
        return [], f"uses the sweeper {sweeper}, not Hydra's basic grid sweeper: its grid is not expanded"
    lines = [f"{k}={v}" for k, v in params.items()] + task
    try:
        parser = OverridesParser.create()
        batches = BasicSweeper.split_arguments(parser.parse_overrides(lines), None)
    except Exception as e:
        return [], f"has a sweep that cannot be expanded here ({type(e).__name__}: {e})"
    points = []
    for batch in batches:
        for job in batch:
            parsed = parser.parse_overrides(list(job))
            kept = sorted(o.input_line for o in parsed if o.key_or_group not in exclude)
            points.append(GridPoint(list(job), _identity(parsed, exclude),
                                    item_sep.join(kept).replace("=", kv_sep)))
    return points, None


def missing_grid_points(root: Path, runs: list[Run]) -> tuple[list[Issue], int | None]:
    """Issues for the grid points of ``root`` that no run directory below it was launched with, and the
    number of grid points (None when the grid could not be expanded: the issue says why)."""
    from hydra.core.override_parser.overrides_parser import OverridesParser

    points, note = sweep_grid(root)
    if note:
        return [Issue(str(root / "multirun.yaml"), note, "grid")], None
    parser = OverridesParser.create()
    exclude = _exclude_keys(root)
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


def _exclude_keys(root: Path) -> set[str]:
    mr = OmegaConf.load(root / "multirun.yaml")
    keys = OmegaConf.select(mr, "hydra.job.config.override_dirname.exclude_keys", default=None)
    return set(OmegaConf.to_container(keys)) if keys is not None else set()
