"""Evaluation metrics: the paper's success rate, Wilson intervals, and the results container.

Score of one episode: 1 for a full success, 0.5 for a half success that is not a full one, else 0.
Success rate = mean score = (#full + 0.5 * #half) / #trials, the paper's formula. Every scheduled
trial counts, crashed and timed-out ones included (they score 0).

Confidence interval: the 95 % Wilson score interval with p̂ = the success rate above and n = #trials.
For binary outcomes (no half successes) it is the textbook Wilson interval. With half successes the
score is a [0, 1]-valued variable whose variance is at most p(1 - p), the Bernoulli variance that the
Wilson interval assumes, so the interval is conservative (never narrower than it should be).
Suite numbers pool every episode of the suite (with equal trials per task: the mean of the task rates).
"""

from __future__ import annotations

import csv
import math
from collections import Counter
from collections.abc import Iterable, Sequence
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path

from uvt.sim.episode import REASONS as EPISODE_REASONS

Z95 = 1.959963984540054  # two-sided 95 % normal quantile

# Why an episode ended. "success" is the only one that is not a failure; a half success is scored from
# the half_success flag, whatever the reason.
REASONS = (*EPISODE_REASONS, "worker_crash", "worker_timeout")   # the evaluator adds its workers' failures
FAILURE_REASONS = tuple(r for r in REASONS if r != "success")
NO_PERTURBATION = "none"


def format_reasons(reasons: dict[str, int]) -> str:
    """The ``reasons`` cell of a results table: ``success:3 timeout:7``."""
    return " ".join(f"{k}:{v}" for k, v in sorted(reasons.items()))


def parse_reasons(cell: str | None) -> dict[str, int]:
    """The inverse of :func:`format_reasons`; an empty or missing cell (older tables) is ``{}``."""
    out: dict[str, int] = {}
    for item in (cell or "").split():
        name, sep, count = item.rpartition(":")
        if not sep or not name or not count.isdigit():
            raise ValueError(f"reasons cell {cell!r}: {item!r} is not <reason>:<count>")
        out[name] = out.get(name, 0) + int(count)
    return out


