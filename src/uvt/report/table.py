"""The numbers of a report as tables: one row per run x step x perturbation x suite x task (``run_rows``),
the same over seeds (``summarize``: mean and Student-t 95 % interval, one seed: the run's Wilson interval),
the per-seed counts of a cell that comparisons resample, and how the episodes end (``outcomes``)."""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import pandas as pd

from uvt.eval.metrics import NO_PERTURBATION, REASONS, SUITE_ROW, wilson_interval
from uvt.report.methods import CORE, seed_key
from uvt.report.runs import Issue, Run
from uvt.report.stats import student_t_interval

PERTURBED_ALL = "(all perturbed)"
CI_T, CI_WILSON = "student_t", "wilson_1_seed"
CELL = ["perturbation", "suite", "task", "step"]
OUTCOME_COLUMNS = ["method", "suite", "step", "seeds", "episodes", "reason", "count", "share"]


def _row(run: Run, step: int, pert: str, suite: str, task: str, n: int, full: int, half: int,
         reasons: dict[str, int]) -> dict:
    lo, hi = wilson_interval(full + 0.5 * half, n)
    return {"method": run.method, **run.label, "seed": run.seed, "step": step, "perturbation": pert,
            "suite": suite, "task": task, "n_trials": n, "full": full, "half": half,
            "success": (full + 0.5 * half) / n, "ci_low": lo, "ci_high": hi, "reasons": reasons, "run": run}


def run_rows(runs: list[Run], extras: list[str]) -> tuple[pd.DataFrame, list[Issue]]:
    """The tidy rows, and an issue for each (method, seed, step) that a second run also reports (the
    first by path is used)."""
    rows, issues, seen = [], [], {}
    for run in sorted((r for r in runs if r.method), key=lambda r: str(r.path)):
        for step, table in sorted(run.evals.items()):
            key = (run.method, run.seed, step)
            if key in seen:
                issues.append(Issue(str(run.path), f"duplicate: seed {run.seed} of {run.method} at step {step} is "
                                                   f"also reported by {seen[key]}; this run's results are not used",
                                    "duplicate"))
                continue
            seen[key] = str(run.path)
            pooled: dict[tuple[str, str], np.ndarray] = {}
            pooled_reasons: dict[tuple[str, str], Counter] = {}
            for r in table:
                rows.append(_row(run, step, *(r[k] for k in ("perturbation", "suite", "task", "trials", "full",
                                                              "half")), r.get("reasons", {})))
                if r["perturbation"] != NO_PERTURBATION:
                    pooled[(r["suite"], r["task"])] = pooled.get((r["suite"], r["task"]), 0) + \
                        np.array([r["trials"], r["full"], r["half"]])
                    pooled_reasons.setdefault((r["suite"], r["task"]), Counter()).update(r.get("reasons", {}))
            rows += [_row(run, step, PERTURBED_ALL, s, t, *map(int, c), dict(pooled_reasons[(s, t)]))
                     for (s, t), c in pooled.items()]
    cols = ["method", *CORE, *extras, "seed", "step", "perturbation", "suite", "task", "n_trials", "full", "half",
            "success", "ci_low", "ci_high", "reasons", "run"]
    return pd.DataFrame(rows, columns=cols), issues


def _over_seeds(g: pd.DataFrame) -> pd.Series:
    g = g.iloc[sorted(range(len(g)), key=lambda i: seed_key(g["seed"].iloc[i]))]
    vals = tuple(float(v) for v in g["success"])
    if len(vals) >= 2:
        mean, lo, hi = student_t_interval(vals)
        sd, ci = float(np.std(vals, ddof=1)), CI_T
    else:
        mean, lo, hi, sd, ci = vals[0], g["ci_low"].iloc[0], g["ci_high"].iloc[0], math.nan, CI_WILSON
    return pd.Series({"n_seeds": len(vals), "seeds": tuple(g["seed"]), "mean": mean, "std": sd,
                      "ci_low": max(0.0, lo), "ci_high": min(1.0, hi), "ci": ci,
                      "n_trials": int(g["n_trials"].sum()), "per_seed": vals})


