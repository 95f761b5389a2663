"""Read what each run directory left behind (``.hydra/config.yaml``, ``metrics.json``, ``status.json``,
``eval/results_<step>.csv``) and why a run is missing, unfinished or incomplete."""

from __future__ import annotations

import csv
import json
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from omegaconf import DictConfig, ListConfig, OmegaConf

from uvt.core.config import RESULT_NEUTRAL_KEYS
from uvt.core.runfiles import METRICS_FILE, STATUS_FILE
from uvt.eval.metrics import parse_reasons

RESULTS_RE = re.compile(r"^results_(\d+)\.csv$")
RESULTS_COLUMNS = ("perturbation", "suite", "task", "trials", "full", "half")
TARGET_ORDER = ("action", "two_head", "uvt")   # the paper's row order (Table III)
NO_LAM = "-"
# Keys that never make two runs different methods: how a job runs, the seed (aggregated over), and how
# it was measured (the evaluation has its own columns).
DEFAULT_IGNORE = (*RESULT_NEUTRAL_KEYS, "seed", "run_name", "hydra", "run_until", "objective", "eval",
                  "data.num_workers")


class ReportError(Exception):
    """A problem with the report's input that stops it (the message names the directory and why)."""


@dataclass
class Issue:
    """One entry of "Missing / unfinished"."""

    where: str
    why: str
    kind: str       # state | budget | config | duplicate | grid | skipped


@dataclass
class Run:
    path: Path
    config: dict | None = None        # the composed config, resolved (paths and hydra dropped)
    raw: dict | None = None           # the same unresolved (tells interpolated keys from chosen ones)
    overrides: list[str] = field(default_factory=list)
    metrics: dict | None = None
    status: dict | None = None
    evals: dict[int, list[dict]] = field(default_factory=dict)   # step -> rows of results_<step>.csv
    issues: list[Issue] = field(default_factory=list)
    label: dict[str, str] = field(default_factory=dict)          # set by uvt.report.methods
    method: str = ""
    _episodes: dict[int, Any] = field(default_factory=dict, repr=False, compare=False)

    def episodes(self, step: int):
        """``eval/results_<step>_episodes.csv`` as a DataFrame with each episode's ``score`` (1 full, 0.5
        half), or None (older runs, restored records)."""
        if step not in self._episodes:
            import pandas as pd

            f = self.path / "eval" / f"results_{step}_episodes.csv"
            ep = pd.read_csv(f, usecols=["task", "index", "seed", "success", "half_success", "perturbation"]) \
                if f.is_file() else None
            if ep is not None:
                ep["score"] = np.where(ep["success"], 1.0, np.where(ep["half_success"], 0.5, 0.0))
            self._episodes[step] = ep
        return self._episodes[step]

    @property
    def state(self) -> str:
        s = (self.status or {}).get("state")
        if s:
            return str(s)
        if self.metrics is not None:
            return "done"
        started = bool(self.evals) or (self.path / "checkpoints").exists()   # a dry run leaves only .hydra
        return "unfinished" if started else "not started"

    @property
    def restored(self) -> bool:
        """A record made from a generated report (scripts/records_from_report.py): done, no metrics.json."""
        return bool((self.status or {}).get("restored_from"))

    @property
    def seed(self) -> int | None:
        for src in (self.config, self.metrics):
            if src is not None and src.get("seed") is not None:
                return int(src["seed"])
        return None

    def get(self, dotted: str, default: Any = None) -> Any:
        node: Any = self.config
        for part in dotted.split("."):
            if not isinstance(node, dict) or part not in node:
                return default
            node = node[part]
        return node

    @property
    def target(self) -> str:
        return str(self.get("target.name", "?"))

    @property
    def head(self) -> str:
        return str(self.get("head.name", "?"))

    @property
    def uses_lam(self) -> bool:
        return self.target in ("two_head", "uvt") and not self.get("mvae.codes_file")

    @property
    def lam(self) -> str:
        if self.target in ("two_head", "uvt") and self.get("mvae.codes_file"):
            return f"codes_file:{Path(str(self.get('mvae.codes_file'))).name}"
        return str(self.get("lam.name", "?")) if self.uses_lam else NO_LAM

    def not_policy_reason(self) -> str | None:
        """Why this run has no policy evaluation to report (None: it should have one)."""
        if self.config is None:
            return None
        if self.get("mvae.source") == "synthetic":
            return "not a policy run (mvae.source=synthetic)"
        if self.get("run_until", "policy") != "policy":
            return f"not a policy run (run_until={self.get('run_until')})"
        ev = self.get("eval")
        if not isinstance(ev, dict) or not ev.get("enabled", True):
            return f"evaluation disabled (eval={ev.get('name') if isinstance(ev, dict) else ev}): no success rates"
        return None

    @property
    def final_step(self) -> int | None:
        m = (self.metrics or {}).get("metrics", {})
        if "policy/steps" in m:
            return int(m["policy/steps"])
        ms = self.get("policy.max_steps")
        return int(ms) if ms is not None else None

    def expected_steps(self) -> list[int]:
        """The steps the eval config evaluates at: ``every_steps`` and, with ``at_end``, the last one."""
        ev, final = self.get("eval") or {}, self.final_step
        steps = {int(s) for s in (ev.get("every_steps") or []) if final is None or int(s) <= final}
        if ev.get("at_end", True) and final is not None:
            steps.add(final)
        return sorted(steps)

    def eval_tasks(self) -> list[str] | None:
        tasks = self.get("eval.tasks")
        return [str(t) for t in tasks] if isinstance(tasks, list) else None

    def eval_perturbations(self) -> list[str]:
        perts = self.get("eval.perturbations")
        return [str(p) for p in perts] if isinstance(perts, dict) else []