def wilson_interval(successes: float, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval for ``successes`` out of ``n`` (``successes`` may be fractional: see the
    module docstring). ``n == 0`` gives the uninformative (0, 1)."""
    if n < 0 or successes < 0 or successes > n:
        raise ValueError(f"wilson_interval needs 0 <= successes <= n, got successes={successes}, n={n}")
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z * math.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    # exact at the ends: 0 of n has lower bound 0 and n of n upper bound 1 (not a rounding error off)
    lo = 0.0 if successes == 0 else max(0.0, centre - half)
    hi = 1.0 if successes == n else min(1.0, centre + half)
    return lo, hi


def episode_score(success: bool, half_success: bool) -> float:
    """1 for a full success, 0.5 for a half success only, else 0."""
    return 1.0 if success else (0.5 if half_success else 0.0)


@dataclass
class EpisodeRecord:
    """One evaluated episode."""

    task: str
    suite: str
    index: int                  # trial index within (task, perturbation)
    seed: int                   # episode_seed(base seed, task, index): the scene
    success: bool
    half_success: bool
    steps: int
    reason: str                 # one of REASONS
    perturbation: str = NO_PERTURBATION
    instruction: str = ""
    wall_s: float = 0.0         # worker time spent on the episode
    error: str = ""             # the worker's error for worker_crash / worker_timeout

    def __post_init__(self):
        if self.reason not in REASONS:
            raise ValueError(f"episode reason {self.reason!r} is not one of {REASONS}")

    @property
    def score(self) -> float:
        return episode_score(self.success, self.half_success)


@dataclass
class GroupStats:
    trials: int
    full: int
    half: int                   # half successes that are not full ones
    success: float              # (full + 0.5 * half) / trials
    ci_low: float
    ci_high: float
    mean_steps: float
    reasons: dict[str, int]


def group_stats(episodes: Sequence[EpisodeRecord]) -> GroupStats:
    n = len(episodes)
    full = sum(e.success for e in episodes)
    half = sum(e.half_success and not e.success for e in episodes)
    x = full + 0.5 * half
    lo, hi = wilson_interval(x, n)
    return GroupStats(trials=n, full=full, half=half, success=x / n if n else 0.0, ci_low=lo, ci_high=hi,
                      mean_steps=sum(e.steps for e in episodes) / n if n else 0.0,
                      reasons=dict(Counter(e.reason for e in episodes)))


SUITE_ROW = "(suite)"  # the `task` column of a suite's pooled row
TABLE_COLUMNS = ("perturbation", "suite", "task", "trials", "full", "half", "success", "ci_low", "ci_high",
                 "mean_steps", "reasons")


@dataclass
class EvalResults:
    """Every episode of an evaluation, plus where its videos went and how long it took."""

    episodes: list[EpisodeRecord]
    videos: dict[str, str] = field(default_factory=dict)     # "<perturbation>/<task>" -> mp4 path
    timing: dict[str, float] = field(default_factory=dict)   # wall_s, ready_s, policy_s, env_steps, ...

    # -- grouping --------------------------------------------------------------------------------
    def _ordered(self, key) -> list:
        seen: dict = {}
        for e in self.episodes:
            seen.setdefault(key(e), None)
        return list(seen)

    @property
    def perturbations(self) -> list[str]:
        return self._ordered(lambda e: e.perturbation)

    @property
    def suites(self) -> list[str]:
        return self._ordered(lambda e: e.suite)

    def select(self, perturbation: str | None = None, suite: str | None = None,
               task: str | None = None) -> list[EpisodeRecord]:
        return [e for e in self.episodes if (perturbation is None or e.perturbation == perturbation)
                and (suite is None or e.suite == suite) and (task is None or e.task == task)]

    def stats(self, perturbation: str = NO_PERTURBATION, suite: str | None = None,
              task: str | None = None) -> GroupStats:
        eps = self.select(perturbation, suite, task)
        if not eps:
            raise KeyError(f"no episodes for perturbation={perturbation!r}, suite={suite!r}, task={task!r}")
        return group_stats(eps)

    # -- outputs ---------------------------------------------------------------------------------
    def table(self) -> list[dict]:
        """One row per (perturbation, suite, task), then the suite's pooled row (task = "(suite)")."""
        rows = []
        for pert in self.perturbations:
            for suite in self._ordered(lambda e: e.suite):
                eps = self.select(pert, suite)
                if not eps:
                    continue
                tasks = list(dict.fromkeys(e.task for e in eps))
                for task in [*tasks, SUITE_ROW]:
                    st = group_stats(eps if task == SUITE_ROW else [e for e in eps if e.task == task])
                    rows.append({"perturbation": pert, "suite": suite, "task": task, "trials": st.trials,
                                 "full": st.full, "half": st.half, "success": st.success, "ci_low": st.ci_low,
                                 "ci_high": st.ci_high, "mean_steps": st.mean_steps,
                                 "reasons": format_reasons(st.reasons)})
        return rows

    def perturbation_table(self) -> list[dict]:
        """LIBERO-Plus layout: one row per task (and suite), one success column per perturbation."""
        rows: dict[tuple[str, str], dict] = {}
        for r in self.table():
            row = rows.setdefault((r["suite"], r["task"]), {"suite": r["suite"], "task": r["task"]})
            row[r["perturbation"]] = r["success"]
        return list(rows.values())

    def summary(self) -> dict[str, float]:
        """Flat metrics: ``eval/<suite>/<task>/success``, ``eval/<suite>/success`` and their
        ``_ci_low``/``_ci_high``; perturbed groups are under ``eval/<perturbation>/<suite>/...``."""
        out: dict[str, float] = {}
        for r in self.table():
            prefix = "eval" if r["perturbation"] == NO_PERTURBATION else f"eval/{r['perturbation']}"
            name = f"{prefix}/{r['suite']}" if r["task"] == SUITE_ROW else f"{prefix}/{r['suite']}/{r['task']}"
            out[f"{name}/success"] = r["success"]
            out[f"{name}/success_ci_low"] = r["ci_low"]
            out[f"{name}/success_ci_high"] = r["ci_high"]
        return out

    def mean_success(self, perturbation: str | None = None) -> float:
        """Mean of the suite success rates (of one perturbation, default the first one evaluated)."""
        pert = self.perturbations[0] if perturbation is None else perturbation
        rates = [self.stats(pert, s).success for s in self.suites if self.select(pert, s)]
        if not rates:
            raise KeyError(f"no episodes for perturbation {pert!r}")
        return sum(rates) / len(rates)

    def to_markdown(self) -> str:
        lines = ["| perturbation | suite | task | trials | full | half | success | 95% CI | mean steps | reasons |",
                 "| --- | --- | --- | ---: | ---: | ---: | ---: | --- | ---: | --- |"]
        for r in self.table():
            task = f"**{r['task']}**" if r["task"] == SUITE_ROW else r["task"]
            lines.append(f"| {r['perturbation']} | {r['suite']} | {task} | {r['trials']} | {r['full']} | {r['half']} "
                         f"| {100 * r['success']:.1f} % | [{100 * r['ci_low']:.1f}, {100 * r['ci_high']:.1f}] "
                         f"| {r['mean_steps']:.0f} | {r['reasons']} |")
        perts = self.perturbations
        if len(perts) > 1:
            lines += ["", "Success by perturbation (%):", "",
                      "| suite | task | " + " | ".join(perts) + " |",
                      "| --- | --- |" + " ---: |" * len(perts)]
            for r in self.perturbation_table():
                cells = [f"{100 * r[p]:.1f}" if p in r else "" for p in perts]
                lines.append(f"| {r['suite']} | {r['task']} | " + " | ".join(cells) + " |")
        return "\n".join(lines) + "\n"

    def to_csv(self, path: str | Path) -> Path:
        """The table (one row per perturbation/suite/task) as CSV."""
        return _write_csv(path, TABLE_COLUMNS, self.table())

    def episodes_to_csv(self, path: str | Path) -> Path:
        """Every episode record as CSV."""
        cols = [f.name for f in fields(EpisodeRecord)]
        return _write_csv(path, cols, [asdict(e) for e in self.episodes])

    def write(self, out_dir: str | Path, stem: str = "results") -> dict[str, Path]:
        """``<stem>.md``, ``<stem>.csv`` and ``<stem>_episodes.csv`` in ``out_dir``."""
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        md = out / f"{stem}.md"
        md.write_text(self.to_markdown())
        return {"markdown": md, "csv": self.to_csv(out / f"{stem}.csv"),
                "episodes": self.episodes_to_csv(out / f"{stem}_episodes.csv")}


def _write_csv(path: str | Path, columns: Iterable[str], rows: Iterable[dict]) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(columns))
        w.writeheader()
        w.writerows(rows)
    return path