def summarize(rows: pd.DataFrame, extras: list[str], methods: list[str]) -> pd.DataFrame:
    """One row per method x perturbation x suite x task x step, in the report's order (methods as given,
    then suite, unperturbed first, task columns with the suite last, step)."""
    keys = ["method", *CORE, *extras, *CELL]
    if rows.empty:
        return pd.DataFrame(columns=[*keys, "n_seeds", "seeds", "mean", "std", "ci_low", "ci_high", "ci",
                                     "n_trials", "per_seed"])
    out = rows.groupby(keys, sort=False, dropna=False)[["seed", "success", "ci_low", "ci_high", "n_trials"]] \
        .apply(_over_seeds).reset_index().infer_objects()
    order = out.assign(_m=out["method"].map(methods.index), _p=out["perturbation"] != NO_PERTURBATION,
                       _t=out["task"] == SUITE_ROW)
    return out.loc[order.sort_values(["_m", "suite", "_p", "perturbation", "_t", "task", "step"]).index] \
        .reset_index(drop=True)


def strata(rows: pd.DataFrame, perturbation: str, suite: str, task: str) -> pd.DataFrame:
    """The per-task (per task x perturbation) rows a cell pools: what its bootstrap resamples."""
    r = rows[(rows["suite"] == suite) & (rows["task"] != SUITE_ROW) & (rows["perturbation"] != PERTURBED_ALL)]
    pert = r["perturbation"]
    r = r[pert != NO_PERTURBATION] if perturbation == PERTURBED_ALL else r[pert == perturbation]
    return r if task == SUITE_ROW else r[r["task"] == task]


def counts(cell_rows: pd.DataFrame, keys: list[tuple]) -> np.ndarray:
    """(seeds, strata, [trials, full, half]) of one method's stratum rows, strata in ``keys`` order
    ((perturbation, task) pairs; absent ones count 0 trials)."""
    seeds = sorted(set(cell_rows["seed"]), key=seed_key)
    out = np.zeros((len(seeds), len(keys), 3), dtype=np.int64)
    pos = {k: i for i, k in enumerate(keys)}
    for r in cell_rows.itertuples():
        out[seeds.index(r.seed), pos[(r.perturbation, r.task)]] = (r.n_trials, r.full, r.half)
    return out


def outcomes(rows: pd.DataFrame, methods: list[str]) -> pd.DataFrame:
    """How each method's episodes end (success, timeout, dropped_object, ...) pooled over its seeds: one row
    per method x suite x step x reason seen, from the unperturbed suite rows' ``reasons``."""
    suite_rows = rows[(rows["task"] == SUITE_ROW) & (rows["perturbation"] == NO_PERTURBATION)
                      & rows["reasons"].map(bool)]
    order = {m: i for i, m in enumerate(methods)}
    out = []
    for (m, suite, step), g in sorted(suite_rows.groupby(["method", "suite", "step"]),
                                      key=lambda kv: (kv[0][1], order.get(kv[0][0], len(order)), kv[0][2])):
        tally = sum((Counter(r) for r in g["reasons"]), Counter())
        n = sum(tally.values())
        out += [{"method": m, "suite": suite, "step": step, "seeds": g["seed"].nunique(), "episodes": n,
                 "reason": k, "count": c, "share": c / n} for k, c in tally.items()]
    return pd.DataFrame(out, columns=OUTCOME_COLUMNS)


def outcome_table(df: pd.DataFrame, suite: str) -> tuple[list[str], list[list[str]], list[bool]]:
    """Wide: a row per method and step, a column per reason (% of the episodes), REASONS order."""
    d = df[df["suite"] == suite]
    seen = set(d["reason"])
    reasons = [r for r in REASONS if r in seen] + sorted(seen - set(REASONS))
    wide = d.pivot_table(index=["method", "step", "seeds", "episodes"], columns="reason", values="share",
                         aggfunc="first", fill_value=0.0, sort=False)[reasons]
    body = [[*map(str, key), *(f"{100 * v:.1f}" for v in row)] for key, row in zip(wide.index, wide.to_numpy())]
    return (["method", "step", "seeds", "episodes", *(f"{r} %" for r in reasons)], body,
            [False, True, True, True, *([True] * len(reasons))])