def is_run_dir(d: Path) -> bool:
    return (d / ".hydra" / "config.yaml").is_file() or (d / METRICS_FILE).is_file() or (d / STATUS_FILE).is_file()


def _leaves_resolved(node: Any) -> Any:
    """Resolve what resolves; keep the raw string where it fails (a ``${hydra:...}`` outside Hydra)."""
    if isinstance(node, (DictConfig, ListConfig)):
        keys = node.keys() if isinstance(node, DictConfig) else range(len(node))
        out = {}
        for k in keys:
            try:
                out[k] = _leaves_resolved(node[k])
            except Exception:
                out[k] = node._get_node(k)._value()
        return out if isinstance(node, DictConfig) else list(out.values())
    return node


def plain_config(cfg: DictConfig) -> tuple[dict, dict]:
    """(resolved, raw) plain dicts of a saved config without ``paths`` and ``hydra`` (their interpolations
    resolve only inside a Hydra job, and they never define a method)."""
    cfg = OmegaConf.create(OmegaConf.to_container(cfg, resolve=False))   # a fresh, writable copy
    for k in ("paths", "hydra"):
        cfg.pop(k, None)
    raw = OmegaConf.to_container(cfg, resolve=False)
    try:
        return OmegaConf.to_container(cfg, resolve=True), raw
    except Exception:
        return _leaves_resolved(cfg), raw


def read_results_csv(path: Path) -> list[dict]:
    """The rows of one ``results_<step>.csv``, typed (success is recomputed from the counts)."""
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
            try:
                reasons = parse_reasons(r.get("reasons"))
            except ValueError as e:
                raise ValueError(f"line {i}: {e}") from None
            rows.append({"perturbation": r["perturbation"], "suite": r["suite"], "task": r["task"],
                         "trials": trials, "full": full, "half": half, "reasons": reasons})
    if not rows:
        raise ValueError("no rows (empty table: written while being read, or an interrupted write)")
    return rows


def _load_json(path: Path, run: Run) -> dict | None:
    if not path.is_file():
        return None
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        run.issues.append(Issue(str(run.path), f"{path.name} is unreadable ({e})", "state"))
        return None
    if not isinstance(data, dict):
        run.issues.append(Issue(str(run.path), f"{path.name} is not a JSON object", "state"))
        return None
    return data


