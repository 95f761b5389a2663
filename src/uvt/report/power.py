"""Power before compute: how many seeds and evaluation episodes a comparison needs, from the spread that
kept runs already measured (the model and its estimators: docs/report.md, "Power before compute").

    cheapest(design(measure(["docs/results/runs/sweeps/target_ablation"], budget="early"), difference=0.15))
"""

from __future__ import annotations

import statistics
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pandas as pd
from scipy.stats import t as student

from uvt.eval.metrics import NO_PERTURBATION, SUITE_ROW
from uvt.report.build import Report, collect
from uvt.report.runs import ReportError
from uvt.report.table import counts, strata

SEEDS = (3, 4, 5, 6, 8, 10, 15, 20)
TRIALS = (10, 20, 30, 50, 100)


@dataclass(frozen=True)
class Components:
    seed: float                  # sigma2_seed: of a seed's suite rate (success-rate units squared)
    episode: float               # sigma2_episode
    per_task: pd.DataFrame       # task, share, between (sb_t), within (sw_t)
    conditions: int              # methods measured
    seeds: int                   # seeds measured, over all conditions
    trials: int                  # trials per task per seed, as measured
    step: int


@dataclass(frozen=True)
class Cost:
    train_s: float               # one seed's training (its job's seconds less its evaluation)
    episode_s: float             # one evaluation episode
    budgets: int                 # evaluations per run (each with the same trials)
    jobs: int                    # timed jobs measured


def components(groups: Sequence[np.ndarray], tasks: Sequence[str], step: int = 0) -> Components:
    """From per-condition counts (seeds, tasks, [trials, full, half]), the tasks in the same order."""
    groups = [np.asarray(g, float) for g in groups if len(g)]
    if not any(len(g) >= 2 for g in groups):
        raise ReportError("power: the seed-to-seed variance needs a condition with at least 2 seeds")
    share = np.concatenate([g[..., 0] for g in groups]).mean(0)
    share = share / share.sum()
    ss, df, ss_suite, within, noise, suite_noise = 0.0, 0, 0.0, [], [], []
    for g in groups:
        n, x, x2 = g[..., 0], g[..., 1] + 0.5 * g[..., 2], g[..., 1] + 0.25 * g[..., 2]
        p = x / n
        w = (x2 / n - p ** 2) * n / np.maximum(n - 1, 1)       # unbiased episode-score variance per seed
        suite = (share * p).sum(1)                              # a seed's suite rate: its tasks together
        ss, df = ss + ((p - p.mean(0)) ** 2).sum(0), df + len(g) - 1
        ss_suite += ((suite - suite.mean()) ** 2).sum()
        within.append(w)
        noise.append(w / n)
        suite_noise.append((share ** 2 * w / n).sum(1))
    sw, nz = np.concatenate(within).mean(0), np.concatenate(noise).mean(0)
    sb = np.maximum(0.0, ss / max(df, 1) - nz)               # per task, for the table of where it comes from
    seed = max(0.0, ss_suite / max(df, 1) - float(np.concatenate(suite_noise).mean()))
    per_task = pd.DataFrame({"task": list(tasks), "share": share, "between": sb, "within": sw})
    return Components(seed, float((share * sw).sum()), per_task, len(groups),
                      sum(len(g) for g in groups), int(round(np.concatenate([g[..., 0] for g in groups]).mean())),
                      step)


def _step(rep: Report, budget: int | str) -> int:
    steps = sorted(set(rep.rows["step"]))
    if not steps:
        raise ReportError("power: the runs have no evaluation")
    if budget in ("early", "late"):
        return steps[0] if budget == "early" else steps[-1]
    if int(budget) not in steps:
        raise ReportError(f"power: no evaluation at step {budget} (evaluated: {steps})")
    return int(budget)


def measure(source: Report | Sequence, budget: int | str = "early", suite: str | None = None,
            task: str = SUITE_ROW, perturbation: str = NO_PERTURBATION) -> Components:
    """Variance components of a cell over every method of a report (or of the runs below some dirs)."""
    rep = source if isinstance(source, Report) else collect(list(source))
    suites = sorted(set(rep.rows["suite"]))
    if suite is None and len(suites) != 1:
        raise ReportError(f"power: name the suite, the runs have {suites}")
    step = _step(rep, budget)
    r = strata(rep.rows[rep.rows["step"] == step], perturbation, suite or suites[0], task)
    keys = sorted(set(zip(r["perturbation"], r["task"])))
    return components([counts(g, keys) for _m, g in r.groupby("method", sort=False)], [t for _p, t in keys], step)


def measure_cost(rep: Report) -> Cost | None:
    """Seconds per seed's training and per episode, from the timed jobs' status.json and their
    ``eval/results_<step>_episodes.csv`` (``wall_s``, run on ``eval.workers`` workers, default one per core)."""
    train, per_ep, budgets = [], [], []
    for run in rep.used:
        st = run.status or {}
        secs = st.get("total_seconds", st.get("seconds"))
        files = sorted(run.path.glob("eval/results_*_episodes.csv"))
        if run.restored or st.get("state") != "done" or secs is None or not files:
            continue
        walls = pd.concat([pd.read_csv(f, usecols=["wall_s"]) for f in files])["wall_s"]
        workers = run.get("eval.workers") or (st.get("machine") or {}).get("cores") or 1
        eval_s = float(walls.sum()) / workers
        train.append(float(secs) - eval_s)
        per_ep.append(eval_s / len(walls))
        budgets.append(len(run.evals))
    if not train:
        return None
    return Cost(statistics.median(train), statistics.median(per_ep), int(statistics.median(budgets)), len(train))


def design(comp: Components, difference: float = 0.15, seeds: Sequence[int] = SEEDS,
           trials: Sequence[int] = TRIALS, level: float = 0.95, cost: Cost | None = None) -> pd.DataFrame:
    """Per (seeds, trials per task) a side: the expected half-width of the verdict's interval, the power to
    call a true ``difference`` higher, and (with ``cost``) the seconds of one side's runs (k >= 2)."""
    tasks, rows = len(comp.per_task), []
    for k in seeds:
        if k < 2:
            raise ReportError(f"power: a design needs at least 2 seeds a side, got {k}")
        q, df = float(student.ppf(0.5 + level / 2, 2 * (k - 1))), 2 * (k - 1)
        for t in trials:
            m = t * tasks
            var = comp.seed + comp.episode / m
            half = q * np.sqrt(2 * (var + k / (k - 1) * (t - 1) / t * comp.episode / m) / k)
            rows.append({"seeds": k, "trials_per_task": t, "episodes": m, "half_width": half,
                         "power": float(student.cdf((difference - half) / np.sqrt(2 * var / k), df)),
                         "cost_s": k * (cost.train_s + cost.budgets * m * cost.episode_s) if cost else np.nan})
    return pd.DataFrame(rows)


def at_baseline(comp: Components, rates: Sequence[float], seed_sd: float | None = None) -> Components:
    """The components of a design at a baseline success between ``rates`` (e.g. 0.3 and 0.6): one
    episode's variance is the largest p (1 - p) there (a full success or not); the seed-to-seed variance
    is the measured one, or ``seed_sd`` (points as a rate: 0.07) where it is assumed instead."""
    lo, hi = min(rates), max(rates)
    p = min(max(0.5, lo), hi)
    return Components(comp.seed if seed_sd is None else float(seed_sd) ** 2, p * (1 - p), comp.per_task,
                      comp.conditions, comp.seeds, comp.trials, comp.step)


def cheapest(table: pd.DataFrame, power: float = 0.8) -> pd.Series | None:
    """The design reaching ``power`` at the least cost (without costs: fewest seeds, then episodes)."""
    ok = table[table["power"] >= power]
    if ok.empty:
        return None
    order = ["cost_s"] if ok["cost_s"].notna().all() else ["seeds", "episodes"]
    return ok.sort_values(order, kind="stable").iloc[0]