def load_run(path: Path) -> Run:
    run = Run(Path(path))
    where = str(run.path)
    cfg_file, ov = run.path / ".hydra" / "config.yaml", run.path / ".hydra" / "overrides.yaml"
    if cfg_file.is_file():
        try:
            run.config, run.raw = plain_config(OmegaConf.load(cfg_file))
        except Exception as e:
            run.issues.append(Issue(where, f".hydra/config.yaml is unreadable ({type(e).__name__}: {e})", "config"))
    else:
        run.issues.append(Issue(where, "no .hydra/config.yaml: its method and seed are unknown", "config"))
    if ov.is_file():
        try:
            run.overrides = [str(x) for x in OmegaConf.to_container(OmegaConf.load(ov))]
        except Exception as e:
            run.issues.append(Issue(where, f".hydra/overrides.yaml is unreadable ({e})", "config"))
    run.metrics = _load_json(run.path / METRICS_FILE, run)
    run.status = _load_json(run.path / STATUS_FILE, run)
    eval_dir = run.path / "eval"
    for f in sorted(eval_dir.iterdir()) if eval_dir.is_dir() else []:
        m = RESULTS_RE.match(f.name)
        if m:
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


def _state_issue(run: Run) -> str | None:
    state = run.state
    if run.status is not None:
        if state == "failed":
            return f"status.json: failed{_status_detail(run.status)}"
        if state == "running":
            return "status.json: running (the evaluations written so far are used)"
        if state == "done":
            return None if run.metrics is not None or run.restored else \
                "status.json says done but there is no metrics.json"
        return f"status.json: state {state!r}{_status_detail(run.status)}"
    if run.metrics is None:
        return ("never started (only Hydra's config, e.g. left by a dry run)" if state == "not started" else
                "no metrics.json (not finished: killed, crashed or still running; no status.json to tell which)")
    return None


def _check(run: Run) -> None:
    """Record why a run is missing, unfinished or incomplete."""
    where = str(run.path)
    add = lambda why, kind: run.issues.append(Issue(where, why, kind))  # noqa: E731
    if why := _state_issue(run):
        add(why, "state")
    if run.config is None:
        return
    if skip := run.not_policy_reason():
        add(skip, "skipped")
        return
    final, state = run.final_step, run.state
    for s in sorted({int(s) for s in (run.get("eval.every_steps") or [])}):
        if final is not None and s > final:
            add(f"budget {s} is past the run's last step {final} (eval.every_steps vs policy.max_steps): "
                "never evaluated", "budget")
    finished = state == "done" and (run.metrics is not None or run.restored)
    lost = [s for s in run.expected_steps() if s not in run.evals]
    if state == "failed" and lost:
        add(f"failed before evaluating step(s) {' '.join(map(str, lost))} "
            f"(evaluated: {' '.join(map(str, sorted(run.evals))) or 'none'})", "budget")
        lost = []
    for s in lost:
        add(f"no evaluation at step {s} (eval/results_{s}.csv missing)" if finished
            else f"not evaluated at step {s} yet (eval/results_{s}.csv missing)", "budget")
    history = ((run.metrics or {}).get("metrics") or {}).get("policy/eval_history") or {}
    for s in sorted(int(k) for k in history):
        if s not in run.evals and s not in run.expected_steps():
            add(f"metrics.json has an evaluation at step {s} but eval/results_{s}.csv is missing", "budget")
    tasks, perts = run.eval_tasks() or [], run.eval_perturbations()
    for step, rows in sorted(run.evals.items()):
        lost_t = [t for t in tasks if t not in {r["task"] for r in rows}]
        lost_p = [p for p in perts if p not in {r["perturbation"] for r in rows}]
        if lost_t:
            add(f"eval/results_{step}.csv lacks task(s) {lost_t} of eval.tasks", "budget")
        if lost_p:
            add(f"eval/results_{step}.csv lacks perturbation(s) {lost_p} of eval.perturbations", "budget")
